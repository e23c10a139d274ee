"""The tool, raster direction and pass spacing of an area, chosen from estimates on the analysis grid.

For each candidate ball and direction (0 deg, 90 deg and the area's principal axis when it is
elongated and off the axes) the spacing is the smallest step-over over the area's cells where the
ball fits (:func:`min_stepover`), and the estimate is the raster clipped on the grid's labels: its
3D pass length at the feed, stay-down links or retracts by the rules of the real paths, the contour
passes, and the acceleration stops at the pass ends. ``fastest`` takes the least estimate,
``largest`` the largest gouge-free ball (the paper's rule); :func:`trade_tool_changes` then drops a
tool whose regions lose less than one tool change by moving to tools already in use.

The candidates of an area are estimated lazily (:class:`ToolOptions`): ``fastest`` takes them in
order of a lower bound (the cut at ``CUT_BOUND`` of area / spacing, the contour, the approach and
one stop) and stops where the bound passes the best estimate; any other tool's entry is estimated
when a trade or the fallback asks for it. The choices are those of estimating every candidate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .analysis import Analysis, stepover_map
from .formulas import feed_mm_min, spindle_rpm
from .library import Machine, Tool
from .raster import raster_segments, rotate
from .toolpath import order_segments

__all__ = [
    "Choice",
    "Settings",
    "min_stepover",
    "region_angles",
    "estimate_time_s",
    "best_per_tool",
    "ToolOptions",
    "trade_tool_changes",
]


@dataclass(frozen=True)
class Choice:
    """A tool, direction and spacing for an area, and the estimate that chose it (s)."""

    tool: Tool
    angle_deg: float
    stepover_mm: float
    estimate_s: float


@dataclass(frozen=True)
class Settings:
    """What the estimates need besides the grid."""

    machine: Machine
    scallop_mm: float  # the cusp height the spacing is planned for
    safety: float  # gouge safety factor
    slope_correction: bool = True
    curvature_correction: bool = True

    def feed(self, tool: Tool) -> float:
        return feed_mm_min(tool, spindle_rpm(tool, self.machine), self.machine)


def min_stepover(d: np.ndarray, k1: np.ndarray, radius_mm: float, safety: float) -> float:
    """The smallest step-over over the cells where the ball fits (``R <= safety / k1``); the plane
    value's floor elsewhere is not needed: a spot the ball does not fit is rest material, and the
    spacing there would crowd towards 0. ``nan`` when it fits nowhere."""
    d = np.asarray(d, float)
    ok = np.isfinite(d) & (k1 * radius_mm <= safety * (1 + 1e-9))
    return float(d[ok].min()) if ok.any() else float("nan")


def region_angles(X: np.ndarray, Y: np.ndarray) -> list[float]:
    """0, 90 and the principal axis of the points when more than 5 deg off the axes and elongated."""
    angles = [0.0, 90.0]
    if len(X) >= 3:
        w, v = np.linalg.eigh(np.cov(np.vstack([X, Y])))
        major = v[:, int(np.argmax(w))]
        a = round(math.degrees(math.atan2(major[1], major[0])) % 180.0, 1)
        if min(abs(a - 0), abs(a - 90), abs(a - 180)) > 5.0 and w.max() > 1.2 * w.min():
            angles.append(a)
    return angles


def _link_times(an: Analysis, inside, a, b, feed: float, m: Machine) -> float:
    ends, starts = b[:-1], a[1:]
    gap = np.linalg.norm(starts - ends, axis=1)
    ze, zs = an.height(ends), an.height(starts)
    fpl = feed * m.plunge_feed_fraction
    zr = np.maximum(ze, zs) + m.clearance_mm
    t_ret = ((zr - ze) + gap + (zr - zs - m.plunge_mm)) / m.rapid_mm_min * 60.0 + m.plunge_mm / fpl * 60.0
    t_down = np.hypot(gap, zs - ze) / feed * 60.0
    ok = np.asarray(inside(0.5 * (ends + starts)), bool)
    return float(np.where(ok, np.minimum(t_down, t_ret), t_ret).sum())


def estimate_time_s(
    an: Analysis,
    inside,
    sel: np.ndarray,
    *,
    angle: float,
    spacing: float,
    feed: float,
    machine: Machine,
    ft_factor: float,
    contour_mm: float = 0.0,
) -> float:
    """Estimated motion time (s) of an area's raster: passes, links, contours, stops at pass ends."""
    X, Y = np.meshgrid(an.xs, an.ys, indexing="ij")
    grow = 0.71 * max(an.px, an.py)
    ac = rotate(np.column_stack([X[sel], Y[sel]]), angle)
    ext = (ac[:, 0].min() - grow, ac[:, 0].max() + grow, ac[:, 1].min() - grow, ac[:, 1].max() + grow)
    seg = raster_segments(
        inside,
        angle_deg=angle,
        spacing_mm=spacing,
        extent=ext,
        domain=an.domain,
        sample_mm=max(an.px, an.py),
        bisect=3,
    )
    v = feed / 60.0
    a_max = machine.max_acceleration_mm_s2
    stops = (len(seg) + 1) * v / a_max  # each pass end: a stop (decelerate and accelerate again)
    contour = contour_mm * ft_factor / feed * 60.0
    if len(seg) == 0:
        return float(contour + stops)
    cut = float(seg.lengths_mm.sum()) * ft_factor / feed * 60.0
    order, rev = order_segments(seg.p0, seg.p1)
    a = np.where(rev[:, None], seg.p1[order], seg.p0[order])
    b = np.where(rev[:, None], seg.p0[order], seg.p1[order])
    links = _link_times(an, inside, a, b, feed, machine)
    approach = (
        2.0 * (machine.clearance_mm + machine.plunge_mm) / machine.rapid_mm_min * 60.0
        + machine.plunge_mm / (feed * machine.plunge_feed_fraction) * 60.0
    )
    return float(cut + links + approach + contour + stops)


