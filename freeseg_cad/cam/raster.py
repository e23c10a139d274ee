"""Raster (zig-zag) passes of one area, clipped to it, as straight xy segments.

:func:`raster_segments` places passes at a pass direction and spacing across an extent, the first
and last on the extent's edges; :func:`passes_at` takes the offsets across the passes explicitly
(the adaptive step-over raster of the ``constant_scallop`` baseline). The parts of each pass inside
the area are found by sampling ``inside`` along it, the boundary crossings refined by bisection,
and the ends stepped inside so that the written (rounded) coordinates stay in the area.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .gcode import DECIMALS

__all__ = ["rotate", "unrotate", "Segments", "raster_segments", "passes_at"]


def rotate(xy: np.ndarray, angle_deg: float) -> np.ndarray:
    """(x, y) -> (a, c): a along the passes (at ``angle_deg`` from +x), c across."""
    t = math.radians(angle_deg)
    c, s = math.cos(t), math.sin(t)
    xy = np.asarray(xy, float)
    return np.column_stack([xy[:, 0] * c + xy[:, 1] * s, -xy[:, 0] * s + xy[:, 1] * c])


def unrotate(ac: np.ndarray, angle_deg: float) -> np.ndarray:
    """(a, c) -> (x, y)."""
    t = math.radians(angle_deg)
    c, s = math.cos(t), math.sin(t)
    ac = np.asarray(ac, float)
    return np.column_stack([ac[:, 0] * c - ac[:, 1] * s, ac[:, 0] * s + ac[:, 1] * c])


@dataclass(frozen=True)
class Segments:
    """Straight pass segments inside one region.

    Attributes
    ----------
    p0, p1 : (k, 2) float
        Start and end xy, mm (in pass direction: increasing ``a``).
    pass_index : (k,) int
    angle_deg : float
    spacing_mm : float
        Actual spacing of the passes (the planned step-over, made even across the region).
    """

    p0: np.ndarray
    p1: np.ndarray
    pass_index: np.ndarray
    angle_deg: float
    spacing_mm: float

    def __len__(self) -> int:
        return int(len(self.p0))

    @property
    def lengths_mm(self) -> np.ndarray:
        return np.linalg.norm(self.p1 - self.p0, axis=1)

    def __add__(self, other: Segments) -> Segments:
        """Both sets of passes (the pass indices of ``other`` follow those of ``self``)."""
        off = int(self.pass_index.max()) + 1 if len(self) else 0
        return Segments(
            np.concatenate([self.p0, other.p0]),
            np.concatenate([self.p1, other.p1]),
            np.concatenate([self.pass_index, other.pass_index + off]),
            self.angle_deg,
            max(self.spacing_mm, other.spacing_mm),
        )


def _slab(a_dir: np.ndarray, c_off: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """a-interval where ``a * a_dir + c_off`` lies in [lo, hi]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - c_off) / a_dir
        t1 = (hi - c_off) / a_dir
    amin = np.where(
        np.abs(a_dir) < 1e-12, np.where((c_off >= lo) & (c_off <= hi), -np.inf, np.inf), np.minimum(t0, t1)
    )
    amax = np.where(
        np.abs(a_dir) < 1e-12, np.where((c_off >= lo) & (c_off <= hi), np.inf, -np.inf), np.maximum(t0, t1)
    )
    return amin, amax


def raster_segments(
    inside: Callable[[np.ndarray], np.ndarray],
    *,
    angle_deg: float,
    spacing_mm: float,
    extent: tuple[float, float, float, float],
    domain: tuple[float, float, float, float],
    sample_mm: float = 0.25,
    bisect: int = 12,
    min_length_mm: float = 1e-3,
) -> Segments:
    """Zig-zag passes of one region, clipped to it.

    Parameters
    ----------
    inside : callable
        ``(n, 2) xy -> (n,) bool``, True inside the region.
    angle_deg : float
        Pass direction from +x.
    spacing_mm : float
        Largest allowed pass spacing (the step-over).
    extent : (a0, a1, c0, c1)
        The region's extent in rotated coordinates (a along, c across the passes), mm.
    domain : (x0, x1, y0, y1)
        The surface's domain; passes are clipped to it.
    sample_mm : float
        Spacing of the membership samples along a pass; crossings are refined by ``bisect``
        halvings (to ``sample_mm / 2**bisect``).

    Returns
    -------
    Segments
        Passes at ``c0 + k * s`` for ``k = 0..K`` with ``s = (c1 - c0) / K <= spacing_mm``: the
        first and last on the region's extreme, so the tool centre reaches the boundary. Where
        none of them crosses the region (a sliver narrower than the spacing lies between two
        passes), the passes halfway between them instead (one through the middle of a sliver).
    """
    a_lo, a_hi, c_lo, c_hi = extent
    K = max(1, int(math.ceil((c_hi - c_lo) / spacing_mm - 1e-9)))
    s = (c_hi - c_lo) / K if c_hi > c_lo else spacing_mm
    cs = c_lo + s * np.arange(K + 1)
    opts = (inside, angle_deg, s, a_lo, a_hi, domain, sample_mm, bisect, min_length_mm)
    seg = _passes(cs, *opts)
    if len(seg) == 0 and c_hi > c_lo:
        seg = _passes(cs[:-1] + 0.5 * s, *opts)
    return seg


