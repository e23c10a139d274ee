"""3-axis ball-end raster (zig-zag) finishing over one mesh of the whole surface, with opencamlib.

The pieces, in the order the planner uses them:

- :func:`build_surface_mesh`: one triangle mesh of the whole graph surface, refined (Delaunay,
  edge-midpoint insertion) until it lies within ``tol_mm`` of the surface everywhere checked
  (edge midpoints and centroids), so fine where the surface curves sharply and coarse elsewhere.
- :class:`DropCutter`: opencamlib's ``BatchDropCutter`` on quadtree tiles, each given only the
  triangles under the tile grown by the tool radius (see the class notes for the measurements).
- :func:`raster_segments`: the passes of a region at a raster angle and spacing, clipped to the
  region with ``locate`` (boundary crossings refined by bisection), as straight xy segments.
- :func:`drop_segments`: tool-tip heights along segments, sampled adaptively until the chord
  between samples is within a tolerance, then simplified (Douglas-Peucker on z(t)).
- :func:`order_segments` and :func:`build_program`: greedy nearest-endpoint ordering (a zig-zag on
  a convex region) and linking: stay down over the surface (the link dropped like a pass) when the
  gap is inside the region and that is faster than a retract, else retract to a clearance above
  the highest tool tip under the traverse, rapid across, rapid down and plunge at feed.

Everything here is numpy/scipy/opencamlib; no OpenCascade.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..surface import BSplineSurface
from .gcode import CUT, DECIMALS, LINK, PLUNGE, RAPID, Program
from .library import Machine, Tool

__all__ = [
    "SurfaceMesh",
    "build_surface_mesh",
    "DropCutter",
    "Segments",
    "raster_segments",
    "drop_segments",
    "order_segments",
    "build_program",
    "rotate",
    "unrotate",
]


# -- mesh ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceMesh:
    """A triangle mesh of a graph surface.

    Attributes
    ----------
    vertices : (n, 3) float
        On the surface, mm.
    triangles : (m, 3) int
        Counter-clockwise seen from +z.
    tol_mm : float
        Largest vertical distance to the surface found at the checked points (edge midpoints and
        centroids) when refinement stopped; below the requested tolerance unless ``max_rounds``
        ran out.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    tol_mm: float

    @property
    def n_triangles(self) -> int:
        return int(len(self.triangles))


def _delaunay(xy: np.ndarray) -> np.ndarray:
    from scipy.spatial import Delaunay

    tri = Delaunay(xy, qhull_options="Qbb Qc Qz Q12").simplices
    p = xy[tri]
    area2 = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 2, 0] - p[:, 0, 0]) * (
        p[:, 1, 1] - p[:, 0, 1]
    )
    tri = tri[np.abs(area2) > 1e-12]
    flip = area2[np.abs(area2) > 1e-12] < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return tri