#: The cut of a raster at spacing ``d`` over an area ``A`` is ``A / d`` long within a few per cent
#: (0.87-1.01 on the shipped samples); 0.8 of it bounds an estimate from below, so a candidate
#: whose bound exceeds the best estimate is not estimated until it is asked for.
CUT_BOUND = 0.8
MIN_PRUNE_CELLS = 100  # smaller areas: every candidate estimated


@dataclass(frozen=True)
class _Candidate:
    tool: Tool
    angle_deg: float
    stepover_mm: float
    ft_factor: float
    contour_mm: float
    bound_s: float


class ToolOptions(Mapping):
    """Per candidate tool id its best :class:`Choice` (direction, spacing, estimate), estimated on
    first access; :meth:`fastest` is the least estimate of all, found without estimating the
    candidates whose lower bound is already slower."""

    def __init__(self, an, inside, sel, st: Settings, cands: list[_Candidate], order: list[str]):
        self._args = (an, inside, sel, st)
        self._pending: dict[str, list[_Candidate]] = {}
        for c in cands:
            self._pending.setdefault(c.tool.id, []).append(c)
        self._done: dict[str, Choice] = {}
        self._order = order
        self._fastest: Choice | None = None

    def _estimate(self, c: _Candidate) -> None:
        an, inside, sel, st = self._args
        est = estimate_time_s(
            an,
            inside,
            sel,
            angle=c.angle_deg,
            spacing=c.stepover_mm,
            feed=st.feed(c.tool),
            machine=st.machine,
            ft_factor=c.ft_factor,
            contour_mm=c.contour_mm,
        )
        ch = Choice(c.tool, c.angle_deg, c.stepover_mm, est)
        tid = c.tool.id
        if tid not in self._done or est < self._done[tid].estimate_s:
            self._done[tid] = ch

    def __getitem__(self, tid: str) -> Choice:
        if tid not in self._pending and tid not in self._done:
            raise KeyError(tid)
        for c in self._pending.pop(tid, []):  # in angle order, as estimated: the first of equals wins
            self._estimate(c)
        return self._done[tid]

    def __iter__(self):
        return iter(self._order)

    def __len__(self) -> int:
        return len(self._order)

    def fastest(self) -> Choice:
        """The least estimate (ties: the larger tool): candidates in order of their lower bound,
        until the bound passes the best estimate."""
        if self._fastest is None:
            key = lambda c: (c.estimate_s, -c.tool.diameter_mm)  # noqa: E731
            todo = sorted((c for cs in self._pending.values() for c in cs), key=lambda c: c.bound_s)
            for c in todo:  # a stable sort: equal bounds in tool and angle order
                if self._done and c.bound_s > min(d.estimate_s for d in self._done.values()):
                    break
                self._estimate(c)
                self._pending[c.tool.id].remove(c)
            self._pending = {k: v for k, v in self._pending.items() if v}
            self._fastest = min(self._done.values(), key=key)
        return self._fastest


