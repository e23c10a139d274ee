"""Fitting a cloud with a smooth tensor-product B-spline surface ``z = f(x, y)``.

Two solvers share one model, a cubic penalised least-squares B-spline (a P-spline: knots about
one per sample, a fourth-difference penalty on the coefficients, which leaves cubics
unpenalised):

* **grid** (CMM scans): the separable "sandwich" smoother. With ``Z`` the height grid and
  ``B_x``, ``B_y`` the axis basis matrices, the coefficients are
  ``(G_x + λ_x P_x)^-1 B_x^T Z B_y (G_y + λ_y P_y)^-1``. Diagonalising each axis once makes
  generalised cross-validation (GCV) over a 2D grid of ``(λ_x, λ_y)`` cost almost nothing, so the
  smoothing is chosen from the data (noise-aware: it never interpolates noise). Probe misfires' nodes
  are filled from the fit and refitted at GCV's smoothing (EM); a grid with missing nodes (holes) goes
  to the scattered solver on the same knots.
* **scattered** (and jittered grids, grids with holes or misfires): the same penalty, the points
  entering only through the exact normal equations on the knot grid (49 + 16 moments per knot cell,
  one pass over the points), solved by preconditioned conjugate gradients whose preconditioner is
  the grid solver's system for a separable sample density (each axis' own); λ by GCV with the
  residuals of those solves and the trace of that system. Coefficients no sample reaches (outside
  a round part, in a hole) are left out and continued afterwards (:mod:`fit_scattered`,
  :mod:`fit_normal`).

Both then adapt the smoothing locally (:mod:`fit_grid`, :mod:`fit_scattered`): fits at
a tenth of the GCV smoothing up to 10^4 times it, and at each place the heaviest one whose second
derivatives stay within the confidence intervals of all lighter ones (Lepski's method, the
"intersection of confidence intervals" rule), blended smoothly. Gentle areas get heavy smoothing
(the sign of K there hangs on curvatures of 1e-4 /mm), sharp features light smoothing.

Both report max and RMS deviation at the points and *between* them (cell centres of the grid or
midpoints of pairs of samples sharing a knot cell), where an oscillating fit shows; such a fit is
refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import FitError, InputError
from .fit_checks import estimate_noise, fit_notices, height_step
from .fit_grid import fit_grid
from .fit_scattered import fit_scattered
from .fit_spline import UniformSpline
from .surface import BSplineSurface

__all__ = ["FitOptions", "FitResult", "fit_surface", "fit_notices", "detect_grid", "GridLayout"]


@dataclass(frozen=True)
class FitOptions:
    """Options of :func:`fit_surface`.

    Attributes
    ----------
    smoothing : float or None
        ``None``: chosen by GCV. Otherwise a fixed relative penalty weight ``μ`` (λ = μ · tr G / tr P
        on each axis); 0 is least squares with no penalty.
    max_spans : int
        Most knot spans per axis (cost and memory cap; 300 resolves features down to ~1/100 of
        the part).
    knots_per_sample : float
        Knot spans per sample spacing (1 = a knot at every grid line).
    outlier_sigma : float
        Residuals beyond this many robust standard deviations (and beyond ``outlier_floor_mm``)
        are probe misfires: reported, then left out of the fit.
    outlier_floor_mm : float
    max_between_factor : float
        A fit whose between-sample deviation exceeds this many times its at-sample deviation (plus
        the linear-interpolation allowance) is refused as oscillating.
    adaptive : bool
        With GCV smoothing, vary the smoothing over the part (see the module notes); False keeps
        GCV's one value (per axis) everywhere.
    """

    smoothing: float | None = None
    smoothing_boost: float = 1.0
    max_spans: int = 300
    knots_per_sample: float = 1.0
    outlier_sigma: float = 8.0
    outlier_floor_mm: float = 0.02
    max_between_factor: float = 20.0
    adaptive: bool = True


@dataclass(frozen=True)
class GridLayout:
    """A detected regular grid: nodes ``x0 + i * dx``, ``y0 + j * dy``."""

    x: np.ndarray
    y: np.ndarray
    ix: np.ndarray
    iy: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.x), len(self.y)


@dataclass(frozen=True)
class FitResult:
    """A fitted surface and its report.

    Attributes
    ----------
    surface : BSplineSurface
        Graph surface over the cloud's xy bounding box, u = x, v = y (mm).
    uv : (n, 2) float
        Parameters of every input point (its x, y).
    z_fit : (n,) float
        Fitted height at each point, mm.
    max_deviation_mm, rms_deviation_mm : float
        ``|z - f(x, y)|`` over the points used (outliers excluded).
    max_between_mm : float
        Largest deviation between samples from the linear interpolation of the data there (includes
        the interpolation's own error, which is of order pitch² · curvature / 8).
    layout : str
        "grid", "grid_with_holes" or "scattered".
    outliers : (k,) int
        Indices of points judged probe misfires and left out.
    smoothing : tuple of float
        The relative penalty weights used (u, v).
    grid : GridLayout or None
        The regular grid the points lie on (holes allowed), or None for a scattered cloud.
    spline : UniformSpline or None
        The same surface on its uniform, unclamped knots (what the solvers fit): evaluates at many
        points faster than the clamped form (:meth:`sample_derivatives`).
    noise_mm : float
        The measurement noise the samples show about their local shape, independently of the fit
        (:func:`freeseg_cad.fit_checks.estimate_noise`), mm.
    height_step_mm : float
        The step of quantised heights, 0 when they are not (:func:`freeseg_cad.fit_checks.height_step`).
    """

    surface: BSplineSurface
    uv: np.ndarray
    z_fit: np.ndarray
    max_deviation_mm: float
    rms_deviation_mm: float
    max_between_mm: float
    layout: str
    outliers: np.ndarray
    smoothing: tuple[float, float]
    extra: dict = field(default_factory=dict)
    grid: GridLayout | None = None
    spline: UniformSpline | None = None
    noise_mm: float = 0.0
    height_step_mm: float = 0.0

    def sample_derivatives(self) -> dict:
        """``fx, fy`` and ``fxx, fxy, fyy`` (1/mm) of the surface at every point's (u, v), (n,) each:
        separable on a complete grid, from :attr:`spline` otherwise."""
        u, v = self.uv[:, 0], self.uv[:, 1]
        names = {(1, 0): "fx", (0, 1): "fy", (2, 0): "fxx", (1, 1): "fxy", (0, 2): "fyy"}
        g = self.grid
        if g is not None and len(g.x) * len(g.y) <= 1.5 * len(g.ix):  # (nearly) full: on the grid, gathered
            d = self.surface.grid_derivatives(g.x, g.y, 2)
            keys = {"fx": "Su", "fy": "Sv", "fxx": "Suu", "fxy": "Suv", "fyy": "Svv"}
            return {k: d[s][g.ix, g.iy, 2] for k, s in keys.items()}
        if self.spline is not None:
            d = self.spline.derivatives(u, v, which=tuple(names))
            return {names[w]: d[w] for w in names}
        d = self.surface.derivatives(u, v, 2)
        return {
            "fx": d["Su"][:, 2],
            "fy": d["Sv"][:, 2],
            "fxx": d["Suu"][:, 2],
            "fxy": d["Suv"][:, 2],
            "fyy": d["Svv"][:, 2],
        }

    def report(self) -> dict:
        """The manifest's ``fit`` object."""
        s = self.surface
        return {
            "max_deviation_mm": self.max_deviation_mm,
            "rms_deviation_mm": self.rms_deviation_mm,
            "max_between_samples_mm": self.max_between_mm,
            "degree": [s.degree_u, s.degree_v],
            "poles": list(s.n_poles),
            "layout": self.layout,
            "smoothing": list(self.smoothing),
            "outliers": int(self.outliers.size),
            "outlier_indices": [int(i) for i in self.outliers[:100]],
            "noise_mm": self.noise_mm,
            "height_step_mm": self.height_step_mm,
            **self.extra,
        }


# -- grid detection -----------------------------------------------------------------------------
def detect_grid(xy: np.ndarray, *, rel_tol: float = 1e-6) -> GridLayout | None:
    """The regular grid the points lie on, or None.

    Accepts holes (missing nodes) as long as at least half of the nodes are present; node
    positions must be exact to ``rel_tol`` of the pitch (jittered grids are fitted as scattered
    points, which is exact for them).
    """
    n = xy.shape[0]
    axes = []
    for k in range(2):
        c = xy[:, k]
        lo, hi = float(c.min()), float(c.max())
        u = np.unique(c)
        if u.size < 4 or u.size > n // 2 + 2:
            return None
        d = np.diff(u)
        pitch = float(np.median(d))
        m = int(round((hi - lo) / pitch)) + 1
        idx = np.round((c - lo) / pitch).astype(np.int64)
        exact_tol = max(rel_tol * pitch, 1e-9 * max(abs(hi), abs(lo), 1.0)) * 10
        if np.abs(c - (lo + idx * pitch)).max() > exact_tol:
            pitch = (hi - lo) / (m - 1)
            idx = np.round((c - lo) / pitch).astype(np.int64)
            if np.abs(c - (lo + idx * pitch)).max() > rel_tol * pitch * 100:
                return None
        axes.append((lo + np.arange(m) * ((hi - lo) / (m - 1)), idx))
    (gx, ix), (gy, iy) = axes
    if n < 0.5 * len(gx) * len(gy):
        return None
    return GridLayout(gx, gy, ix, iy)


# -- shared pieces ------------------------------------------------------------------------------
def fit_surface(points: np.ndarray, options: FitOptions | None = None, *, progress=None) -> FitResult:
    """Fit a smooth cubic B-spline graph surface to a cloud.

    Parameters
    ----------
    points : (n, 3) float
        x, y, z in mm (validated: see :func:`freeseg_cad.cloud.validate_points`).
    options : FitOptions, optional

    Returns
    -------
    FitResult

    Raises
    ------
    FitError
        When the fitted surface oscillates between the samples, or the cloud is too sparse for
        the knot layout.
    """
    opts = options or FitOptions()
    if opts.smoothing is not None and not (np.isfinite(opts.smoothing) and opts.smoothing >= 0):
        raise InputError(f"smoothing {opts.smoothing} must be a number >= 0 (or auto)")
    pts = np.asarray(points, float)
    grid = detect_grid(pts[:, :2])
    try:
        done = None
        if grid is not None and len(pts) == grid.shape[0] * grid.shape[1]:
            done = fit_grid(pts, grid, opts, progress)
        if done is None and grid is not None:
            layout = "grid" if len(pts) == grid.shape[0] * grid.shape[1] else "grid_with_holes"
            done = fit_scattered(pts, opts, progress, grid=grid, layout=layout)
        if done is None:
            done = fit_scattered(pts, opts, progress)
        surf, z_fit, outliers, between = done.surface, done.z_fit, done.outliers, done.between_mm
    except np.linalg.LinAlgError as exc:
        raise FitError(
            f"the surface fit failed numerically ({exc}); the cloud may be too sparse or uneven"
        ) from exc
    used = np.ones(len(pts), bool)
    used[outliers] = False
    dev = np.abs(pts[used, 2] - z_fit[used])
    max_dev, rms = float(dev.max()), float(np.sqrt(np.mean(dev * dev)))
    zr = float(np.ptp(pts[:, 2]))
    pole_cap = 10 * (zr + np.abs(pts[:, 2]).max() + 1)
    if not np.all(np.isfinite(surf.poles)) or np.abs(surf.poles[..., 2]).max() > pole_cap:
        raise FitError(
            "the fitted surface has absurd poles (it oscillates); try --smoothing with a larger value"
        )
    # oscillation between samples: allow the linear interpolation's own error (estimated from the
    # fitted surface's curvature) plus a multiple of the deviation at the samples
    allowance = opts.max_between_factor * (max_dev + 1e-6) + 0.25 * zr
    if between > allowance:
        raise FitError(
            f"the fitted surface deviates {between:.3g} mm between the samples "
            f"(at the samples {max_dev:.3g} mm): it oscillates; increase the smoothing"
        )
    return FitResult(
        surface=surf,
        uv=np.ascontiguousarray(pts[:, :2]),
        z_fit=z_fit,
        max_deviation_mm=max_dev,
        rms_deviation_mm=rms,
        max_between_mm=between,
        layout=done.layout,
        outliers=np.asarray(outliers, dtype=np.int64),
        smoothing=(float(done.smoothing[0]), float(done.smoothing[1])),
        extra=done.extra,
        grid=grid,
        spline=done.spline,
        noise_mm=estimate_noise(pts[used, :2], pts[used, 2], done.spline.grid),
        height_step_mm=height_step(pts[:, 2]),
    )