def build_surface_mesh(
    surface: BSplineSurface,
    *,
    tol_mm: float,
    max_edge_mm: float = 2.0,
    max_rounds: int = 12,
    progress: Callable[[str], None] | None = None,
) -> SurfaceMesh:
    """Mesh a graph surface within ``tol_mm`` (vertically) of it.

    Parameters
    ----------
    surface : BSplineSurface
        Graph ``z = f(x, y)``, ``u = x``, ``v = y`` (mm).
    tol_mm : float
        Chord tolerance: the mesh is refined where the surface at an edge midpoint or a triangle
        centroid is farther than this from the mesh.
    max_edge_mm : float
        Spacing of the starting grid (and so the longest edges).
    max_rounds : int

    Returns
    -------
    SurfaceMesh

    Notes
    -----
    A uniform grid fine enough for the sharpest pit of the ``paper`` workpiece (radius 1.5 mm:
    0.24 mm spacing at 5 µm) has ~340k triangles on 100 x 100 mm; the drop cutter's cost grows
    with the triangles under the tool, so this mesh is fine only where the curvature asks for it
    (a few 10k triangles for that part).
    """
    x0, x1, y0, y1 = surface.domain
    nx = max(2, int(math.ceil((x1 - x0) / max_edge_mm)) + 1)
    ny = max(2, int(math.ceil((y1 - y0) / max_edge_mm)) + 1)
    gx, gy = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    xy = np.column_stack([X.ravel(), Y.ravel()])
    z = surface.height(xy[:, 0], xy[:, 1])
    worst = 0.0
    for _ in range(max_rounds):
        tri = _delaunay(xy)
        edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
        edges.sort(axis=1)
        edges, inverse = np.unique(edges, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        mid = 0.5 * (xy[edges[:, 0]] + xy[edges[:, 1]])
        cen = xy[tri].mean(axis=1)
        zt = surface.height(np.concatenate([mid[:, 0], cen[:, 0]]), np.concatenate([mid[:, 1], cen[:, 1]]))
        err_e = np.abs(zt[: len(mid)] - 0.5 * (z[edges[:, 0]] + z[edges[:, 1]]))
        err_c = np.abs(zt[len(mid) :] - z[tri].mean(axis=1))
        worst = float(max(err_e.max(initial=0.0), err_c.max(initial=0.0)))
        bad = err_e > tol_mm
        # a triangle whose centroid is off: split its longest edge
        bad_tri = np.flatnonzero(err_c > tol_mm)
        if len(bad_tri):
            m = len(tri)
            elen = np.linalg.norm(xy[edges[:, 0]] - xy[edges[:, 1]], axis=1)
            tri_edges = inverse.reshape(3, m).T  # edge ids of (01, 12, 20)
            longest = tri_edges[bad_tri, np.argmax(elen[tri_edges[bad_tri]], axis=1)]
            bad[longest] = True
        if progress:
            progress(f"mesh: {len(tri)} triangles, chord error {worst * 1e3:.1f} µm")
        if not bad.any():
            return SurfaceMesh(np.column_stack([xy, z]), tri, worst)
        new = mid[bad]
        xy = np.concatenate([xy, new])
        z = np.concatenate([z, zt[: len(mid)][bad]])
    tri = _delaunay(xy)
    return SurfaceMesh(np.column_stack([xy, z]), tri, worst)


# -- drop cutter -----------------------------------------------------------------------------------


class DropCutter:
    """Ball-end drop cutter on quadtree tiles of one mesh (opencamlib ``BatchDropCutter``).

    Parameters
    ----------
    mesh : SurfaceMesh
    radius_mm : float
        Ball radius.
    threads : int
        Threads of each ``BatchDropCutter`` run.
    max_tile_triangles : int
        A tile is split in four while it holds more triangles than this (and is larger than the
        tool radius and 0.5 mm).

    Notes
    -----
    Measured here (opencamlib 2023.1.11, 2 cores): a drop costs about 1 µs per triangle under the
    cutter's bounding box plus about 0.15 µs per triangle of the surface handed to the batch (its
    kd-tree search copies long lists), e.g. 0.18 ms with 512 triangles and 2 ms with 10k triangles
    for a ⌀2 ball on a 0.25 mm mesh, and ~27 ms on an 80k-triangle surface. Tiles of a few mm
    holding only their triangles (grown by the tool radius) keep both terms small. Each tile's
    ``STLSurf`` is built once and kept referenced (with the cutter) for the life of this object:
    opencamlib does not own what Python hands it.
    """

    def __init__(
        self, mesh: SurfaceMesh, radius_mm: float, *, threads: int = 2, max_tile_triangles: int = 1500
    ):
        import opencamlib as ocl

        self._ocl = ocl
        self.mesh = mesh
        self.radius_mm = float(radius_mm)
        self.threads = int(threads)
        self.cutter = ocl.BallCutter(2.0 * self.radius_mm, 10.0 * self.radius_mm + 50.0)
        v, t = mesh.vertices, mesh.triangles
        p = v[t]  # (m, 3, 3)
        self._lo = p[:, :, :2].min(axis=1)
        self._hi = p[:, :, :2].max(axis=1)
        self._zmin = float(v[:, 2].min())
        self.x0, self.y0 = float(v[:, 0].min()), float(v[:, 1].min())
        span = max(float(v[:, 0].max()) - self.x0, float(v[:, 1].max()) - self.y0, 1e-6)
        root = max(4.0 * self.radius_mm, 8.0)
        min_leaf = max(self.radius_mm, 0.5)
        # quadtree over square cells; leaves stored on a lookup grid of the smallest cell size
        levels = 0
        while root / 2 ** (levels + 1) >= min_leaf and levels < 8:
            levels += 1
        self.cell = root / 2**levels
        ncell = int(math.ceil(span / self.cell)) + 1
        self._leaf_of_cell = -np.ones((ncell, ncell), dtype=np.int64)
        self._leaves: list[tuple[np.ndarray, float, float, float, float]] = []
        self._surfs: dict[int, object] = {}
        nroot = int(math.ceil(span / root)) + 1
        r = self.radius_mm + 1e-6
        for i in range(nroot):
            for j in range(nroot):
                self._split(i * root, j * root, root, r, max_tile_triangles, min_leaf, None)
        self.drops = 0

    def _tris_in(self, xa: float, ya: float, size: float, r: float, cand: np.ndarray | None) -> np.ndarray:
        lo, hi = (self._lo, self._hi) if cand is None else (self._lo[cand], self._hi[cand])
        bx0, by0 = self.x0 + xa - r, self.y0 + ya - r
        bx1, by1 = bx0 + size + 2 * r, by0 + size + 2 * r
        sel = (hi[:, 0] >= bx0) & (lo[:, 0] <= bx1) & (hi[:, 1] >= by0) & (lo[:, 1] <= by1)
        idx = np.flatnonzero(sel)
        return idx if cand is None else cand[idx]

    def _split(self, xa, ya, size, r, max_tris, min_leaf, cand) -> None:
        tris = self._tris_in(xa, ya, size, r, cand)
        if len(tris) > max_tris and size / 2 >= min_leaf - 1e-9 and size / 2 >= self.cell - 1e-9:
            h = size / 2
            for dx in (0.0, h):
                for dy in (0.0, h):
                    self._split(xa + dx, ya + dy, h, r, max_tris, min_leaf, tris)
            return
        leaf = len(self._leaves)
        self._leaves.append((tris, xa, ya, size, r))
        i0, j0 = int(round(xa / self.cell)), int(round(ya / self.cell))
        k = int(round(size / self.cell))
        n = self._leaf_of_cell.shape[0]
        self._leaf_of_cell[i0 : min(i0 + k, n), j0 : min(j0 + k, n)] = leaf

    @property
    def n_tiles(self) -> int:
        return len(self._leaves)

    def _surf(self, leaf: int):
        s = self._surfs.get(leaf)
        if s is None:
            ocl = self._ocl
            s = ocl.STLSurf()
            tris = self._leaves[leaf][0]
            v = self.mesh.vertices
            for a, b, c in self.mesh.triangles[tris]:
                pa, pb, pc = v[a], v[b], v[c]
                s.addTriangle(
                    ocl.Triangle(
                        ocl.Point(pa[0], pa[1], pa[2]),
                        ocl.Point(pb[0], pb[1], pb[2]),
                        ocl.Point(pc[0], pc[1], pc[2]),
                    )
                )
            self._surfs[leaf] = s
        return s

    def drop(self, xy: np.ndarray) -> np.ndarray:
        """Tool-tip z at each xy (the lowest z at which the ball touches the mesh).

        Parameters
        ----------
        xy : (n, 2) float
            Tool-centre xy, mm.

        Returns
        -------
        (n,) float
            Tip z, mm. Where no triangle lies under the ball (outside the mesh): the mesh's
            lowest z minus 1000.
        """
        xy = np.asarray(xy, float).reshape(-1, 2)
        n = len(xy)
        z = np.full(n, self._zmin - 1000.0)
        if n == 0:
            return z
        ncell = self._leaf_of_cell.shape[0]
        ci = np.clip(((xy[:, 0] - self.x0) / self.cell).astype(np.int64), 0, ncell - 1)
        cj = np.clip(((xy[:, 1] - self.y0) / self.cell).astype(np.int64), 0, ncell - 1)
        leaf = self._leaf_of_cell[ci, cj]
        order = np.argsort(leaf, kind="stable")
        bounds = np.flatnonzero(np.diff(leaf[order])) + 1
        ocl = self._ocl
        z0 = self._zmin - 1000.0
        for grp in np.split(order, bounds):
            lf = int(leaf[grp[0]])
            if lf < 0 or len(self._leaves[lf][0]) == 0:
                continue
            surf = self._surf(lf)
            bdc = ocl.BatchDropCutter()
            bdc.setSTL(surf)
            bdc.setCutter(self.cutter)
            bdc.setThreads(self.threads)
            for x, y in xy[grp]:
                bdc.appendPoint(ocl.CLPoint(float(x), float(y), z0))
            bdc.run()
            z[grp] = [p.z for p in bdc.getCLPoints()]
            del bdc
        self.drops += n
        return z


# -- raster ----------------------------------------------------------------------------------------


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


# -- adaptive drops along straight lines -----------------------------------------------------------


def drop_segments(
    dropper: DropCutter,
    p0: np.ndarray,
    p1: np.ndarray,
    *,
    step_mm: float,
    tol_mm: float,
    min_step_mm: float = 0.02,
    simplify: bool = True,
) -> list[np.ndarray]:
    """Tool-tip polylines along straight xy segments.

    Parameters
    ----------
    dropper : DropCutter
    p0, p1 : (k, 2) float
        Segment ends, mm.
    step_mm : float
        Starting sample spacing. An interval is tested at its midpoint unless the second
        differences of the samples next to it are under ``tol`` (then a parabola's chord is
        within ``tol / 8``); a tested midpoint is kept, and the two halves are tested in turn
        where it was more than ``2 tol`` off the chord (down to ``min_step_mm``).
    tol_mm : float
        Tolerance in z, mm: half for the sampling (the tests above use ``tol_mm / 2``), half for
        the simplification, so the polyline stays within about ``tol_mm`` of the dropped surface.
    simplify : bool
        Drop the samples a Douglas-Peucker pass on z(t) finds within ``tol_mm / 2`` of a chord.

    Returns
    -------
    list of (m_i, 3) float
        Tool-tip points, mm, from ``p0[i]`` to ``p1[i]``.
    """
    p0 = np.asarray(p0, float).reshape(-1, 2)
    p1 = np.asarray(p1, float).reshape(-1, 2)
    k = len(p0)
    if k == 0:
        return []
    L = np.linalg.norm(p1 - p0, axis=1)
    # half the tolerance for the sampling, half for the simplification
    tol_s = 0.5 * tol_mm if simplify else tol_mm
    n = np.maximum(2, np.ceil(L / step_mm).astype(int) + 1)
    seg = np.repeat(np.arange(k), n)
    start = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(seg.size) - start) / (n[seg] - 1)
    z = dropper.drop(p0[seg] + (p1 - p0)[seg] * t[:, None])
    segs, ts, zs = [seg], [t], [z]
    # open intervals: consecutive samples of a segment. An interior interval is tested at its
    # midpoint only where a second difference next to it says the chord may be off (a parabola's
    # midpoint deviation is d2 / 8, so testing at d2 > tol keeps a factor 8); end intervals always.
    same = seg[1:] == seg[:-1]
    if np.isfinite(tol_mm) and len(z) > 2:
        d2 = np.zeros(len(z))
        inner = np.zeros(len(z), bool)
        inner[1:-1] = (seg[1:-1] == seg[:-2]) & (seg[1:-1] == seg[2:])
        d2[1:-1] = np.abs(z[:-2] - 2 * z[1:-1] + z[2:])
        # an interval (i, i+1) is predictable when both ends are inner samples with small d2
        ok = inner[:-1] & inner[1:] & (np.maximum(d2[:-1], d2[1:]) <= tol_s)
        same &= ~ok
    elif not np.isfinite(tol_mm):
        same[:] = False
    iv_seg = seg[:-1][same]
    iv_t0, iv_t1 = t[:-1][same], t[1:][same]
    iv_z0, iv_z1 = z[:-1][same], z[1:][same]
    while len(iv_seg):
        tm = 0.5 * (iv_t0 + iv_t1)
        zm = dropper.drop(p0[iv_seg] + (p1 - p0)[iv_seg] * tm[:, None])
        segs.append(iv_seg)
        ts.append(tm)
        zs.append(zm)
        dev = np.abs(zm - 0.5 * (iv_z0 + iv_z1))
        half = 0.5 * (iv_t1 - iv_t0) * L[iv_seg]
        # halves are tested again only where the midpoint was more than 2 tol off: below that
        # a half is within tol for a parabola (dev / 4) and for a kink (dev / 2)
        again = (dev > 2.0 * tol_s) & (half > min_step_mm)
        s_, t0, t1, z0, z1, tm_, zm_ = (x[again] for x in (iv_seg, iv_t0, iv_t1, iv_z0, iv_z1, tm, zm))
        iv_seg = np.concatenate([s_, s_])
        iv_t0 = np.concatenate([t0, tm_])
        iv_t1 = np.concatenate([tm_, t1])
        iv_z0 = np.concatenate([z0, zm_])
        iv_z1 = np.concatenate([zm_, z1])
    seg = np.concatenate(segs)
    t = np.concatenate(ts)
    z = np.concatenate(zs)
    order = np.lexsort((t, seg))
    seg, t, z = seg[order], t[order], z[order]
    bounds = np.flatnonzero(np.diff(seg)) + 1
    out = []
    for i, (tt, zz) in enumerate(zip(np.split(t, bounds), np.split(z, bounds), strict=True)):
        if simplify and len(tt) > 2:
            keep = _douglas_peucker(tt * L[i], zz, 0.5 * tol_mm)
            tt, zz = tt[keep], zz[keep]
        xy = p0[i] + (p1[i] - p0[i]) * tt[:, None]
        out.append(np.column_stack([xy, zz]))
    return out


