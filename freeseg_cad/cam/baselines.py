"""What a CAM engineer would program instead of segmenting: the baselines of ``comparison.baselines``.

- ``single_raster``: one raster over the whole part with the largest ball that fits everywhere and
  one step-over, the tightest spot's (the paper's comparison; the manifest key ``comparison.whole``,
  docs/format.md).
- ``constant_scallop``: the same ball over the whole part with the pass spacing varying from pass
  to pass (:func:`adaptive_offsets`): each spacing is the smallest step-over of the strip between
  the two passes, so the scallop holds everywhere and only the passes that cross a tight spot
  crowd. A 3D-offset (constant-scallop) strategy adapts along the passes as well; this adaptive
  step-over raster adapts across them only, so it is a little slower than those.
- ``big_tool_plus_rest``: the ball whose raster plus rest finishing is fastest: it runs over the
  whole part at the step-over of the cells it finishes well (it fits, and its step-over there is at
  least half its plane value); the other cells (its rest material, grown by the rest ball's
  radius) are finished by the largest ball that fits them, with its own raster.

The choices come from the analysis grid's estimates (:mod:`freeseg_cad.cam.choice`); the planner
turns them into path jobs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .analysis import Analysis, stepover_map
from .choice import Settings, estimate_time_s, min_stepover
from .library import Tool, ToolLibrary
from .raster import rotate

__all__ = ["adaptive_offsets", "CellMask", "RestPlan", "plan_big_tool_plus_rest"]


def adaptive_offsets(
    an: Analysis,
    sel: np.ndarray,
    d_cells: np.ndarray,
    angle_deg: float,
    c_range: tuple[float, float],
    *,
    cap_mm: float,
) -> np.ndarray:
    """Pass offsets across ``c_range`` whose every gap is at most the step-over of the cells between.

    Parameters
    ----------
    an : Analysis
    sel : (nx, ny) bool
        The cells that count.
    d_cells : (k,) float
        Step-over of each selected cell (NaN: ignored, e.g. where the ball does not fit).
    angle_deg : float
    c_range : (c0, c1)
        First and last pass.
    cap_mm : float
        Largest spacing.

    Returns
    -------
    (m,) float
        Increasing offsets from ``c0`` to ``c1``.
    """
    X, Y = np.meshgrid(an.xs, an.ys, indexing="ij")
    c = rotate(np.column_stack([X[sel], Y[sel]]), angle_deg)[:, 1]
    c0, c1 = c_range
    res = 0.5 * min(an.px, an.py)
    nb = max(1, int(math.ceil((c1 - c0) / res)) + 1)
    D = np.full(nb, cap_mm)
    ok = np.isfinite(d_cells)
    # a cell spans +-half a cell across: it constrains the bins it touches
    half = 0.5 * math.hypot(an.px, an.py)
    lo = np.clip(np.floor((c[ok] - half - c0) / res).astype(int), 0, nb - 1)
    hi = np.clip(np.ceil((c[ok] + half - c0) / res).astype(int), 0, nb - 1)
    for b0, b1, d in zip(lo, hi, np.minimum(d_cells[ok], cap_mm), strict=True):
        D[b0 : b1 + 1] = np.minimum(D[b0 : b1 + 1], d)
    floor = np.maximum(D, res)
    offs = [c0]
    cur = c0
    k = int(math.ceil(cap_mm / res)) + 1
    while cur < c1 - 1e-9:
        # the largest s with s <= min D over [cur, cur + s]: reaching into bin j needs the running
        # minimum of D up to j, so s = max over j of min(far edge of j, running min up to j)
        i0 = int((cur - c0) / res)
        run = np.minimum.accumulate(floor[i0 : min(nb, i0 + k)])
        edge = c0 + (np.arange(i0, i0 + len(run)) + 1) * res - cur
        s = float(min(cap_mm, np.minimum(edge, run).max()))
        cur = min(c1, cur + max(s, res))
        offs.append(cur)
    return np.asarray(offs)


@dataclass(frozen=True)
class CellMask:
    """``(n, 2) xy -> (n,) bool``: the cells of a grid mask (picklable; the rest program's area)."""

    x0: float
    y0: float
    px: float
    py: float
    mask: np.ndarray

    def __call__(self, xy) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        i = np.floor((xy[:, 0] - self.x0) / self.px).astype(np.int64)
        j = np.floor((xy[:, 1] - self.y0) / self.py).astype(np.int64)
        ok = (i >= 0) & (i < self.mask.shape[0]) & (j >= 0) & (j < self.mask.shape[1])
        out = np.zeros(len(xy), bool)
        out[ok] = self.mask[i[ok], j[ok]]
        return out


@dataclass(frozen=True)
class RestPlan:
    """The ``big_tool_plus_rest`` choice: the big ball's raster and the rest ball's area."""

    big: Tool
    big_angle_deg: float
    big_stepover_mm: float
    rest: Tool | None
    rest_angle_deg: float
    rest_stepover_mm: float
    rest_cells: np.ndarray  # (nx, ny) bool: the analysis cells the rest ball finishes
    estimate_s: float


def _big_candidate(an, part, inside, tool, st: Settings, angle):
    """The cells a ball finishes well, its spacing there, and its raster's estimate."""
    d = np.full(an.labels.shape, np.nan)
    d[part] = stepover_map(
        an,
        part,
        tool.radius_mm,
        st.scallop_mm,
        angle,
        slope_correction=st.slope_correction,
        curvature_correction=st.curvature_correction,
    )
    fits = an.k1 * tool.radius_mm <= st.safety
    plane = 2.0 * math.sqrt(st.scallop_mm * (2 * tool.radius_mm - st.scallop_mm))
    good = part & fits & np.isfinite(d) & (d >= 0.5 * min(plane, tool.radius_mm))
    if not good.any():
        return None
    s = float(np.nanmin(d[good]))
    est = estimate_time_s(
        an, inside, part, angle=angle, spacing=s, feed=st.feed(tool), machine=st.machine, ft_factor=1.0
    )
    return good, s, est


def _rest_area_cells(an: Analysis, part: np.ndarray, good: np.ndarray, grow_mm: float) -> np.ndarray:
    from scipy import ndimage

    bad = part & ~good
    if not bad.any():
        return bad
    it = max(1, int(math.ceil(grow_mm / min(an.px, an.py))))
    return ndimage.binary_dilation(bad, iterations=it) & part


def plan_big_tool_plus_rest(
    an: Analysis, part: np.ndarray, inside, library: ToolLibrary, st: Settings, angles=(0.0, 90.0)
) -> RestPlan:
    """Choose the big ball (least estimate of its raster plus the rest raster and a tool change)."""
    best: RestPlan | None = None
    for tool in library.tools:
        for ang in angles:
            cand = _big_candidate(an, part, inside, tool, st, ang)
            if cand is None:
                continue
            good, s, est = cand
            rest_tool, rest_s, cells, est_rest = None, 0.0, np.zeros_like(part), 0.0
            if (part & ~good).any():
                k1 = float(an.k1[part & ~good].max(initial=0.0))
                fits = [
                    t
                    for t in library.tools
                    if t.radius_mm < tool.radius_mm and (k1 <= 0 or t.radius_mm <= st.safety / k1)
                ]
                rest_tool = fits[-1] if fits else library.tools[0]
                cells = _rest_area_cells(an, part, good, rest_tool.radius_mm)
                d = stepover_map(an, cells, rest_tool.radius_mm, st.scallop_mm, ang)
                rest_s = min_stepover(d, an.k1[cells], rest_tool.radius_mm, st.safety)
                rest_s = rest_s if math.isfinite(rest_s) else rest_tool.radius_mm
                mask = CellMask(an.xs[0] - 0.5 * an.px, an.ys[0] - 0.5 * an.py, an.px, an.py, cells)
                est_rest = (
                    estimate_time_s(
                        an,
                        mask,
                        cells,
                        angle=ang,
                        spacing=rest_s,
                        feed=st.feed(rest_tool),
                        machine=st.machine,
                        ft_factor=1.0,
                    )
                    + st.machine.tool_change_s
                )
            total = est + est_rest
            if best is None or total < best.estimate_s:
                best = RestPlan(tool, ang, s, rest_tool, ang, rest_s, cells, total)
    if best is None:  # nothing fits anywhere: the smallest ball, all of it rest
        t = library.tools[0]
        best = RestPlan(t, 0.0, t.radius_mm, None, 0.0, 0.0, np.zeros_like(part), math.inf)
    return best
