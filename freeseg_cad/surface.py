"""A tensor-product B-spline surface as a small container of arrays, evaluated vectorised.

This module imports no OpenCascade: :mod:`freeseg_cad.occ.surface` converts a
:class:`BSplineSurface` to ``Geom_BSplineSurface`` / ``cadquery.Face`` and back.

The fitted surfaces of freeseg_cad are graphs ``z = f(x, y)`` whose parameters *are* the
machine coordinates: ``u = x`` and ``v = y`` in mm. Their poles sit at the Greville abscissae
of the knot vectors, which makes ``x(u, v) = u`` and ``y(u, v) = v`` exactly (a B-spline of
degree >= 1 reproduces linear functions from its Greville points). The container itself is
general (any poles), and so is the evaluation.

Evaluating derivatives from the poles and knots here (scipy) agrees with OpenCascade's
``GeomLProp_SLProps`` to about 1e-14 (see ``tests/test_surface.py``), vectorised where the OCP
binding takes one call per point (docs/benchmarks.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["BSplineSurface", "basis_matrix", "greville"]

#: The ``format`` and ``version`` keys of :meth:`BSplineSurface.save`'s file.
SURFACE_FORMAT = "freeseg-surface"
SURFACE_VERSION = 1

_DERIVS = {"S": (0, 0), "Su": (1, 0), "Sv": (0, 1), "Suu": (2, 0), "Suv": (1, 1), "Svv": (0, 2)}


def greville(knots: np.ndarray, degree: int) -> np.ndarray:
    """Greville abscissae of a clamped knot vector.

    Parameters
    ----------
    knots : (m + degree + 1,) float
        Full knot vector (with repeated end knots).
    degree : int

    Returns
    -------
    (m,) float
        The averages of ``degree`` consecutive interior knots.
    """
    t = np.asarray(knots, float)
    m = len(t) - degree - 1
    idx = np.arange(m)[:, None] + np.arange(1, degree + 1)[None, :]
    return t[idx].mean(axis=1)


def basis_matrix(knots: np.ndarray, degree: int, x: np.ndarray, nderiv: int = 0) -> np.ndarray:
    """Dense matrix of the B-spline basis functions (or a derivative) at parameters.

    Parameters
    ----------
    knots : (m + degree + 1,) float
    degree : int
    x : (n,) float
    nderiv : int
        Derivative order.

    Returns
    -------
    (n, m) float
        ``B[i, j]`` = ``N_j^(nderiv)(x[i])``. Used on the axes of a grid, where n and m are at
        most a few thousand, so a dense matrix is the fast form.
    """
    from scipy.interpolate import BSpline

    t = np.asarray(knots, float)
    m = len(t) - degree - 1
    b = BSpline(t, np.eye(m), degree, extrapolate=True)
    return b(np.asarray(x, float), nu=nderiv)


@dataclass(frozen=True)
class BSplineSurface:
    """Non-rational tensor-product B-spline surface.

    Attributes
    ----------
    knots_u : (nu + degree_u + 1,) float
        Full (clamped) knot vector in u, mm for the fitted surfaces.
    knots_v : (nv + degree_v + 1,) float
    degree_u, degree_v : int
    poles : (nu, nv, 3) float
        Control points, mm.
    """

    knots_u: np.ndarray
    knots_v: np.ndarray
    degree_u: int
    degree_v: int
    poles: np.ndarray

    def __post_init__(self) -> None:
        nu = len(self.knots_u) - self.degree_u - 1
        nv = len(self.knots_v) - self.degree_v - 1
        if self.poles.shape != (nu, nv, 3):
            raise ValueError(f"poles have shape {self.poles.shape}, knots ask for {(nu, nv, 3)}")

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def from_heights(cls, knots_u, knots_v, degree_u: int, degree_v: int, z: np.ndarray) -> BSplineSurface:
        """A graph surface ``(u, v, f(u, v))`` from its height coefficients.

        Parameters
        ----------
        z : (nu, nv) float
            Height coefficients, mm; the x and y of the poles are the Greville abscissae.
        """
        ku = np.asarray(knots_u, float)
        kv = np.asarray(knots_v, float)
        gu, gv = greville(ku, degree_u), greville(kv, degree_v)
        poles = np.empty((len(gu), len(gv), 3))
        poles[..., 0] = gu[:, None]
        poles[..., 1] = gv[None, :]
        poles[..., 2] = z
        return cls(ku, kv, int(degree_u), int(degree_v), poles)

    # -- files ----------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the surface as an uncompressed ``.npz``: knots, degrees and poles, exactly.

        Parameters
        ----------
        path : str or Path
            The file to write (any name; no ``.npz`` is appended). Written beside itself and
            moved into place, so a reader never sees half a file.

        Returns
        -------
        Path

        Notes
        -----
        Keys: ``format`` (``"freeseg-surface"``), ``version`` (1), ``knots_u``, ``knots_v``
        (float64), ``degree_u``, ``degree_v`` (int), ``poles`` ((nu, nv, 3) float64, mm). Every
        array keeps its float64 bits, so :meth:`load` gives back an equal surface.
        """
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            with open(tmp, "wb") as f:
                np.savez(
                    f,
                    format=np.array(SURFACE_FORMAT),
                    version=np.array(SURFACE_VERSION),
                    knots_u=np.asarray(self.knots_u, np.float64),
                    knots_v=np.asarray(self.knots_v, np.float64),
                    degree_u=np.array(self.degree_u),
                    degree_v=np.array(self.degree_v),
                    poles=np.asarray(self.poles, np.float64),
                )
            tmp.replace(path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | Path) -> BSplineSurface:
        """Read a surface written by :meth:`save`.

        Raises
        ------
        InputError
            The file is missing, is not an ``.npz`` of this format, or its arrays disagree (the
            message names the file and what is wrong).
        """
        from .errors import InputError

        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: no such surface file (freeseg segment writes surface.npz into OUTDIR)")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: not a surface .npz ({exc})") from exc
        if str(data.get("format", "")) != SURFACE_FORMAT:
            raise InputError(f"{path}: not a freeseg surface (format key missing or wrong)")
        if int(data.get("version", -1)) != SURFACE_VERSION:
            raise InputError(f"{path}: surface format version {data.get('version')} is not {SURFACE_VERSION}")
        missing = [k for k in ("knots_u", "knots_v", "degree_u", "degree_v", "poles") if k not in data]
        if missing:
            raise InputError(f"{path}: the surface file lacks {', '.join(missing)}")
        try:
            return cls(
                np.asarray(data["knots_u"], float),
                np.asarray(data["knots_v"], float),
                int(data["degree_u"]),
                int(data["degree_v"]),
                np.asarray(data["poles"], float),
            )
        except ValueError as exc:
            raise InputError(f"{path}: inconsistent surface: {exc}") from exc

    # -- properties -----------------------------------------------------------------------------
    @property
    def domain(self) -> tuple[float, float, float, float]:
        """``(u0, u1, v0, v1)``, the parameter rectangle."""
        pu, pv = self.degree_u, self.degree_v
        return (
            float(self.knots_u[pu]),
            float(self.knots_u[-pu - 1]),
            float(self.knots_v[pv]),
            float(self.knots_v[-pv - 1]),
        )

    @property
    def n_poles(self) -> tuple[int, int]:
        return int(self.poles.shape[0]), int(self.poles.shape[1])

    # -- evaluation -----------------------------------------------------------------------------
    def derivatives(self, u: np.ndarray, v: np.ndarray, nderiv: int = 2) -> dict:
        """Point and partial derivatives at parameter pairs.

        Parameters
        ----------
        u, v : (n,) float
            Parameters (same shape).
        nderiv : int
            0 gives ``S``; 1 adds ``Su``, ``Sv``; 2 adds ``Suu``, ``Suv``, ``Svv``.

        Returns
        -------
        dict of str -> (n, 3) float

        Notes
        -----
        Evaluated by scipy's compiled ``NdBSpline``, one derivative of the 3-vector surface at a
        time. Points on a grid are faster with :meth:`grid_derivatives`.
        """
        from scipy.interpolate import NdBSpline

        u = np.asarray(u, float).ravel()
        v = np.asarray(v, float).ravel()
        if u.shape != v.shape:
            raise ValueError("u and v must have the same shape")
        spl = NdBSpline((self.knots_u, self.knots_v), self.poles, (self.degree_u, self.degree_v))
        xi = np.column_stack([u, v])
        return {name: spl(xi, nu=(a, b)) for name, (a, b) in _DERIVS.items() if a + b <= nderiv}

    def grid_derivatives(self, u: np.ndarray, v: np.ndarray, nderiv: int = 2) -> dict:
        """Point and partial derivatives on the grid ``u x v``.

        Parameters
        ----------
        u : (nu_pts,) float
        v : (nv_pts,) float

        Returns
        -------
        dict of str -> (nu_pts, nv_pts, 3) float
            Same keys as :meth:`derivatives`. Separable: two small basis matrices and dense
            products.
        """
        bu = [basis_matrix(self.knots_u, self.degree_u, u, d) for d in range(nderiv + 1)]
        bv = [basis_matrix(self.knots_v, self.degree_v, v, d) for d in range(nderiv + 1)]
        out = {}
        for name, (a, b) in _DERIVS.items():
            if a + b <= nderiv:
                out[name] = np.einsum("ia,abk,jb->ijk", bu[a], self.poles, bv[b], optimize=True)
        return out

    def evaluate(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Points ``S(u, v)``, (n, 3) mm."""
        return self.derivatives(u, v, 0)["S"]

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """z of a graph surface at (x, y) = (u, v), (n,) mm."""
        return self.evaluate(x, y)[:, 2]
