"""A vectorised ball-end drop cutter on a triangle mesh (numpy), the same contacts as opencamlib's.

For a ball of radius ``R`` whose centre moves down the vertical line through ``q = (x, y)``, the
lowest centre height at which it touches a triangle is the highest of three closed forms:

- *vertex* ``v``: ``z_c = v_z + sqrt(R^2 - |q - v_xy|^2)`` where that distance is at most ``R``;
- *facet* (unit normal ``n``, ``n_z > 0``): the contact point is ``q - R n_xy`` in xy, valid when it
  lies inside the triangle; ``z_c = plane(q - R n_xy) + R n_z``;
- *edge* ``a -> b`` (xy length ``L``, slope ``m`` along it): with ``s`` the position of ``q`` along the
  edge and ``d`` its distance across, the ball meets the edge's vertical plane in a circle of radius
  ``r = sqrt(R^2 - d^2)``; it rests on the edge's line at ``z_c = a_z + m s + r sqrt(1 + m^2)``,
  touching it at ``s + r m / sqrt(1 + m^2)``, valid inside ``[0, L]``.

The tool tip is ``z_c - R``. The triangles that can touch a query are found on a uniform grid of
buckets (a triangle is listed in every bucket its xy box, grown by ``R``, overlaps), and a triangle
whose highest vertex lies below the best vertex contact found so far is skipped (its contacts cannot
be higher). Queries are processed in chunks so that the (query, triangle) pairs stay in memory.
The result equals opencamlib's ``BatchDropCutter`` on the same mesh to rounding (tested).
"""

from __future__ import annotations

import math

import numpy as np

from .mesh import SurfaceMesh

__all__ = ["BallDropper"]