def passes_at(
    inside: Callable[[np.ndarray], np.ndarray],
    offsets_mm: np.ndarray,
    *,
    angle_deg: float,
    along: tuple[float, float],
    domain: tuple[float, float, float, float],
    sample_mm: float = 0.25,
    bisect: int = 12,
    min_length_mm: float = 1e-3,
) -> Segments:
    """The parts inside an area of passes at given offsets across the pass direction.

    Parameters
    ----------
    inside : callable
        ``(n, 2) xy -> (n,) bool``.
    offsets_mm : (k,) float
        ``c`` of each pass (rotated coordinates: ``a`` along, ``c`` across the passes), increasing.
    angle_deg : float
    along : (a0, a1)
        Extent along the passes.
    domain : (x0, x1, y0, y1)
    sample_mm, bisect, min_length_mm :
        As :func:`raster_segments`.

    Returns
    -------
    Segments
        ``spacing_mm`` is the largest gap between consecutive offsets.
    """
    cs = np.asarray(offsets_mm, float)
    gap = float(np.diff(cs).max()) if len(cs) > 1 else 0.0
    return _passes(cs, inside, angle_deg, gap, along[0], along[1], domain, sample_mm, bisect, min_length_mm)


def _passes(cs, inside, angle_deg, s, a_lo, a_hi, domain, sample_mm, bisect, min_length_mm) -> Segments:
    """The parts inside the region of the passes at offsets ``cs`` (see :func:`raster_segments`)."""
    t = math.radians(angle_deg)
    ct, st = math.cos(t), math.sin(t)
    x0, x1, y0, y1 = domain
    # x = a ct - c st ; y = a st + c ct
    ax0, ax1 = _slab(np.full(len(cs), ct), -cs * st, x0, x1)
    ay0, ay1 = _slab(np.full(len(cs), st), cs * ct, y0, y1)
    amin = np.maximum.reduce([ax0, ay0, np.full(len(cs), a_lo)])
    amax = np.minimum.reduce([ax1, ay1, np.full(len(cs), a_hi)])
    ok = amax > amin
    cs, amin, amax, kidx = cs[ok], amin[ok], amax[ok], np.flatnonzero(ok)
    if len(cs) == 0:
        e = np.zeros((0, 2))
        return Segments(e, e, np.zeros(0, int), angle_deg, s)
    # shrink a hair so the end samples sit inside the domain
    eps = 1e-9 * max(1.0, abs(x1 - x0) + abs(y1 - y0))
    amin, amax = amin + eps, amax - eps
    n = np.maximum(2, np.ceil((amax - amin) / sample_mm).astype(int) + 1)
    pid = np.repeat(np.arange(len(cs)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    j = np.arange(pid.size) - start
    a = amin[pid] + (amax - amin)[pid] * j / (n[pid] - 1)
    ac = np.column_stack([a, cs[pid]])
    ins = np.asarray(inside(unrotate(ac, angle_deg)), bool)
    first = j == 0
    last = j == n[pid] - 1
    prev_in = np.concatenate([[False], ins[:-1]]) & ~first
    next_in = np.concatenate([ins[1:], [False]]) & ~last
    starts = np.flatnonzero(ins & ~prev_in)
    ends = np.flatnonzero(ins & ~next_in)
    a0 = a[starts].copy()
    a1 = a[ends].copy()

    def refine(i_in: np.ndarray, i_out: np.ndarray, c: np.ndarray) -> np.ndarray:
        lo, hi = a[i_in].copy(), a[i_out].copy()
        for _ in range(bisect):
            mid = 0.5 * (lo + hi)
            m_in = np.asarray(inside(unrotate(np.column_stack([mid, c]), angle_deg)), bool)
            lo = np.where(m_in, mid, lo)
            hi = np.where(m_in, hi, mid)
        return lo

    c = cs[pid[starts]]
    rs = ~first[starts]
    if rs.any():
        a0[rs] = refine(starts[rs], starts[rs] - 1, c[rs])
    re_ = ~last[ends]
    if re_.any():
        a1[re_] = refine(ends[re_], ends[re_] + 1, c[re_])
    # the ends as written (rounded to DECIMALS) must stay inside: where rounding puts one outside,
    # step it in by 20 rounding units, then 4x more at a time (never past the segment's middle)
    mid_a = 0.5 * (a0 + a1)
    out = []
    for a_end, sign in ((a0, 1.0), (a1, -1.0)):
        p = np.round(unrotate(np.column_stack([a_end, c]), angle_deg), DECIMALS)
        nudge = np.full(len(a_end), 5 * 10.0**-DECIMALS)
        for _ in range(8):
            bad = ~np.asarray(inside(p), bool)
            if not bad.any():
                break
            nudge[bad] *= 4
            a_try = a_end + sign * nudge
            a_try = np.minimum(a_try, mid_a) if sign > 0 else np.maximum(a_try, mid_a)
            p[bad] = np.round(unrotate(np.column_stack([a_try[bad], c[bad]]), angle_deg), DECIMALS)
        out.append(p)
    p0, p1 = out
    keep = np.linalg.norm(p1 - p0, axis=1) >= min_length_mm
    return Segments(p0[keep], p1[keep], kidx[pid[starts]][keep], angle_deg, s)