def best_per_tool(
    an: Analysis,
    inside,
    sel: np.ndarray,
    tools: Sequence[Tool],
    angles: Sequence[float],
    st: Settings,
    *,
    contour_mm=None,
) -> ToolOptions:
    """Best (direction, spacing, estimate) per candidate tool over the cells ``sel``, estimated when
    asked for (:class:`ToolOptions`).

    ``contour_mm``: optional ``angle -> contour length`` of the area for that direction.
    """
    k1 = an.k1[sel]
    fx, fy = an.fx[sel], an.fy[sel]
    area = float(np.count_nonzero(sel)) * an.cell_mm2
    m = st.machine
    # a few cells may hold no pass at all (an estimate of contour and one stop): all estimated
    prune = np.count_nonzero(sel) >= MIN_PRUNE_CELLS
    cands = []
    for ang in angles:
        t = math.radians(ang)
        ft = fx * math.cos(t) + fy * math.sin(t)
        ft_factor = float(np.mean(np.sqrt(1 + ft * ft))) if len(ft) else 1.0
        cl = float(contour_mm(ang)) if contour_mm is not None else 0.0
        for tool in tools:
            d_map = stepover_map(
                an,
                sel,
                tool.radius_mm,
                st.scallop_mm,
                ang,
                slope_correction=st.slope_correction,
                curvature_correction=st.curvature_correction,
            )
            d = min_stepover(d_map, k1, tool.radius_mm, st.safety)
            if not math.isfinite(d):  # fits nowhere: the plane spacing (all of it is rest material)
                d = float(np.nanmax(d_map)) if np.isfinite(d_map).any() else tool.radius_mm
            feed = st.feed(tool)
            # what estimate_time_s adds up, its cut at CUT_BOUND of A / d and one stop
            bound = (
                (CUT_BOUND * area / d + cl) * ft_factor / feed * 60.0
                + 2.0 * (m.clearance_mm + m.plunge_mm) / m.rapid_mm_min * 60.0
                + m.plunge_mm / (feed * m.plunge_feed_fraction) * 60.0
                + feed / 60.0 / m.max_acceleration_mm_s2
            )
            cands.append(_Candidate(tool, ang, d, ft_factor, cl, bound if prune else 0.0))
    return ToolOptions(an, inside, sel, st, cands, list(dict.fromkeys(t.id for t in tools)))


def trade_tool_changes(
    chosen: list[Choice], options: list[dict[str, Choice]], tool_change_s: float
) -> list[Choice]:
    """Drop a tool whose regions would lose less than one tool change by moving to tools in use
    (repeated until nothing changes); ``options[k]`` are region k's choices per tool id."""
    chosen = list(chosen)
    if tool_change_s <= 0:
        return chosen
    changed = True
    while changed:
        changed = False
        used = {c.tool.id for c in chosen}
        for tid in sorted(used, key=lambda t: (sum(c.estimate_s for c in chosen if c.tool.id == t), t)):
            others = used - {tid}
            if not others:
                break
            idx = [k for k, c in enumerate(chosen) if c.tool.id == tid and options[k]]
            alt = {}
            for k in idx:
                opts = [options[k][o] for o in sorted(others) if o in options[k]]
                if not opts:
                    break
                alt[k] = min(opts, key=lambda c: c.estimate_s)
            else:
                extra = sum(alt[k].estimate_s - chosen[k].estimate_s for k in idx)
                if extra < tool_change_s:
                    for k in idx:
                        chosen[k] = alt[k]
                    changed = True
                    break
    return chosen
