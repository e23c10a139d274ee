"""A height field (z-map) and the exact lower envelope of a ball swept along straight 3D moves.

A ball of radius R whose tip moves from P0 to P1 sweeps a capsule: every point within R of the
segment of ball centres C0 = P0 + R ez .. C1 = P1 + R ez. At a grid node q = (x, y) the material
left is the least z of every capsule over q. For a chain of moves (a program) that least z comes,
at each node, either from the *cylinder* part of one move (the lowest point of the vertical line
through q inside the infinite cylinder around the move, when its foot on the axis lies within the
move) or from the *sphere* at one vertex of the chain. A vertex sphere is the lowest only where
the contact direction n (from the centre to the contact point) satisfies n . a >= 0 and n . b <= 0
for the incoming and outgoing directions a and b (the one-sided derivatives of the height along the
chain change sign there), and n_z <= 0: a spherical polygon, empty over a convex bend, a thin wedge
over a gentle one, a half sphere at either end of the chain. Each part is evaluated only over the
grid nodes of a rectangle that holds its xy shadow (for a vertex, the exact extremes of that
spherical polygon), so a chain of short moves with a large ball costs about its swept area, not one
ball disc per move.

Everything is numpy over (part, node) pairs, in chunks, reduced with ``np.minimum.at``; no Python
loop per node or per move. This module imports no OpenCascade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Grid",
    "Patch",
    "Pieces",
    "chain_pieces",
    "capsule_pieces",
    "envelope",
    "min_clearance",
    "window",
    "transfer_polyline",
]

_EZ = np.array([0.0, 0.0, 1.0])
_FOOT_TOL = 1e-9  # mm beyond a move's ends that its cylinder part is still used (rounding at shared ends)
_CHUNK = 1 << 18  # (part, node) pairs per numpy pass


@dataclass(frozen=True)
class Grid:
    """Nodes ``(x0 + i dx, y0 + j dy)``, ``i < nx``, ``j < ny``; arrays are indexed ``[j, i]``.

    Attributes
    ----------
    x0, y0 : float
        The first node, mm.
    dx, dy : float
        Node spacing, mm.
    nx, ny : int
    """

    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int

    @classmethod
    def covering(cls, box: tuple[float, float, float, float], cell_mm: float) -> Grid:
        """Nodes on ``box = (x0, x1, y0, y1)`` with both edges on nodes, spacing at most ``cell_mm``."""
        x0, x1, y0, y1 = (float(a) for a in box)
        if not (cell_mm > 0 and x1 > x0 and y1 > y0):
            raise ValueError(f"need cell_mm > 0 and a box with extent, got {cell_mm}, {box}")
        nx = int(math.ceil((x1 - x0) / cell_mm - 1e-9)) + 1
        ny = int(math.ceil((y1 - y0) / cell_mm - 1e-9)) + 1
        return cls(x0, y0, (x1 - x0) / (nx - 1), (y1 - y0) / (ny - 1), nx, ny)

    @property
    def xs(self) -> np.ndarray:
        """(nx,) node x, mm (the last exactly ``x0 + (nx - 1) dx``, as the box's edge)."""
        return np.linspace(self.x0, self.x0 + self.dx * (self.nx - 1), self.nx)

    @property
    def ys(self) -> np.ndarray:
        return np.linspace(self.y0, self.y0 + self.dy * (self.ny - 1), self.ny)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def cell_mm(self) -> float:
        return max(self.dx, self.dy)

    @property
    def cell_area_mm2(self) -> float:
        return self.dx * self.dy


@dataclass(frozen=True)
class Patch:
    """Heights on a window ``[row0:row0 + h, col0:col0 + w]`` of a grid; +inf where nothing reached."""

    row0: int
    col0: int
    z: np.ndarray

    def lower(self, full: np.ndarray) -> np.ndarray:
        """``full`` lowered in place to this patch where it is lower; returns ``full``."""
        h, w = self.z.shape
        win = full[self.row0 : self.row0 + h, self.col0 : self.col0 + w]
        np.minimum(win, self.z, out=win)
        return full

    def lower_from(self, full: np.ndarray) -> Patch:
        """This patch lowered in place to ``full``'s values on its window (a cap); returns self."""
        h, w = self.z.shape
        np.minimum(self.z, full[self.row0 : self.row0 + h, self.col0 : self.col0 + w], out=self.z)
        return self


@dataclass(frozen=True)
class Pieces:
    """Parts of swept balls, each with the rectangle of grid nodes it is evaluated on.

    Attributes
    ----------
    sphere : (k,) bool
        A ball at ``centre`` (True) or the cylinder of a move from ``centre`` along ``axis``.
    centre, axis : (k, 3) float
        Ball centre (mm); unit move direction (cylinders).
    length, radius : (k,) float
        The move's 3D length (cylinders), the ball radius, mm.
    origin, frame : (k, 2) float
        The rectangle's origin (xy, mm) and unit along-direction.
    along, across : (k, 2) float
        Its ``[lo, hi]`` along ``frame`` and across it (``(-frame_y, frame_x)``), mm.
    owner : (k,) int
        The move it belongs to.
    """

    sphere: np.ndarray
    centre: np.ndarray
    axis: np.ndarray
    length: np.ndarray
    radius: np.ndarray
    origin: np.ndarray
    frame: np.ndarray
    along: np.ndarray
    across: np.ndarray
    owner: np.ndarray

    def __len__(self) -> int:
        return int(len(self.sphere))

    @staticmethod
    def concat(parts: list[Pieces]) -> Pieces:
        names = Pieces.__dataclass_fields__
        return Pieces(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in names})

    def take(self, idx) -> Pieces:
        return Pieces(**{k: getattr(self, k)[idx] for k in Pieces.__dataclass_fields__})