class BallDropper:
    """Drop a ball of ``radius_mm`` on a mesh at many xy points (pure numpy; picklable).

    Parameters
    ----------
    mesh : SurfaceMesh
    radius_mm : float
    chunk_pairs : int
        About this many (query, triangle) pairs are evaluated at once.
    """

    def __init__(self, mesh: SurfaceMesh, radius_mm: float, *, chunk_pairs: int = 400_000):
        self.radius_mm = R = float(radius_mm)
        self.chunk_pairs = int(chunk_pairs)
        v = np.asarray(mesh.vertices, float)
        t = np.asarray(mesh.triangles, np.int64)
        P = v[t]  # (m, 3, 3)
        self._P = P
        self._zmax = P[:, :, 2].max(axis=1)
        self._lo = P[:, :, :2].min(axis=1)
        self._hi = P[:, :, :2].max(axis=1)
        self._zmin = float(v[:, 2].min()) if len(v) else 0.0
        n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
        n *= np.sign(n[:, 2:3]) + (n[:, 2:3] == 0)
        self._n = n / np.linalg.norm(n, axis=1, keepdims=True)
        # xy barycentric inverse per triangle (for the facet contact's inside test)
        e1, e2 = P[:, 1, :2] - P[:, 0, :2], P[:, 2, :2] - P[:, 0, :2]
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        det = np.where(np.abs(det) < 1e-300, 1e-300, det)
        self._inv = (
            np.stack([np.stack([e2[:, 1], -e2[:, 0]], -1), np.stack([-e1[:, 1], e1[:, 0]], -1)], 1)
            / det[:, None, None]
        )
        self._bucket(P, R)
        self._bucket_vertices(v, R)
        self.drops = 0

    def _bucket_vertices(self, v: np.ndarray, R: float) -> None:
        """Every vertex in one cell of size ``R`` (a query's candidates: the 3 x 3 cells around it)."""
        self._vc = max(R, 1e-6)
        self._vx0, self._vy0 = self.x0, self.y0
        self._vn = (
            int(
                math.ceil(
                    max(float(v[:, 0].max()) - self._vx0, float(v[:, 1].max()) - self._vy0, 1e-6) / self._vc
                )
            )
            + 2
            if len(v)
            else 1
        )
        i = np.floor((v[:, 0] - self._vx0) / self._vc).astype(np.int64)
        j = np.floor((v[:, 1] - self._vy0) / self._vc).astype(np.int64)
        cell = i * self._vn + j
        order = np.argsort(cell, kind="stable")
        self._vert = v[order]
        self._vstart = np.searchsorted(cell[order], np.arange(self._vn * self._vn + 1))

    def _vertex_bound(self, q: np.ndarray) -> np.ndarray:
        """The highest centre over the vertex contacts of each query (a lower bound of the drop)."""
        R = self.radius_mm
        i = np.floor((q[:, 0] - self._vx0) / self._vc).astype(np.int64)
        j = np.floor((q[:, 1] - self._vy0) / self._vc).astype(np.int64)
        zc = np.full(len(q), -np.inf)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                ii, jj = i + di, j + dj
                ok = (ii >= 0) & (ii < self._vn) & (jj >= 0) & (jj < self._vn)
                c = np.where(ok, ii * self._vn + jj, 0)
                a = np.where(ok, self._vstart[c], 0)
                cnt = np.where(ok, self._vstart[c + 1] - a, 0)
                qi = np.repeat(np.arange(len(q)), cnt)
                vi = np.repeat(a, cnt) + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
                d2 = ((self._vert[vi, :2] - q[qi]) ** 2).sum(1)
                z = np.where(d2 <= R * R, self._vert[vi, 2] + np.sqrt(np.maximum(R * R - d2, 0.0)), -np.inf)
                np.maximum.at(zc, qi, z)
        return zc

    def _bucket(self, P: np.ndarray, R: float) -> None:
        lo = P[:, :, :2].min(axis=1) - R
        hi = P[:, :, :2].max(axis=1) + R
        self.x0, self.y0 = float(lo[:, 0].min()), float(lo[:, 1].min())
        span = max(float(hi[:, 0].max()) - self.x0, float(hi[:, 1].max()) - self.y0, 1e-6)
        edge = float(np.median(np.linalg.norm(P[:, 1, :2] - P[:, 0, :2], axis=1))) if len(P) else 1.0
        self.cell = max(0.5 * R, edge, span / 2048.0)
        self.nc = int(math.ceil(span / self.cell)) + 1
        i0 = np.floor((lo[:, 0] - self.x0) / self.cell).astype(np.int64)
        i1 = np.floor((hi[:, 0] - self.x0) / self.cell).astype(np.int64)
        j0 = np.floor((lo[:, 1] - self.y0) / self.cell).astype(np.int64)
        j1 = np.floor((hi[:, 1] - self.y0) / self.cell).astype(np.int64)
        ni, nj = i1 - i0 + 1, j1 - j0 + 1
        cnt = ni * nj
        tri = np.repeat(np.arange(len(P)), cnt)
        k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        cell = (i0[tri] + k // nj[tri]) * self.nc + (j0[tri] + k % nj[tri])
        order = np.argsort(cell, kind="stable")
        self._tri = tri[order]
        self._start = np.searchsorted(cell[order], np.arange(self.nc * self.nc + 1))

    def _pairs(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i = np.clip(np.floor((q[:, 0] - self.x0) / self.cell).astype(np.int64), 0, self.nc - 1)
        j = np.clip(np.floor((q[:, 1] - self.y0) / self.cell).astype(np.int64), 0, self.nc - 1)
        c = i * self.nc + j
        a, b = self._start[c], self._start[c + 1]
        cnt = b - a
        qi = np.repeat(np.arange(len(q)), cnt)
        ti = self._tri[np.repeat(a, cnt) + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
        return qi, ti

    def _facet(self, q, qi, ti, R):
        n = self._n[ti]
        c = q[qi] - R * n[:, :2]
        P0 = self._P[ti, 0]
        w = np.einsum("kij,kj->ki", self._inv[ti], c - P0[:, :2])
        ok = (w[:, 0] >= -1e-12) & (w[:, 1] >= -1e-12) & (w.sum(1) <= 1 + 1e-12) & (n[:, 2] > 1e-12)
        with np.errstate(divide="ignore", invalid="ignore"):
            zp = P0[:, 2] - (n[:, 0] * (c[:, 0] - P0[:, 0]) + n[:, 1] * (c[:, 1] - P0[:, 1])) / n[:, 2]
        return np.where(ok, zp + R * n[:, 2], -np.inf)

    def _edges(self, q, qi, ti, R):
        P = self._P[ti]
        best = np.full(len(ti), -np.inf)
        for a_, b_ in ((0, 1), (1, 2), (2, 0)):
            a, b = P[:, a_], P[:, b_]
            e = b[:, :2] - a[:, :2]
            L = np.linalg.norm(e, axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                u = e / L[:, None]
                w = q[qi] - a[:, :2]
                s = (w * u).sum(1)
                d = w[:, 0] * u[:, 1] - w[:, 1] * u[:, 0]
                m = (b[:, 2] - a[:, 2]) / L
                r = np.sqrt(np.maximum(R * R - d * d, 0.0))
                root = np.sqrt(1.0 + m * m)
                sc = s + r * m / root
                zc = a[:, 2] + m * s + r * root
            ok = (L > 1e-12) & (d * d <= R * R) & (sc >= 0.0) & (sc <= L)
            best = np.maximum(best, np.where(ok, zc, -np.inf))
        return best

    def _drop_chunk(self, q: np.ndarray) -> np.ndarray:
        R = self.radius_mm
        zc = self._vertex_bound(q)
        qi, ti = self._pairs(q)
        # a triangle can hold the centre at most sqrt(R^2 - d^2) above its highest vertex, d the
        # distance from the query to its xy box: skip those that cannot beat the vertex contacts
        dx = np.maximum(np.maximum(self._lo[ti, 0] - q[qi, 0], q[qi, 0] - self._hi[ti, 0]), 0.0)
        dy = np.maximum(np.maximum(self._lo[ti, 1] - q[qi, 1], q[qi, 1] - self._hi[ti, 1]), 0.0)
        d2 = dx * dx + dy * dy
        keep = (d2 <= R * R) & (self._zmax[ti] + np.sqrt(np.maximum(R * R - d2, 0.0)) > zc[qi])
        qi, ti = qi[keep], ti[keep]
        if len(qi):
            np.maximum.at(zc, qi, np.maximum(self._facet(q, qi, ti, R), self._edges(q, qi, ti, R)))
        return zc

    def drop(self, xy: np.ndarray) -> np.ndarray:
        """Tool-tip z at each xy, (n,) mm; the mesh's lowest z minus 1000 where the ball meets nothing."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        n = len(xy)
        out = np.full(n, -np.inf)
        if n == 0:
            return out
        per = max(1.0, len(self._tri) / max(self.nc * self.nc, 1))
        step = max(1, int(self.chunk_pairs / (4.0 * per)))
        for s in range(0, n, step):
            out[s : s + step] = self._drop_chunk(xy[s : s + step])
        self.drops += n
        tip = out - self.radius_mm
        return np.where(np.isfinite(tip), tip, self._zmin - 1000.0)
