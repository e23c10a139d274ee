"""One triangle mesh of the whole surface, never below it, and a tiled drop cutter on it (opencamlib).

- :func:`build_surface_mesh`: a triangle mesh of the graph surface, refined (Delaunay, edge-midpoint
  insertion) until it lies within ``tol_mm`` of the surface at every edge midpoint and centroid, then
  *lifted*: each vertex rises by the largest amount the surface bulges above the triangles around it
  (sampled at 12 points per triangle, plus a tenth), so the mesh lies on or above the surface and a
  ball dropped on it never dips below the surface by the mesh's chord error (on convex parts a chord
  lies below the surface; unlifted, that was up to the whole tolerance of gouge).
- :class:`DropCutter`: opencamlib's ``BatchDropCutter`` on quadtree tiles, each given only the
  triangles under the tile grown by the tool radius.

Everything here is numpy/scipy/opencamlib; no OpenCascade.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..surface import BSplineSurface

__all__ = ["SurfaceMesh", "build_surface_mesh", "DropCutter"]


# -- mesh ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceMesh:
    """A triangle mesh of a graph surface, on or above it.

    Attributes
    ----------
    vertices : (n, 3) float
        mm; each on the surface or lifted above it by at most :attr:`lift_mm`.
    triangles : (m, 3) int
        Counter-clockwise seen from +z.
    tol_mm : float
        Largest vertical distance between the unlifted mesh and the surface at the checked points
        (edge midpoints and centroids) when refinement stopped; below the requested tolerance
        unless ``max_rounds`` ran out.
    lift_mm : float
        Largest vertex lift (0 without lifting).
    below_mm : float
        Largest depth of the lifted mesh below the surface at the 12 sample points per triangle
        (0 up to rounding when lifted).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    tol_mm: float
    lift_mm: float = 0.0
    below_mm: float = 0.0

    @property
    def n_triangles(self) -> int:
        return int(len(self.triangles))

    def within(self, shape) -> SurfaceMesh:
        """The triangles that meet a shapely xy shape (the part's outline): farther out the fitted
        surface is an extrapolation the ball must not rest on. The triangles across the outline are
        kept whole: they continue the surface smoothly for at most one edge past it, so a ball over
        the edge (a contact contour's centre) rests on the surface's continuation. (Cut exactly
        along the outline, the ball hung on the mesh's edge and the tip path kinked between two
        samples there: a chord dipped 6 µm into the part.)"""
        import shapely

        tri = shapely.polygons(self.vertices[self.triangles][:, :, :2])
        keep = shapely.intersects(shape, tri)
        return SurfaceMesh(self.vertices, self.triangles[keep], self.tol_mm, self.lift_mm, self.below_mm)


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


#: Barycentric sample points inside a triangle (the 4-division grid without the vertices).
_BARY = (
    np.array([(i, j, 4 - i - j) for i in range(5) for j in range(5 - i) if max(i, j, 4 - i - j) < 4], float)
    / 4.0
)


def _bulge(surface: BSplineSurface, xy: np.ndarray, z: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Per triangle, how far the surface rises above the triangle's plane at most, (m, 12) samples."""
    q = np.einsum("sk,mkd->msd", _BARY, xy[tri])  # (m, 12, 2)
    zl = np.einsum("sk,mk->ms", _BARY, z[tri])
    zs = surface.height(q[..., 0].ravel(), q[..., 1].ravel()).reshape(zl.shape)
    return zs - zl


def _lift(
    surface: BSplineSurface, xy: np.ndarray, z: np.ndarray, tri: np.ndarray
) -> tuple[np.ndarray, float]:
    """Vertex heights raised so that every triangle lies on or above the surface at its samples.

    A triangle's interpolant rises by at least the smallest lift of its vertices, so lifting every
    vertex by the largest bulge of the triangles around it (+10 %) clears each triangle's own.
    """
    bulge = np.maximum(_bulge(surface, xy, z, tri).max(axis=1), 0.0) * 1.1
    lift = np.zeros(len(z))
    for k in range(3):
        np.maximum.at(lift, tri[:, k], bulge)
    z2 = z + lift
    below = float(np.maximum(_bulge(surface, xy, z2, tri).max(initial=0.0), 0.0))
    return z2, below


def build_surface_mesh(
    surface: BSplineSurface,
    *,
    tol_mm: float,
    max_edge_mm: float = 2.0,
    max_rounds: int = 12,
    lift: bool = True,
    progress: Callable[[str], None] | None = None,
) -> SurfaceMesh:
    """Mesh a graph surface within ``tol_mm`` (vertically) of it, on or above it.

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
    lift : bool
        Raise the vertices so the mesh lies on or above the surface (see the module notes); the
        mesh then lies at most ``~2 tol_mm`` above the surface and never below it.

    Returns
    -------
    SurfaceMesh

    Notes
    -----
    A uniform grid fine enough for the sharpest pit of the ``paper`` workpiece (radius 1.5 mm at a
    5 µm chord: 0.24 mm spacing) has ~340k triangles on 100 x 100 mm; the drop cutter's cost grows
    with the triangles under the tool, so this mesh is fine only where the curvature asks for it.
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
        key, inverse = np.unique(edges[:, 0] * np.int64(len(xy)) + edges[:, 1], return_inverse=True)
        edges = np.column_stack([key // len(xy), key % len(xy)])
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
            break
        xy = np.concatenate([xy, mid[bad]])
        z = np.concatenate([z, zt[: len(mid)][bad]])
    else:
        tri = _delaunay(xy)
    if not lift:
        return SurfaceMesh(np.column_stack([xy, z]), tri, worst)
    z2, below = _lift(surface, xy, z, tri)
    return SurfaceMesh(np.column_stack([xy, z2]), tri, worst, float((z2 - z).max(initial=0.0)), below)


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
    A drop's cost grows with the triangles under the cutter and with the triangles of the surface
    handed to the batch (its kd-tree search copies long lists; docs/cam.md has the figures), so
    tiles of a few mm holding only their triangles (grown by the tool radius) keep both small. The
    result equals a drop on the whole mesh. Each tile's ``STLSurf`` is built once and kept
    referenced (with the cutter) for the life of this object: opencamlib does not own what Python
    hands it (a temporary one crashed the process). Not picklable: a worker builds its own from
    the mesh's arrays.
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
