"""Gaussian, mean and principal curvatures of a surface and the paper's classification.

Sign convention (docs/format.md, Conventions): the surface normal points up (+z for the graph surfaces of this
project), so a bowl has H > 0, and a positive principal curvature is concave: the side a ball-end
tool sits on. The concave radius ``1 / k1`` (``k1 > 0``) is the largest ball that does not gouge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constants import KIND_CODES, TOL, Tolerances
from .surface import BSplineSurface

__all__ = [
    "Curvature",
    "curvature_from_derivatives",
    "graph_curvature",
    "surface_curvature",
    "sample_curvature",
    "classify",
    "planar_curvature",
]


@dataclass(frozen=True)
class Curvature:
    """Curvatures at n points (1/mm).

    Attributes
    ----------
    K : (n,) float
        Gaussian curvature, 1/mm².
    H : (n,) float
        Mean curvature, 1/mm (upward normal: H > 0 concave).
    k1, k2 : (n,) float
        Principal curvatures, ``k1 >= k2``, 1/mm.
    """

    K: np.ndarray
    H: np.ndarray
    k1: np.ndarray
    k2: np.ndarray

    @property
    def concave_radius_mm(self) -> np.ndarray:
        """``1 / k1`` where ``k1 > 0``, else ``inf``: the largest gouge-free ball radius, (n,) mm."""
        with np.errstate(divide="ignore"):
            return np.where(self.k1 > 0, 1.0 / np.where(self.k1 > 0, self.k1, 1.0), np.inf)

    def take(self, idx) -> Curvature:
        return Curvature(self.K[idx], self.H[idx], self.k1[idx], self.k2[idx])


def curvature_from_derivatives(d: dict) -> Curvature:
    """Curvatures from first and second partial derivatives.

    Parameters
    ----------
    d : dict
        ``Su, Sv, Suu, Suv, Svv`` as (..., 3) arrays.

    Returns
    -------
    Curvature
        Arrays flattened to (n,).
    """
    # component-wise on (n,) arrays, not cross/einsum on (n, 3): faster (docs/benchmarks.md)
    names = ("Su", "Sv", "Suu", "Suv", "Svv")
    su, sv, suu, suv, svv = (np.asarray(d[k], float).reshape(-1, 3).T for k in names)
    nx = su[1] * sv[2] - su[2] * sv[1]
    ny = su[2] * sv[0] - su[0] * sv[2]
    nz = su[0] * sv[1] - su[1] * sv[0]
    inv = 1.0 / np.sqrt(nx * nx + ny * ny + nz * nz)
    inv = np.where(nz < 0, -inv, inv)  # upward normal
    nx *= inv
    ny *= inv
    nz *= inv
    E = su[0] * su[0] + su[1] * su[1] + su[2] * su[2]
    F = su[0] * sv[0] + su[1] * sv[1] + su[2] * sv[2]
    G = sv[0] * sv[0] + sv[1] * sv[1] + sv[2] * sv[2]
    L = suu[0] * nx + suu[1] * ny + suu[2] * nz
    M = suv[0] * nx + suv[1] * ny + suv[2] * nz
    N = svv[0] * nx + svv[1] * ny + svv[2] * nz
    det = E * G - F * F
    K = (L * N - M * M) / det
    H = (E * N + G * L - 2 * F * M) / (2 * det)
    root = np.sqrt(np.maximum(H * H - K, 0.0))
    return Curvature(K, H, H + root, H - root)


def graph_curvature(fx, fy, fxx, fxy, fyy) -> Curvature:
    """Curvatures of a graph ``z = f(x, y)`` from its partial derivatives (n,) each (1/mm for the
    second ones): the same values as :func:`curvature_from_derivatives` of ``(x, y, f(x, y))``,
    without building the (n, 3) vectors."""
    fx, fy, fxx, fxy, fyy = (np.asarray(a, float).ravel() for a in (fx, fy, fxx, fxy, fyy))
    w2 = 1.0 + fx * fx + fy * fy
    K = (fxx * fyy - fxy * fxy) / (w2 * w2)
    H = ((1.0 + fy * fy) * fxx - 2.0 * fx * fy * fxy + (1.0 + fx * fx) * fyy) / (2.0 * w2 * np.sqrt(w2))
    root = np.sqrt(np.maximum(H * H - K, 0.0))
    return Curvature(K, H, H + root, H - root)


def sample_curvature(fit) -> Curvature:
    """Curvatures of a fit's surface at its own samples (the points' (u, v)), by the fastest exact route
    (:meth:`freeseg_cad.fit.FitResult.sample_derivatives`: separable on a grid, on the fit's uniform
    knots for scattered points)."""
    return graph_curvature(**fit.sample_derivatives())


def surface_curvature(surf: BSplineSurface, u: np.ndarray, v: np.ndarray) -> Curvature:
    """Exact curvatures of the B-spline surface at parameter pairs ``(u, v)``, (n,) each."""
    return curvature_from_derivatives(surf.derivatives(u, v, 2))


def planar_curvature(extent_mm: float, tol: Tolerances = TOL) -> float:
    """The curvature (1/mm) under which a point counts as planar, for a part of xy diagonal
    ``extent_mm`` (see :class:`~freeseg_cad.constants.Tolerances`)."""
    return 1.0 / (tol.planar_radius_factor * max(float(extent_mm), 1e-9))


def classify(c: Curvature, *, planar_k: float, tol: Tolerances = TOL) -> np.ndarray:
    """Kind code per point: 0 convex (incl. planar), 1 concave, 2 saddle (paper, section 4.2).

    Parameters
    ----------
    c : Curvature
    planar_k : float
        Planar curvature, 1/mm (:func:`planar_curvature`).

    Returns
    -------
    (n,) int8
        K >= 0 and H < 0 convex; K >= 0 and H > 0 concave; K < 0 saddle; both principal
        curvatures under ``planar_k``: planar, reported as convex. K counts as 0 where the smaller
        principal curvature (in magnitude) is under ``umbilic_factor * planar_k``.
    """
    small = np.minimum(np.abs(c.k1), np.abs(c.k2))
    big = np.maximum(np.abs(c.k1), np.abs(c.k2))
    saddle = (c.k1 > 0) & (c.k2 < 0) & (small >= tol.umbilic_factor * planar_k)
    concave = ~saddle & (c.H > 0)
    planar = big < planar_k
    kind = np.where(
        saddle, KIND_CODES["saddle"], np.where(concave, KIND_CODES["concave"], KIND_CODES["convex"])
    )
    kind[planar] = KIND_CODES["convex"]
    return kind.astype(np.int8)