def _unit_xy(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.hypot(v[:, 0], v[:, 1])
    ok = n > 1e-12
    u = np.zeros((len(v), 2))
    u[ok] = v[ok, :2] / n[ok, None]
    return u, ok


def _cylinders(c0: np.ndarray, d: np.ndarray, length: np.ndarray, r: np.ndarray, owner: np.ndarray) -> Pieces:
    """The cylinder part of each non-vertical move: its nodes lie within [-R, R] across and
    ``[min(0, R dz), Lxy + max(0, R dz)]`` along (the lower half circle at a foot projects ahead by
    ``R sin(phi) dz``)."""
    u, ok = _unit_xy(d)
    lxy = np.hypot(d[:, 0], d[:, 1]) * length
    ok &= lxy > 1e-9
    c0, d, length, r, owner, u, lxy = c0[ok], d[ok], length[ok], r[ok], owner[ok], u[ok], lxy[ok]
    rz = r * d[:, 2]
    k = len(c0)
    return Pieces(
        np.zeros(k, bool),
        c0,
        d,
        length,
        r,
        c0[:, :2].copy(),
        u,
        np.column_stack([np.minimum(0.0, rz), lxy + np.maximum(0.0, rz)]),
        np.column_stack([-r, r]),
        owner,
    )


def _vertices(c: np.ndarray, a: np.ndarray, b: np.ndarray, r: np.ndarray, owner: np.ndarray) -> Pieces:
    """The ball at each vertex ``c``, on the nodes where it can be the lowest part of the chain.

    ``a`` is the incoming unit direction (zero at the start of a chain), ``b`` the outgoing one
    (zero at its end). The contact directions n with n.a >= 0, n.b <= 0, n_z <= 0 form a convex
    spherical polygon; the extremes of n's along- and across-components over it are among its
    corners (pairwise crossings of the three great circles) and the critical points on its edges
    (the projections of the two directions onto each circle's plane), 18 candidates in all.
    """
    k = len(c)
    u, ok = _unit_xy(a)
    ub, okb = _unit_xy(b)
    u[~ok & okb] = ub[~ok & okb]
    u[~ok & ~okb] = (1.0, 0.0)
    m = np.stack([a, -b, np.broadcast_to(-_EZ, (k, 3))], axis=1)  # (k, 3, 3) constraint normals
    w = np.stack(
        [np.column_stack([u, np.zeros(k)]), np.column_stack([-u[:, 1], u[:, 0], np.zeros(k)])], axis=1
    )
    cand = []
    for i, j in ((0, 1), (0, 2), (1, 2)):
        cand.append(np.cross(m[:, i], m[:, j]))
    for i in range(3):
        for q in range(2):
            cand.append(w[:, q] - np.einsum("ki,ki->k", w[:, q], m[:, i])[:, None] * m[:, i])
    cand = np.stack(cand, axis=1)  # (k, 9, 3)
    norm = np.linalg.norm(cand, axis=2, keepdims=True)
    good = norm[..., 0] > 1e-12
    cand = np.where(good[..., None], cand / np.where(good, norm[..., 0], 1.0)[..., None], 0.0)
    cand = np.concatenate([cand, -cand], axis=1)
    good = np.concatenate([good, good], axis=1)
    feas = good & (np.einsum("kci,kmi->kcm", cand, m) >= -1e-9).all(axis=2)
    keep = feas.any(axis=1)
    al = np.einsum("kci,ki->kc", cand, w[:, 0])
    ac = np.einsum("kci,ki->kc", cand, w[:, 1])
    big = np.where(feas, 0.0, np.inf)
    pad = 1e-9
    along = np.column_stack([(al + big).min(axis=1) - pad, (al - big).max(axis=1) + pad]) * r[:, None]
    across = np.column_stack([(ac + big).min(axis=1) - pad, (ac - big).max(axis=1) + pad]) * r[:, None]
    sel = keep
    return Pieces(
        np.ones(int(sel.sum()), bool),
        c[sel],
        np.zeros((int(sel.sum()), 3)),
        np.zeros(int(sel.sum())),
        r[sel],
        c[sel, :2].copy(),
        u[sel],
        along[sel],
        across[sel],
        owner[sel],
    )


def _moves(tips: np.ndarray, radius: np.ndarray, owner: np.ndarray | None):
    tips = np.asarray(tips, float).reshape(-1, 3)
    r = np.asarray(radius, float).reshape(-1)
    if len(tips) < 2:
        return None
    if len(r) != len(tips) - 1:
        raise ValueError(f"{len(tips)} positions need {len(tips) - 1} radii, got {len(r)}")
    return _segments(tips[:-1], tips[1:], r, np.arange(len(r)) if owner is None else np.asarray(owner, int))


def _segments(p0: np.ndarray, p1: np.ndarray, r: np.ndarray, own: np.ndarray):
    length = np.linalg.norm(p1 - p0, axis=1)
    keep = length > 0
    if not keep.any():
        return None
    p0, p1, r, own, length = p0[keep], p1[keep], r[keep], own[keep], length[keep]
    c0 = p0 + r[:, None] * _EZ
    d = (p1 - p0) / length[:, None]
    return p0, p1, r, own, length, c0, c0 + (p1 - p0), d


def chain_pieces(tips: np.ndarray, radius: np.ndarray, *, owner: np.ndarray | None = None) -> Pieces:
    """The parts whose minimum is the envelope of a ball run along a polyline.

    Parameters
    ----------
    tips : (n, 3) float
        Tool-tip positions, mm; move ``i`` runs from ``tips[i]`` to ``tips[i + 1]``.
    radius : (n - 1,) float
        Ball radius during each move, mm (a change of radius breaks the chain there).
    owner : (n - 1,) int, optional
        Move numbers to carry (default ``0 .. n - 2``).

    Returns
    -------
    Pieces
        One cylinder per non-vertical move and one ball per chain end and per bend whose
        spherical polygon is not empty.
    """
    mv = _moves(tips, radius, owner)
    if mv is None:
        return _no_pieces()
    p0, p1, r, own, length, c0, c1, d = mv
    m = len(r)
    linked = (r[:-1] == r[1:]) & (p1[:-1] == p0[1:]).all(axis=1)
    zero = np.zeros((m, 3))
    start = np.r_[True, ~linked]
    end = np.r_[~linked, True]
    bend = linked & ~(
        (np.linalg.norm(np.cross(d[:-1], d[1:]), axis=1) < 1e-12) & ((d[:-1] * d[1:]).sum(1) > 0)
    )
    j = np.nonzero(bend)[0]
    parts = [
        _cylinders(c0, d, length, r, own),
        _vertices(c0[start], zero[start], d[start], r[start], own[start]),
        _vertices(c1[end], d[end], zero[end], r[end], own[end]),
        _vertices(c1[j], d[j], d[j + 1], r[j], own[j]),
    ]
    return Pieces.concat(parts)


def capsule_pieces(
    p0: np.ndarray, p1: np.ndarray, radius: np.ndarray, *, owner: np.ndarray | None = None
) -> Pieces:
    """Each move's own capsule: its cylinder and the two end half-balls.

    Parameters
    ----------
    p0, p1 : (m, 3) float
        Tool tips at the start and end of each move, mm.
    radius : (m,) float
    owner : (m,) int, optional
        Default ``0 .. m - 1``.
    """
    p0 = np.asarray(p0, float).reshape(-1, 3)
    p1 = np.asarray(p1, float).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radius, float), (len(p0),)).copy()
    mv = _segments(p0, p1, r, np.arange(len(p0)) if owner is None else np.asarray(owner, int))
    if mv is None:
        return _no_pieces()
    p0, p1, r, own, length, c0, c1, d = mv
    zero = np.zeros_like(d)
    return Pieces.concat(
        [_cylinders(c0, d, length, r, own), _vertices(c0, zero, d, r, own), _vertices(c1, d, zero, r, own)]
    )