def _douglas_peucker(s: np.ndarray, z: np.ndarray, tol: float) -> np.ndarray:
    """Indices kept so that z(s) is within ``tol`` (vertically) of the kept polyline."""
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
        dev = np.abs(zz - (z[i] + w * (z[j] - z[i])))
        m = int(np.argmax(dev))
        if dev[m] > tol:
            k = i + 1 + m
            keep[k] = True
            stack.append((i, k))
            stack.append((k, j))
    return np.flatnonzero(keep)


# -- ordering and linking --------------------------------------------------------------------------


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


def build_program(
    name: str,
    polylines: list[np.ndarray],
    *,
    dropper: DropCutter,
    inside: Callable[[np.ndarray], np.ndarray],
    tool: Tool,
    spindle_rpm: float,
    feed_mm_min: float,
    machine: Machine,
    step_mm: float,
    tol_mm: float,
    comment: str = "",
) -> tuple[Program, dict]:
    """Link ordered cutting polylines into one program.

    Parameters
    ----------
    name : str
    polylines : list of (m_i, 3) float
        Cutting moves in machining order and direction (tool-tip points).
    dropper : DropCutter
        The same tool's drop cutter (links follow the drop-cutter surface).
    inside : callable
        ``(n, 2) -> (n,) bool`` of the region: a stay-down link must stay inside.
    tool, spindle_rpm, feed_mm_min, machine :
        The feed is rounded to 0.1 mm/min (as written).
    step_mm, tol_mm : float
        Sampling of stay-down links, as :func:`drop_segments`.

    Returns
    -------
    program : Program
    info : dict
        ``stay_down_links``, ``retract_links``.

    Notes
    -----
    A gap is linked *down* (G1 at the cutting feed over the dropped surface) when every sample of
    the link lies inside the region and that takes less time than the retract: rapid up to
    ``clearance_mm`` above the highest tool tip under the straight traverse (dropped at
    ``min(R, 1 mm)`` spacing), rapid across, rapid down to ``plunge_mm`` above the entry, plunge
    at ``plunge_feed_fraction`` of the feed. The program starts and ends ``clearance_mm`` above its
    highest tool tip.
    """
    feed = round(float(feed_mm_min), 1)
    fplunge = round(feed * machine.plunge_feed_fraction, 1)
    rapid = machine.rapid_mm_min
    clear = machine.clearance_mm
    plunge = machine.plunge_mm
    polys = [np.asarray(p, float) for p in polylines if len(p)]
    info = {"stay_down_links": 0, "retract_links": 0}
    if not polys:
        e = np.zeros((0, 3))
        prog = Program(name, e, np.zeros(0, np.int8), np.zeros(0), tool, spindle_rpm, rapid, comment)
        return prog, info
    ends = np.array([p[-1, :2] for p in polys[:-1]]).reshape(-1, 2)
    starts = np.array([p[0, :2] for p in polys[1:]]).reshape(-1, 2)
    # traverse heights: coarse drops along every gap
    coarse = min(tool.radius_mm, 1.0)
    traverse = drop_segments(dropper, ends, starts, step_mm=coarse, tol_mm=np.inf, simplify=False)
    zmax_trav = np.array([tr[:, 2].max() for tr in traverse]) if traverse else np.zeros(0)
    # stay-down candidates: inside the region along the coarse samples, and short enough
    cand = np.zeros(len(ends), bool)
    for i, tr in enumerate(traverse):
        cand[i] = bool(np.all(inside(tr[:, :2])))
    z_end = np.array([p[-1, 2] for p in polys[:-1]])
    z_start = np.array([p[0, 2] for p in polys[1:]])
    gap = np.linalg.norm(starts - ends, axis=1)
    z_r = np.maximum(zmax_trav, np.maximum(z_end, z_start)) + clear
    t_retract = ((z_r - z_end) + gap + (z_r - (z_start + plunge))) / rapid * 60.0 + plunge / max(
        fplunge, 1e-9
    ) * 60.0
    # a stay-down link is at least as long as the gap: skip those that cannot win
    cand &= gap / feed * 60.0 < t_retract
    links: dict[int, np.ndarray] = {}
    idx = np.flatnonzero(cand)
    if len(idx):
        fine = drop_segments(dropper, ends[idx], starts[idx], step_mm=step_mm, tol_mm=tol_mm)
        for i, pl in zip(idx, fine, strict=True):
            # the dropped link must be inside (all samples) and faster than the retract
            pl = pl.copy()
            pl[0, 2], pl[-1, 2] = z_end[i], z_start[i]
            length = float(np.linalg.norm(np.diff(pl, axis=0), axis=1).sum())
            if length / feed * 60.0 < t_retract[i] and bool(np.all(inside(pl[:, :2]))):
                links[int(i)] = pl
    zsafe = max(float(max(p[:, 2].max() for p in polys)), float(zmax_trav.max(initial=-np.inf))) + clear
    b = _Builder()
    first = polys[0][0]
    b.add([[first[0], first[1], zsafe]], RAPID, np.nan)  # the start point (not a move)
    if plunge > 0:
        b.add([[first[0], first[1], first[2] + plunge]], RAPID, np.nan)
        b.add([first], PLUNGE, fplunge)
    else:
        b.add([first], RAPID, np.nan)
    for i, p in enumerate(polys):
        b.add(p[1:], CUT, feed)
        if i == len(polys) - 1:
            break
        if i in links:
            b.add(links[i][1:], LINK, feed)
            info["stay_down_links"] += 1
        else:
            nxt = polys[i + 1][0]
            zr = z_r[i]
            b.add([[p[-1, 0], p[-1, 1], zr], [nxt[0], nxt[1], zr]], RAPID, np.nan)
            if plunge > 0:
                b.add([[nxt[0], nxt[1], nxt[2] + plunge]], RAPID, np.nan)
                b.add([nxt], PLUNGE, fplunge)
            else:
                b.add([nxt], RAPID, np.nan)
            info["retract_links"] += 1
    last = polys[-1][-1]
    b.add([[last[0], last[1], zsafe]], RAPID, np.nan)
    xyz = np.round(np.concatenate(b.xyz), DECIMALS)
    kind = np.concatenate(b.kind)[1:]
    fd = np.concatenate(b.feed)[1:]
    prog = Program(name, xyz, kind, fd, tool, float(spindle_rpm), rapid, comment)
    return prog, info
