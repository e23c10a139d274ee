"""From pass segments to a linked finishing program: drops, ordering, linking, safe motion.

The pieces, in the order a path job uses them:

- :func:`drop_segments`: tool-tip heights along straight xy segments (a ball drop cutter on the
  whole surface's mesh), sampled adaptively until the chord between samples is within tolerance,
  then simplified (Douglas-Peucker on z(t)). The tolerance is asymmetric: a chord may lie above the
  dropped path (material left) by ``tol_mm`` but below it (a dip into the surface) only by
  ``gouge_mm``.
- :func:`order_segments`: greedy nearest-endpoint order (a zig-zag on a convex region).
- :func:`build_program`: linking. A gap is linked *down* (a G1 move over the dropped surface) when
  it stays inside the area and that is faster than a retract; otherwise the tool rapids up to a
  height that clears the unmachined stock by ``clearance_mm`` under the whole ball all along the
  traverse (:class:`~freeseg_cad.cam.clearance.Clearance`), across, down to ``plunge_mm`` above the
  stock, and feeds the rest. Every program starts at the job's safe height above its first entry
  and ends there.

Everything here is numpy; no OpenCascade.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .clearance import Clearance
from .dropcutter import BallDropper
from .gcode import CUT, DECIMALS, LINK, PLUNGE, RAPID, Program
from .library import Machine, Tool
from .mesh import DropCutter, SurfaceMesh, build_surface_mesh
from .raster import Segments, passes_at, raster_segments, rotate, unrotate
from .timing import Kinematics

__all__ = [
    "SurfaceMesh",
    "build_surface_mesh",
    "DropCutter",
    "BallDropper",
    "Segments",
    "raster_segments",
    "passes_at",
    "drop_segments",
    "order_segments",
    "build_program",
    "rotate",
    "unrotate",
]


# -- adaptive drops along straight lines -----------------------------------------------------------


def _initial_samples(dropper, p0, p1, L, step_mm):
    k = len(p0)
    n = np.maximum(2, np.ceil(L / step_mm).astype(int) + 1)
    seg = np.repeat(np.arange(k), n)
    start = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(seg.size) - start) / (n[seg] - 1)
    z = dropper.drop(p0[seg] + (p1 - p0)[seg] * t[:, None])
    return seg, t, z


def _refine_round(seg, t, z, L, tol_s, gouge_s, min_step_mm) -> np.ndarray:
    """Intervals (between consecutive samples, sorted by segment and t) whose chord may be off the
    dropped path by more than the tolerance of its side, from the discrete curvature at its ends.

    At an interior sample the deviation from its neighbours' chord ``dev`` over spans ``l1, l2``
    gives the curvature ``2 dev / (l1 l2)``; an interval of length ``l`` between two samples is off
    its chord by at most about ``4 k l^2 / 8`` with ``k`` the larger curvature at its ends (see the
    factor's note below), on the gouge side
    where the path bulges up (the chord dips under it) and on the material side where it sags. An
    interval with no such sample at either end (a segment of two samples) is tested anyway.
    """
    s = t * L[seg]
    same = seg[1:] == seg[:-1]
    ln = np.where(same, s[1:] - s[:-1], 0.0)
    kap = np.full(len(z), np.nan)
    inner = np.zeros(len(z), bool)
    inner[1:-1] = same[:-1] & same[1:]
    i = np.flatnonzero(inner)
    l1, l2 = ln[i - 1], ln[i]
    with np.errstate(invalid="ignore", divide="ignore"):
        chord = z[i - 1] + (z[i + 1] - z[i - 1]) * l1 / (l1 + l2)
        kap[i] = 2.0 * (z[i] - chord) / (l1 * l2)
    k0, k1 = kap[:-1], kap[1:]
    unknown = np.isnan(k0) & np.isnan(k1)  # (an end interval uses its inner end)
    up = np.fmax(np.fmax(k0, k1), 0.0)  # bulging up: the chord dips under the path
    down = np.fmax(np.fmax(-k0, -k1), 0.0)
    # x 4: a bend concentrated inside the interval shows at its ends' 3-point estimates spread over
    # twice its length, and a kink's chord is off by L dtheta / 4 against the estimate's L dtheta / 16
    dev2 = ln * ln / 2.0
    need = (up * dev2 > gouge_s) | (down * dev2 > tol_s) | (unknown & (ln > 0))
    return same & need & (0.5 * ln > min_step_mm)


def drop_segments(
    dropper: BallDropper | DropCutter,
    p0: np.ndarray,
    p1: np.ndarray,
    *,
    step_mm: float,
    tol_mm: float,
    gouge_mm: float | None = None,
    min_step_mm: float = 0.01,
    simplify: bool = True,
) -> list[np.ndarray]:
    """Tool-tip polylines along straight xy segments.

    Parameters
    ----------
    dropper : BallDropper or DropCutter
    p0, p1 : (k, 2) float
        Segment ends, mm.
    step_mm : float
        Starting sample spacing. An interval is tested at its midpoint unless the second
        differences of the samples next to it say its chord is within tolerance; a tested midpoint
        is kept, and the two halves are tested in turn where it was off the chord by more than
        twice the tolerance on the material side, or four times it on the dip side (a smooth
        path's halves are off by a quarter), down to ``min_step_mm``.
    tol_mm : float
        Tolerance on the material side (the polyline above the dropped path), mm: half for the
        sampling, half for the simplification. ``inf``: no refinement (plain samples).
    gouge_mm : float, optional
        Tolerance on the dip side (the polyline below the dropped path: into the surface), mm,
        split the same way; default ``tol_mm``.
    simplify : bool
        Drop the samples a Douglas-Peucker pass on z(t) finds within half the tolerances.

    Returns
    -------
    list of (m_i, 3) float
        Tool-tip points, mm, from ``p0[i]`` to ``p1[i]``.
    """
    p0 = np.asarray(p0, float).reshape(-1, 2)
    p1 = np.asarray(p1, float).reshape(-1, 2)
    if len(p0) == 0:
        return []
    gouge_mm = tol_mm if gouge_mm is None else gouge_mm
    L = np.linalg.norm(p1 - p0, axis=1)
    half = 0.5 if simplify else 1.0
    tol_s, gouge_s = half * tol_mm, half * gouge_mm
    seg, t, z = _initial_samples(dropper, p0, p1, L, step_mm)
    if np.isfinite(tol_mm):
        for _ in range(40):
            need = _refine_round(seg, t, z, L, tol_s, gouge_s, min_step_mm)
            if not need.any():
                break
            idx = np.flatnonzero(need)
            sm, tm = seg[idx], 0.5 * (t[idx] + t[idx + 1])
            zm = dropper.drop(p0[sm] + (p1 - p0)[sm] * tm[:, None])
            seg, t, z = np.insert(seg, idx + 1, sm), np.insert(t, idx + 1, tm), np.insert(z, idx + 1, zm)
    bounds = np.flatnonzero(np.diff(seg)) + 1
    out = []
    for i, (tt, zz) in enumerate(zip(np.split(t, bounds), np.split(z, bounds), strict=True)):
        if simplify and len(tt) > 2:
            keep = _douglas_peucker(tt * L[i], zz, 0.5 * tol_mm, 0.5 * gouge_mm)
            tt, zz = tt[keep], zz[keep]
        xy = p0[i] + (p1[i] - p0[i]) * tt[:, None]
        out.append(np.column_stack([xy, zz]))
    return out


def _douglas_peucker(s: np.ndarray, z: np.ndarray, tol: float, gouge: float) -> np.ndarray:
    """Indices kept so that z(s) lies within ``gouge`` above and ``tol`` below the kept polyline."""
    n = len(s)
    keep = np.zeros(n, bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        ss, zz = s[i + 1 : j], z[i + 1 : j]
        w = (ss - s[i]) / (s[j] - s[i]) if s[j] > s[i] else np.zeros_like(ss)
        dev = zz - (z[i] + w * (z[j] - z[i]))
        excess = np.maximum(dev / gouge if gouge > 0 else np.where(dev > 0, np.inf, 0.0), -dev / tol)
        m = int(np.argmax(excess))
        if excess[m] > 1.0:
            k = i + 1 + m
            keep[k] = True
            stack.append((i, k))
            stack.append((k, j))
    return np.flatnonzero(keep)


# -- ordering --------------------------------------------------------------------------------------


def order_segments(
    p0: np.ndarray, p1: np.ndarray, *, start: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy nearest-endpoint order of segments.

    Parameters
    ----------
    p0, p1 : (k, 2) float
    start : (2,) float, optional
        Where the tool starts (default: the first segment's start).

    Returns
    -------
    order : (k,) int
        Segment indices in machining order.
    reverse : (k,) bool
        True where a segment is machined from ``p1`` to ``p0``. On a convex region's passes this
        is the zig-zag: the nearest free end is always the next pass's near end.
    """
    k = len(p0)
    if k == 0:
        return np.zeros(0, int), np.zeros(0, bool)
    # both ends of every segment as complex numbers, starts first: one |z - cur| and one argmin
    # per step (the first minimum is a start on a tie, as "an end only if strictly nearer")
    ends = np.concatenate([p0[:, 0] + 1j * p0[:, 1], p1[:, 0] + 1j * p1[:, 1]])
    used = np.zeros(2 * k)  # 0, or inf once the segment is taken
    order = np.empty(k, int)
    rev = np.zeros(k, bool)
    c = p0[0] if start is None else np.asarray(start, float)
    cur = complex(c[0], c[1])
    for i in range(k):
        m = int(np.argmin(np.abs(ends - cur) + used))
        j, r = (m - k, True) if m >= k else (m, False)
        order[i], rev[i] = j, r
        used[j] = used[j + k] = np.inf
        cur = ends[j] if r else ends[j + k]
    return order, rev


# -- linking ---------------------------------------------------------------------------------------


@dataclass
class _Builder:
    xyz: list = field(default_factory=list)
    kind: list = field(default_factory=list)
    feed: list = field(default_factory=list)

    def add(self, pts: np.ndarray, kind: int, feed: float) -> None:
        pts = np.asarray(pts, float).reshape(-1, 3)
        if len(pts) == 0:
            return
        self.xyz.append(pts)
        self.kind.append(np.full(len(pts), kind, np.int8))
        self.feed.append(np.full(len(pts), feed))

    def descend(self, p: np.ndarray, z_stop: float, plunge_feed: float) -> None:
        """Rapid down to ``z_stop`` above ``p`` (if it is above), then feed to ``p``."""
        if z_stop > p[2]:
            self.add([[p[0], p[1], z_stop]], RAPID, np.nan)
        self.add([p], PLUNGE, plunge_feed)


@dataclass(frozen=True)
class _Links:
    """The gaps between consecutive polylines: stay-down links or retract heights."""

    down: dict  # gap index -> (m, 3) fed link
    retract_z: np.ndarray  # per gap: the traverse height
    approach_z: np.ndarray  # per polyline: where the rapid descent to its start stops


def _plan_links(
    polys, *, dropper, clear: Clearance, inside, feed, fplunge, rapid, step_mm, tol_mm, gouge_mm
) -> _Links:
    ends = np.array([p[-1, :2] for p in polys[:-1]]).reshape(-1, 2)
    starts = np.array([p[0, :2] for p in polys[1:]]).reshape(-1, 2)
    z_end = np.array([p[-1, 2] for p in polys[:-1]])
    z_start = np.array([p[0, 2] for p in polys[1:]])
    approach = clear.approach_z(np.array([p[0, :2] for p in polys]))
    approach = np.maximum(approach, [p[0, 2] for p in polys])
    z_r = np.maximum(clear.traverse_z(ends, starts), np.maximum(z_end, approach[1:]))
    gap = np.linalg.norm(starts - ends, axis=1)
    t_retract = ((z_r - z_end) + gap + (z_r - approach[1:])) / rapid * 60.0 + (approach[1:] - z_start) / max(
        fplunge, 1e-9
    ) * 60.0
    # stay-down candidates: inside the area along coarse samples, and short enough to win
    cand = gap / feed * 60.0 < t_retract
    idx = np.flatnonzero(cand)
    if len(idx):
        coarse = drop_segments(
            dropper, ends[idx], starts[idx], step_mm=step_mm, tol_mm=np.inf, simplify=False
        )
        inside_ok = np.array([bool(np.all(inside(tr[:, :2]))) for tr in coarse], bool)
        idx = idx[inside_ok]
    down = {}
    if len(idx):
        fine = drop_segments(
            dropper, ends[idx], starts[idx], step_mm=step_mm, tol_mm=tol_mm, gouge_mm=gouge_mm
        )
        for i, pl in zip(idx, fine, strict=True):
            pl = pl.copy()
            pl[0, 2], pl[-1, 2] = z_end[i], z_start[i]
            length = float(np.linalg.norm(np.diff(pl, axis=0), axis=1).sum())
            if length / feed * 60.0 < t_retract[i] and bool(np.all(inside(np.round(pl[:, :2], DECIMALS)))):
                down[int(i)] = pl
    return _Links(down, z_r, approach)


def build_program(
    name: str,
    polylines: list[np.ndarray],
    *,
    dropper: BallDropper | DropCutter,
    clearance: Clearance,
    inside: Callable[[np.ndarray], np.ndarray],
    tool: Tool,
    spindle_rpm: float,
    feed_mm_min: float,
    machine: Machine,
    safe_z_mm: float,
    step_mm: float,
    tol_mm: float,
    gouge_mm: float | None = None,
    comment: str = "",
) -> tuple[Program, dict]:
    """Link ordered cutting polylines into one program.

    Parameters
    ----------
    name : str
    polylines : list of (m_i, 3) float
        Cutting moves in machining order and direction (tool-tip points).
    dropper : BallDropper or DropCutter
        The same tool's drop cutter (links follow the drop-cutter surface).
    clearance : Clearance
        Safe rapid heights for this tool over the unmachined stock.
    inside : callable
        ``(n, 2) -> (n,) bool`` of the area: a stay-down link must stay inside.
    tool, spindle_rpm, feed_mm_min, machine :
        The feed is rounded to 0.1 mm/min (as written); the plunge runs at the machine's
        ``plunge_feed_fraction`` of it.
    safe_z_mm : float
        The job's safe height (tool tip): the program starts there above its first entry and ends
        there above its last point.
    step_mm, tol_mm, gouge_mm : float
        Sampling of stay-down links, as :func:`drop_segments`.

    Returns
    -------
    program : Program
    info : dict
        ``stay_down_links``, ``retract_links``.

    Notes
    -----
    A gap is linked down when every sample of the link lies inside the area and that takes less
    time than the retract: rapid up to the traverse height (:meth:`Clearance.traverse_z`), across,
    down to :meth:`Clearance.approach_z` above the entry, and a plunge at the plunge feed.
    """
    feed = round(float(feed_mm_min), 1)
    fplunge = round(feed * machine.plunge_feed_fraction, 1)
    kin = Kinematics.of(machine)
    polys = [np.asarray(p, float) for p in polylines if len(p)]
    info = {"stay_down_links": 0, "retract_links": 0}
    if not polys:
        e = np.zeros((0, 3))
        return Program(name, e, np.zeros(0, np.int8), np.zeros(0), tool, spindle_rpm, kin, comment), info
    links = _plan_links(
        polys,
        dropper=dropper,
        clear=clearance,
        inside=inside,
        feed=feed,
        fplunge=fplunge,
        rapid=kin.rapid_mm_min,
        step_mm=step_mm,
        tol_mm=tol_mm,
        gouge_mm=gouge_mm,
    )
    top = float(safe_z_mm)  # clears everything: a traverse there is always safe
    links = _Links(links.down, np.minimum(links.retract_z, top), np.minimum(links.approach_z, top))
    b = _Builder()
    first = polys[0][0]
    b.add([[first[0], first[1], top]], RAPID, np.nan)  # the start point (not a move)
    b.descend(first, float(links.approach_z[0]), fplunge)
    for i, p in enumerate(polys):
        b.add(p[1:], CUT, feed)
        if i == len(polys) - 1:
            break
        if i in links.down:
            b.add(links.down[i][1:], LINK, feed)
            info["stay_down_links"] += 1
            continue
        nxt, zr = polys[i + 1][0], float(links.retract_z[i])
        b.add([[p[-1, 0], p[-1, 1], zr], [nxt[0], nxt[1], zr]], RAPID, np.nan)
        b.descend(nxt, float(links.approach_z[i + 1]), fplunge)
        info["retract_links"] += 1
    last = polys[-1][-1]
    b.add([[last[0], last[1], top]], RAPID, np.nan)
    xyz = np.round(np.concatenate(b.xyz), DECIMALS)
    kind = np.concatenate(b.kind)[1:]
    fd = np.concatenate(b.feed)[1:]
    return Program(name, xyz, kind, fd, tool, float(spindle_rpm), kin, comment), info