def _no_pieces() -> Pieces:
    e1, e2, e3 = np.zeros(0), np.zeros((0, 2)), np.zeros((0, 3))
    return Pieces(np.zeros(0, bool), e3, e3, e1, e1, e2, e2, e2, e2, np.zeros(0, int))


# -- nodes of each part --------------------------------------------------------------------------------


def _corners(pc: Pieces) -> np.ndarray:
    """(k, 4, 2) corners of the rectangles."""
    u = pc.frame
    v = np.column_stack([-u[:, 1], u[:, 0]])
    out = []
    for a in (0, 1):
        for b in (0, 1):
            out.append(pc.origin + pc.along[:, a, None] * u + pc.across[:, b, None] * v)
    return np.stack(out, axis=1)


def _index_range(lo, hi, origin, step, n):
    i0 = np.ceil(np.clip((lo - origin) / step - 1e-9, -1, n))
    i1 = np.floor(np.clip((hi - origin) / step + 1e-9, -1, n))
    return np.maximum(i0, 0).astype(np.int64), np.minimum(i1, n - 1).astype(np.int64)


def _slab(k, lo, hi):
    """Interval of X with ``k X in [lo, hi]`` (k may be 0: all or nothing)."""
    flat = np.abs(k) < 1e-12
    ks = np.where(flat, 1.0, k)
    a, b = lo / ks, hi / ks
    xlo, xhi = np.minimum(a, b), np.maximum(a, b)
    inside = (lo <= 0) & (hi >= 0)
    xlo = np.where(flat, np.where(inside, -np.inf, np.inf), xlo)
    xhi = np.where(flat, np.where(inside, np.inf, -np.inf), xhi)
    return xlo, xhi


