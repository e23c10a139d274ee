"""Surface areas of the regions of a partition, by Green's theorem (numpy/scipy, no OpenCascade).

OpenCascade's precise ``BRepGProp`` integration costs time per edge of a trimmed face, far too much
for the thousand-odd edges of a refined segmentation, so the areas are integrated here instead
(:func:`partition_areas`): Green's theorem turns each region's surface area into a line integral over
its straight boundary edges, with the inner integral tabulated per knot span. It agrees with
``BRepGProp`` at tolerance 1e-12 to ~1e-12 and at its usual 1e-9 (what ``freeseg check`` uses, which
allows 1e-6 per region) to ~1e-8, the accuracy of ``BRepGProp`` itself there (``tests/test_trim.py``,
``tests/test_regions.py``). Both costs: docs/benchmarks.md.
"""

from __future__ import annotations

import numpy as np

from .boundary import Partition
from .surface import BSplineSurface

__all__ = ["partition_areas", "surface_area"]


def _fejer1(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev points of the first kind on [-1, 1] and Fejér's first-rule weights."""
    k = np.arange(n)
    theta = (2 * k + 1) * np.pi / (2 * n)
    x = np.cos(theta)
    j = np.arange(1, n // 2 + 1)
    w = 2.0 / n * (1 - 2 * (np.cos(2 * np.outer(theta, j)) / (4 * j * j - 1)).sum(axis=1))
    return x, w


def _area_density(surface: BSplineSurface, d: dict) -> np.ndarray:
    """``|S_u x S_v|`` from a dict of derivatives (any leading shape)."""
    a, b = d["Su"], d["Sv"]
    nx = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    ny = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    nz = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return np.sqrt(nx * nx + ny * ny + nz * nz)


def _is_graph(surface: BSplineSurface) -> bool:
    """Poles at the Greville abscissae in x and y: then ``x = u`` and ``y = v`` exactly, and the
    area density is ``sqrt(1 + z_u^2 + z_v^2)`` from the heights alone (a third of the work)."""
    from .surface import greville

    gu = greville(surface.knots_u, surface.degree_u)
    gv = greville(surface.knots_v, surface.degree_v)
    P = surface.poles
    scale = max(float(np.abs(P[..., :2]).max()), 1.0)
    return bool(
        np.abs(P[..., 0] - gu[:, None]).max() <= 1e-12 * scale
        and np.abs(P[..., 1] - gv[None, :]).max() <= 1e-12 * scale
    )


def _scattered_density(surface: BSplineSurface, u: np.ndarray, v: np.ndarray, graph: bool) -> np.ndarray:
    """``|S_u x S_v|`` at scattered parameters (``scipy.interpolate.NdBSpline``)."""
    if not graph:
        return _area_density(surface, surface.derivatives(u, v, 1))
    from scipy.interpolate import NdBSpline

    spl = NdBSpline(
        (surface.knots_u, surface.knots_v), surface.poles[..., 2], (surface.degree_u, surface.degree_v)
    )
    xi = np.column_stack([u, v])
    zu, zv = spl(xi, nu=(1, 0)), spl(xi, nu=(0, 1))
    return np.sqrt(1.0 + zu * zu + zv * zv)


class _GridDensity:
    """``|S_u x S_v|`` on grids ``U x V`` for one fixed ``U``: the u-side products are made once,
    each block of ``V`` then costs one or three matrix products per derivative."""

    def __init__(self, surface: BSplineSurface, U: np.ndarray):
        from .surface import basis_matrix

        self.s = surface
        bu0 = basis_matrix(surface.knots_u, surface.degree_u, U, 0)
        bu1 = basis_matrix(surface.knots_u, surface.degree_u, U, 1)
        self.graph = _is_graph(surface)
        comps = (2,) if self.graph else (0, 1, 2)
        P = surface.poles
        self.a0 = {k: bu0 @ P[..., k] for k in comps}  # (len(U), nv)
        self.a1 = {k: bu1 @ P[..., k] for k in comps}

    def __call__(self, V: np.ndarray) -> np.ndarray:
        from scipy.interpolate import BSpline

        s = self.s

        def along_v(a: np.ndarray, nu: int) -> np.ndarray:
            # the rows of ``a`` as splines in v: de Boor on the few basis functions that are
            # not zero, not a dense (len(V), nv) basis matrix product (docs/benchmarks.md)
            return BSpline(s.knots_v, np.ascontiguousarray(a.T), s.degree_v, extrapolate=True)(V, nu=nu).T

        if self.graph:
            zu, zv = along_v(self.a1[2], 0), along_v(self.a0[2], 1)
            return np.sqrt(1.0 + zu * zu + zv * zv)
        su = np.stack([along_v(self.a1[k], 0) for k in range(3)], axis=-1)
        sv = np.stack([along_v(self.a0[k], 1) for k in range(3)], axis=-1)
        return _area_density(s, {"Su": su, "Sv": sv})


def _breakpoints(knots, degree) -> np.ndarray:
    t = np.asarray(knots, float)
    return np.unique(t[degree : len(t) - degree])


def _column_table(surface: BSplineSurface, bu, bv, qu: int, qv: int, chunk: int = 1_000_000):
    """``C[i, j, k]`` = integral of the area density from u0 to ``bu[i]`` at v = the k-th
    Chebyshev node of v-span j; also the whole-domain area by a tensor rule."""
    xg, wg = np.polynomial.legendre.leggauss(qu)
    xc, wc = _fejer1(qv)
    hu = np.diff(bu)
    U = (bu[:-1, None] + (xg[None, :] + 1) * 0.5 * hu[:, None]).ravel()
    WU = (wg[None, :] * 0.5 * hu[:, None]).ravel()
    hv = np.diff(bv)
    nsu, nsv = len(hu), len(hv)
    C = np.zeros((nsu + 1, nsv, qv))
    total = 0.0
    per = max(1, chunk // max(len(U) * qv, 1))
    density = _GridDensity(surface, U)
    for j0 in range(0, nsv, per):
        j1 = min(nsv, j0 + per)
        V = (bv[j0:j1, None] + (xc[None, :] + 1) * 0.5 * hv[j0:j1, None]).ravel()
        g = density(V)  # (len(U), len(V))
        span = (g * WU[:, None]).reshape(nsu, qu, -1).sum(axis=1)  # (nsu, len(V))
        cum = np.vstack([np.zeros((1, span.shape[1])), np.cumsum(span, axis=0)])
        C[:, j0:j1, :] = cum.reshape(nsu + 1, j1 - j0, qv)
        WV = (wc[None, :] * 0.5 * hv[j0:j1, None]).ravel()
        total += float(cum[-1] @ WV)
    return C, xc, total


def _bary_weights(xc: np.ndarray) -> np.ndarray:
    # barycentric weights of Chebyshev points of the first kind
    k = np.arange(len(xc))
    theta = (2 * k + 1) * np.pi / (2 * len(xc))
    return (-1.0) ** k * np.sin(theta)


def partition_areas(
    surface: BSplineSurface, part: Partition, *, qu: int = 6, qv: int = 12, qe: int = 6, qp: int = 6
) -> tuple[np.ndarray, float]:
    """Surface area of every region of a partition, and of the whole domain.

    Green's theorem: with ``G(u, v) = int_{u0}^{u} |S_u x S_v|(s, v) ds``, a region's area is
    ``sum over its boundary of int G dv``. Each straight edge is split where it crosses a knot line
    and integrated by ``qe``-point Gauss-Legendre; ``G`` is the tabulated integral up to the knot
    left of the point (``qu``-point Gauss per u-span, interpolated in v from ``qv`` Chebyshev nodes
    per v-span) plus a ``qp``-point Gauss integral over the rest. The domain's area comes from a
    tensor rule on the same table, independently of the edges.

    The default orders (6, 12, 6, 6) agree with (16, 24, 16, 16) to ~1e-12 on the refined
    segmentations of the workpieces (``paper`` at 1e6 points 7e-16, ``peaks`` at 0.5 mm 9e-13;
    (6, 12, 10, 10) 2e-13); on a steep 8 mm Gaussian bump of sigma 2.8 mm over
    0.75-1.5 mm spans (6, 8, 6, 6) was off by 2.5e-8: the v order matters most. ``BRepGProp`` at
    tolerance 1e-12 agrees to ~1e-12 (``tests/test_trim.py``), at its usual 1e-9 only to ~1e-8.

    Parameters
    ----------
    surface : BSplineSurface
    part : Partition

    Returns
    -------
    areas : (r,) float
        mm².
    total : float
        Area of the whole domain, mm².
    """
    from threadpoolctl import threadpool_limits

    bu = _breakpoints(surface.knots_u, surface.degree_u)
    bv = _breakpoints(surface.knots_v, surface.degree_v)
    with threadpool_limits(limits=1):  # one BLAS thread: threaded BLAS was slower (docs/benchmarks.md)
        C, xc, total = _column_table(surface, bu, bv, qu, qv)
    bw = _bary_weights(xc)
    graph = _is_graph(surface)
    V, E = part.vertices, part.edges
    P, Q = V[E[:, 0]], V[E[:, 1]]
    D = Q - P
    xe, we = np.polynomial.legendre.leggauss(qe)
    # split every edge with dv != 0 at the knot lines it crosses
    t0s, t1s, owner = [], [], []
    for e in np.flatnonzero(np.abs(D[:, 1]) > 0):
        ts = [0.0, 1.0]
        for b, p, d in ((bu, P[e, 0], D[e, 0]), (bv, P[e, 1], D[e, 1])):
            if d != 0:
                lo, hi = sorted((p, p + d))
                inner = b[(b > lo) & (b < hi)]
                ts.extend(((inner - p) / d).tolist())
        ts = np.unique(np.clip(ts, 0.0, 1.0))
        t0s.append(ts[:-1])
        t1s.append(ts[1:])
        owner.append(np.full(len(ts) - 1, e))
    edge_int = np.zeros(len(E))
    if owner:
        t0, t1, own = np.concatenate(t0s), np.concatenate(t1s), np.concatenate(owner)
        tm = 0.5 * (t0 + t1)
        um, vm = P[own, 0] + tm * D[own, 0], P[own, 1] + tm * D[own, 1]
        ci = np.clip(np.searchsorted(bu, um, side="right") - 1, 0, len(bu) - 2)
        cj = np.clip(np.searchsorted(bv, vm, side="right") - 1, 0, len(bv) - 2)
        # quadrature nodes along the pieces
        t = t0[:, None] + (xe[None, :] + 1) * 0.5 * (t1 - t0)[:, None]  # (np, qe)
        w = we[None, :] * 0.5 * (t1 - t0)[:, None]
        u = P[own, 0][:, None] + t * D[own, 0][:, None]
        v = P[own, 1][:, None] + t * D[own, 1][:, None]
        # tabulated part: C[ci, cj, :] interpolated at v (barycentric, Chebyshev-1 nodes)
        lo, hi = bv[cj], bv[cj + 1]
        x = (2 * v - (lo + hi)[:, None]) / (hi - lo)[:, None]  # (np, qe) in [-1, 1]
        diff = x[..., None] - xc[None, None, :]
        exact = np.abs(diff) < 1e-14
        diff = np.where(exact, 1.0, diff)
        wts = bw[None, None, :] / diff
        wts = np.where(exact.any(axis=-1, keepdims=True), exact.astype(float), wts)
        vals = C[ci, cj, :]  # (np, qv)
        G = (wts * vals[:, None, :]).sum(axis=-1) / wts.sum(axis=-1)
        # the rest: from bu[ci] to u by Gauss
        xp, wp = np.polynomial.legendre.leggauss(qp)
        a = bu[ci][:, None]
        s = a[..., None] + (xp[None, None, :] + 1) * 0.5 * (u - a)[..., None]  # (np, qe, qp)
        vv = np.broadcast_to(v[..., None], s.shape)
        g = _scattered_density(surface, s.ravel(), vv.ravel(), graph).reshape(s.shape)
        G = G + (g * wp[None, None, :]).sum(axis=-1) * 0.5 * (u - a)
        piece = (G * w).sum(axis=1) * D[own, 1]
        edge_int = np.bincount(own, piece, minlength=len(E))
    areas = np.empty(part.n_regions)
    for r, loops in enumerate(part.loops):
        acc = 0.0
        for loop in loops:
            loop = np.asarray(loop)
            fwd = loop >= 0
            acc += edge_int[loop[fwd]].sum() - edge_int[~loop[~fwd]].sum()
        areas[r] = acc
    return areas, total


def surface_area(surface: BSplineSurface, *, qu: int = 6, qv: int = 12) -> float:
    """Area of the whole surface over its domain, mm² (tensor Gauss / Fejér rule per knot cell)."""
    from threadpoolctl import threadpool_limits

    bu = _breakpoints(surface.knots_u, surface.degree_u)
    bv = _breakpoints(surface.knots_v, surface.degree_v)
    with threadpool_limits(limits=1):
        return _column_table(surface, bu, bv, qu, qv)[2]