def _ragged(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For counts c_k: (k repeated c_k times, 0..c_k-1 for each k)."""
    rep = np.repeat(np.arange(len(counts)), counts)
    start = np.cumsum(counts) - counts
    return rep, np.arange(int(counts.sum())) - np.repeat(start, counts)


def _spans(grid: Grid, pc: Pieces, rows: tuple[np.ndarray, np.ndarray]):
    """(part index, row j, first column, node count) of each row of each part's rectangle."""
    j0, j1 = rows
    pk, off = _ragged(np.maximum(j1 - j0 + 1, 0))
    j = j0[pk] + off
    yy = grid.y0 + grid.dy * j - pc.origin[pk, 1]
    ux, uy = pc.frame[pk, 0], pc.frame[pk, 1]
    a_lo, a_hi = _slab(ux, pc.along[pk, 0] - yy * uy, pc.along[pk, 1] - yy * uy)
    b_lo, b_hi = _slab(-uy, pc.across[pk, 0] - yy * ux, pc.across[pk, 1] - yy * ux)
    ox = pc.origin[pk, 0]
    i0, i1 = _index_range(np.maximum(a_lo, b_lo) + ox, np.minimum(a_hi, b_hi) + ox, grid.x0, grid.dx, grid.nx)
    n = i1 - i0 + 1
    keep = n > 0
    return pk[keep], j[keep], i0[keep], n[keep]


def _blocks(grid: Grid, pc: Pieces, rows: tuple[np.ndarray, np.ndarray]):
    """Spans grouped by width: per group ``(k, j, i0, off, valid)``, (p, 1) arrays, the (1, w) column
    offsets and the (p, w) mask of real nodes.

    Padding each span to its group's width (a multiple of 8, coarser for wide spans: at most ~25 %
    padding) lets the per-part constants broadcast along the rows instead of being gathered for
    every node.
    """
    pk, j, i0, n = _spans(grid, pc, rows)
    q = np.maximum(8, 2 ** np.maximum(np.floor(np.log2(np.maximum(n, 1))).astype(int) - 2, 0))
    width = (n + q - 1) // q * q
    order = np.argsort(width, kind="stable")
    pk, j, i0, n, width = pk[order], j[order], i0[order], n[order], width[order]
    cuts = np.r_[0, np.nonzero(np.diff(width))[0] + 1, len(width)]
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        if b <= a:
            continue
        off = np.arange(int(width[a]))[None, :]
        yield pk[a:b, None], j[a:b, None], i0[a:b, None], off, off < n[a:b, None]


def _sphere_heights(grid: Grid, pc: Pieces, k, j, i0, off, valid) -> np.ndarray:
    """Lower half of each ball over the nodes (+inf off the ball or the span)."""
    a = (grid.x0 + grid.dx * i0 - pc.centre[k, 0]) + grid.dx * off
    b = grid.y0 + grid.dy * j - pc.centre[k, 1]
    q = a * a
    np.subtract(pc.radius[k] ** 2 - b * b, q, out=q)
    ok = (q >= 0) & valid
    with np.errstate(invalid="ignore"):
        np.sqrt(q, out=q)
    z = np.subtract(pc.centre[k, 2], q, out=q)
    z[~ok] = np.inf
    return z


def _cylinder_heights(grid: Grid, pc: Pieces, k, j, i0, off, valid) -> np.ndarray:
    """Lowest point over each node of the infinite cylinder around each move, where its foot on the
    axis lies within the move (+inf elsewhere).

    With w = (a, b, e) from the start centre to the point and the unit axis d, the point is on the
    cylinder when ``|w|^2 - (w.d)^2 = R^2``: ``A e^2 - 2 B e + C = 0`` with ``A = dx^2 + dy^2``,
    ``s = a dx + b dy``, ``B = s dz``, ``C = a^2 + b^2 - s^2 - R^2``; the lower root
    ``e = (B - sqrt(B^2 - A C)) / A`` and its foot ``t = s + e dz``. Its rounding error is about
    ``eps R |dz| / A``; moves steeper than ``A < 0.01`` (84 degrees) use ``C / (B + sqrt(..))``
    where B > 0, which has none. No real root (the node is off the cylinder) gives NaN, which fails
    the foot test.
    """
    d = pc.axis[k]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    aa = dx * dx + dy * dy
    b = grid.y0 + grid.dy * j - pc.centre[k, 1]
    a = (grid.x0 + grid.dx * i0 - pc.centre[k, 0]) + grid.dx * off
    s = a * dx
    s += b * dy
    c = a * a
    c -= s * s
    c += b * b - pc.radius[k] ** 2
    bb = s * dz
    disc = bb * bb
    disc -= aa * c
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(disc, out=disc)
        if (aa < 0.01).any():
            e = np.where(bb > 0, c / (bb + sq), (bb - sq) / aa)
        else:
            e = np.subtract(bb, sq, out=bb)
            e *= 1.0 / aa
    t = e * dz
    t += s
    ok = (t >= -_FOOT_TOL) & (t <= pc.length[k] + _FOOT_TOL) & valid
    z = np.add(e, pc.centre[k, 2], out=e)
    z[~ok] = np.inf
    return z


def _chunks(grid: Grid, pc: Pieces):
    """Row and column ranges of every part's rectangle, and slices of parts of about
    :data:`_CHUNK` nodes each."""
    cor = _corners(pc)
    j0, j1 = _index_range(cor[..., 1].min(1), cor[..., 1].max(1), grid.y0, grid.dy, grid.ny)
    i0, i1 = _index_range(cor[..., 0].min(1), cor[..., 0].max(1), grid.x0, grid.dx, grid.nx)
    est = np.maximum(j1 - j0 + 1, 0) * np.maximum(i1 - i0 + 1, 0)
    cum = np.cumsum(est)
    cuts = np.searchsorted(cum, np.arange(_CHUNK, cum[-1] + _CHUNK, _CHUNK)) if len(cum) else []
    bounds = np.unique(np.r_[0, np.minimum(np.asarray(cuts, int) + 1, len(pc)), len(pc)])
    return (j0, j1, i0, i1), [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _passes(grid: Grid, pieces: Pieces):
    """Per chunk and kind of part: ``(sub-pieces, k, j, i, heights)`` with the padding at +inf."""
    for sel, fn in ((~pieces.sphere, _cylinder_heights), (pieces.sphere, _sphere_heights)):
        if not sel.any():
            continue
        pc = pieces.take(np.nonzero(sel)[0])
        (j0, j1, _, _), parts = _chunks(grid, pc)
        for sl in parts:
            sub = pc.take(sl)
            for k, j, i0, off, valid in _blocks(grid, sub, (j0[sl], j1[sl])):
                yield sub, k, j, i0 + off, fn(grid, sub, k, j, i0, off, valid)


def window(grid: Grid, pieces: Pieces) -> tuple[int, int, int, int] | None:
    """``(row0, row1, col0, col1)``, inclusive, of the nodes the parts' rectangles cover (None: none)."""
    if not len(pieces):
        return None
    (j0, j1, i0, i1), _ = _chunks(grid, pieces)
    live = (j1 >= j0) & (i1 >= i0)
    if not live.any():
        return None
    return int(j0[live].min()), int(j1[live].max()), int(i0[live].min()), int(i1[live].max())


def envelope(grid: Grid, pieces: Pieces) -> Patch | None:
    """The least height of all parts over every node they cover.

    Returns
    -------
    Patch or None
        On the window of nodes the parts cover (None when they cover none); +inf at the nodes of the
        window they do not reach.
    """
    win = window(grid, pieces)
    if win is None:
        return None
    r0, r1, c0, c1 = win
    h, w = r1 - r0 + 1, c1 - c0 + 1
    flat = np.full(h * w, np.inf)
    for _sub, _k, j, i, z in _passes(grid, pieces):
        ok = z < np.inf
        np.minimum.at(flat, ((j - r0) * w - c0 + i)[ok], z[ok])
    return Patch(r0, c0, flat.reshape(h, w))


def min_clearance(
    grid: Grid, pieces: Pieces, floor: np.ndarray, n_owners: int, *, where: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per owner, the least height of its parts above ``floor``, and where.

    Parameters
    ----------
    grid : Grid
    pieces : Pieces
        Usually :func:`capsule_pieces` of the moves to check.
    floor : (ny, nx) float
        The height to clear (-inf where there is nothing), mm.
    n_owners : int
    where : (ny, nx) bool, optional
        Only these nodes have a floor.

    Returns
    -------
    clearance : (n_owners,) float
        ``min over nodes of (part height - floor)``, +inf for an owner over no node with a floor.
    node : (n_owners, 2) int
        ``(j, i)`` of that node (-1 where none).
    """
    best = np.full(n_owners, np.inf)
    node = np.full((n_owners, 2), -1, np.int64)
    if not len(pieces):
        return best, node
    ff = floor.reshape(-1)
    wf = None if where is None else where.reshape(-1)
    for sub, k, j, i, z in _passes(grid, pieces):
        jj, ii = np.broadcast_arrays(j, i)
        ok = z < np.inf
        jj, ii = jj[ok], ii[ok]
        flat = jj * grid.nx + ii
        gap = z[ok] - ff[flat]
        if wf is not None:
            gap[~wf[flat]] = np.inf
        fin = gap < np.inf
        if not fin.any():
            continue
        own = np.broadcast_to(sub.owner[k], z.shape)[ok][fin]
        gap, jj, ii = gap[fin], jj[fin], ii[fin]
        np.minimum.at(best, own, gap)
        hit = gap == best[own]
        node[own[hit], 0], node[own[hit], 1] = jj[hit], ii[hit]
    return best, node


def transfer_polyline(start_mm: np.ndarray, lead_in_mm: np.ndarray) -> np.ndarray:
    """The positions of a program's lead-in, run from ``start_mm``: unknown axes carried forward.

    Parameters
    ----------
    start_mm : (3,) float
        Where the previous program left the tool tip.
    lead_in_mm : (k, 3) float
        Targets with NaN for axes the program had not set yet.

    Returns
    -------
    (k + 1, 3) float
    """
    out = [np.asarray(start_mm, float)]
    for t in np.asarray(lead_in_mm, float).reshape(-1, 3):
        out.append(np.where(np.isfinite(t), t, out[-1]))
    return np.array(out)
