"""Fitting a cloud with a smooth tensor-product B-spline surface ``z = f(x, y)``.

Two solvers share one model, a cubic penalised least-squares B-spline (a P-spline: knots about
one per sample, a fourth-difference penalty on the coefficients, which leaves cubics
unpenalised):

* **grid** (CMM scans): the separable "sandwich" smoother. With ``Z`` the height grid and
  ``B_x``, ``B_y`` the axis basis matrices, the coefficients are
  ``(G_x + λ_x P_x)^-1 B_x^T Z B_y (G_y + λ_y P_y)^-1``. Diagonalising each axis once makes
  generalised cross-validation (GCV) over a 2D grid of ``(λ_x, λ_y)`` cost almost nothing, so the
  smoothing is chosen from the data (noise-aware: it never interpolates noise). Missing nodes
  (holes) and outliers are filled by the current fit and refitted (EM), which converges to the
  penalised fit of the points that are there.
* **scattered** (and jittered grids): a sparse design matrix (row-wise Kronecker product of the
  axis bases), normal equations with the same penalty, λ by GCV with a stochastic (Hutchinson)
  trace, solved by sparse LU.

Both then adapt the smoothing locally (:func:`_adapt_grid`, :func:`_adapt_scattered`): fits at
a tenth of the GCV smoothing up to 10^4 times it, and at each place the heaviest one whose second
derivatives stay within the confidence intervals of all lighter ones (Lepski's method, the
"intersection of confidence intervals" rule), blended smoothly. Gentle areas get heavy smoothing
(the sign of K there hangs on curvatures of 1e-4 /mm), sharp features light smoothing.

Both report max and RMS deviation at the points and *between* them (cell centres of the grid or
midpoints of nearest-neighbour pairs), where an oscillating fit shows; such a fit is refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import FitError, InputError
from .surface import BSplineSurface, basis_matrix

PENALTY_ORDER = 4
__all__ = ["FitOptions", "FitResult", "fit_surface", "detect_grid", "GridLayout"]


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
def _knots(lo: float, hi: float, spans: int, degree: int = 3) -> np.ndarray:
    """Uniform *unclamped* knots whose valid range ``[t_3, t_-4]`` is ``[lo, hi]``.

    Fitting on uniform, full-support basis functions and clamping afterwards (exactly:
    :func:`_clamp`) keeps the curvature right up to the edges; a clamped basis fitted directly had
    curvature errors ~30x the interior's in the outer 3 mm of a 1 mm grid.
    """
    h = (hi - lo) / spans
    t = lo + h * np.arange(-degree, spans + degree + 1)
    t[degree], t[-degree - 1] = lo, hi
    return t


def _clamp(knots: np.ndarray, degree: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Clamped knots with the same interior knots, and the matrix taking coefficients on
    ``knots`` to coefficients on them (exact: both span the same space on ``[lo, hi]``)."""
    lo, hi = knots[degree], knots[-degree - 1]
    kc = np.r_[[lo] * (degree + 1), knots[degree + 1 : -degree - 1], [hi] * (degree + 1)]
    from .surface import greville

    g = greville(kc, degree)
    T = np.linalg.solve(basis_matrix(kc, degree, g), basis_matrix(knots, degree, g))
    return kc, T


def _clamped_surface(ku, kv, C) -> BSplineSurface:
    kcu, Tu = _clamp(ku)
    kcv, Tv = _clamp(kv)
    return BSplineSurface.from_heights(kcu, kcv, 3, 3, Tu @ C @ Tv.T)


SCATTER_SPACING = 1.5
SCREEN_SMOOTHING = 1.0  # relative smoothing of the fit that screens for probe misfires
EM_RELAX = 1.5
ADAPT_FACTORS = 10.0 ** np.arange(-1.0, 4.01)  # candidate smoothings, relative to GCV's
ADAPT_GAMMA = 2.0  # confidence-interval half width, standard deviations (Lepski / ICI rule)
ADAPT_BLUR_SPANS = 3.0  # the chosen smoothing varies over about this many knot spans
ADAPT_EVAL_MAX = 160  # most evaluation points per axis for the choice (every k-th coefficient)
ADAPT_NOISE_SAMPLES = 16  # simulated noise clouds for the scattered solver's standard deviations


def _diff_penalty(m: int, order: int = PENALTY_ORDER) -> np.ndarray:
    """Difference penalty ``D^T D`` of ``order`` on ``m`` coefficients.

    Order 4 leaves cubics unpenalised. With order 3 (quadratics free) the smoothing biased the
    second derivative across the cloud's edge by up to 3e-3 /mm on ``peaks`` (a one-sided window
    extrapolates the curvature there, so its bias is of first order in the window); a heavier
    penalty weight at the border (tried: 31x) traded that bias for variance at best. The local
    adaptation (:func:`_adapt_grid`) now sets the smoothing at the edges as elsewhere. With
    ``m <= order`` coefficients (a single knot span: 4) the order drops to ``m - 1``.
    """
    D = np.diff(np.eye(m), n=min(order, m - 1), axis=0)
    return D.T @ D


def _spans_for(n_samples: int, opts: FitOptions) -> int:
    return int(max(1, min(opts.max_spans, round((n_samples - 1) * opts.knots_per_sample) - 3)))


class _AxisSmoother:
    """One axis of the sandwich smoother, diagonalised: ``S(μ) = W diag(1/(1+μd)) W^T``.

    Uses the generalised eigenproblem ``G v = θ (G + sP) v`` (θ in [0, 1], the penalty's null
    space at θ = 1 exactly to rounding); the textbook Cholesky form ``R^-1 P R^-T`` lost the null
    space (cond(G) ~ 2e11 with the outer, barely supported basis functions) and biased quadratics.
    """

    def __init__(self, x: np.ndarray, knots: np.ndarray):
        from scipy.linalg import eigh

        B = basis_matrix(knots, 3, x)
        G = B.T @ B
        P = _diff_penalty(B.shape[1])
        self.scale = float(np.trace(G) / np.trace(P))
        theta, V = eigh(G, G + self.scale * P)
        theta = np.clip(theta, 1e-300, 1.0)
        self.d = (1.0 - theta) / theta
        self.T = V / np.sqrt(theta)[None, :]  # coefficients = T diag(shrink) W^T data
        self.W = B @ self.T
        self.B = B

    def shrink(self, mu: float) -> np.ndarray:
        return 1.0 / (1.0 + mu * self.d)


def _ici_choice(est: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """Per point, the index of the heaviest candidate whose confidence intervals meet those of
    every lighter one (Lepski's method; Katkovnik's "intersection of confidence intervals").

    Parameters
    ----------
    est, sd : (k, c, ...) float
        Estimates (here the second derivatives fxx, fxy, fyy) of ``k`` candidates ordered from the
        lightest smoothing to the heaviest, and their standard deviations.

    Returns
    -------
    (...) int
        While the smoothing grows, the variance falls and the bias grows; the intervals
        ``est ± ADAPT_GAMMA sd`` stop meeting where the bias has become comparable to the
        standard deviation: the candidate before is the local bias/variance balance.
    """
    gamma = ADAPT_GAMMA
    lo = np.full(est.shape[1:], -np.inf)
    hi = np.full(est.shape[1:], np.inf)
    ok = np.ones(est.shape[2:], bool)
    choice = np.zeros(est.shape[2:], np.int64)
    for k in range(est.shape[0]):
        lo = np.maximum(lo, est[k] - gamma * sd[k])
        hi = np.minimum(hi, est[k] + gamma * sd[k])
        ok &= (lo <= hi).all(axis=0)
        choice[ok] = k
    return choice


def _blend(Cs: list[np.ndarray], choice: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients ``sum_k w_k C_k`` with weights that vary smoothly over the coefficient grid.

    ``choice`` is the candidate index at every ``step``-th coefficient (both axes). It is made
    conservative (minimum over 3 x 3 neighbours), smoothed over ``ADAPT_BLUR_SPANS`` knot spans
    (abrupt weights put their own second derivative, times the candidates' difference, into the
    curvature: kinds on ``bumps`` fell from 99.4 to 98.6 % without it), and interpolated to every
    coefficient; the weights are linear in that fractional index. They sum to 1, so polynomials
    the penalty leaves free are still reproduced exactly. Returns the coefficients and the
    fractional index per coefficient.
    """
    from scipy.ndimage import gaussian_filter, minimum_filter

    ch = minimum_filter(choice.astype(float), size=3, mode="nearest")
    ch = gaussian_filter(ch, ADAPT_BLUR_SPANS / step, mode="nearest")
    m0, m1 = Cs[0].shape
    if step > 1:
        i0, i1 = np.arange(m0) / step, np.arange(m1) / step
        ch = np.array([np.interp(i1, np.arange(ch.shape[1]), row) for row in ch])
        ch = np.array([np.interp(i0, np.arange(ch.shape[0]), col) for col in ch.T]).T
    C = np.zeros_like(Cs[0])
    for k, Ck in enumerate(Cs):
        w = np.clip(1.0 - np.abs(ch - k), 0.0, 1.0)
        if w.any():
            C += w * Ck
    return C, ch


def _adapt_report(ch: np.ndarray, mus) -> dict:
    """The manifest's summary of the adapted smoothing: relative weights (as ``smoothing``) at the
    5th, 50th and 95th percentile of the coefficients."""
    q = np.percentile(ch, [5, 50, 95])
    e = np.interp(q, np.arange(len(ADAPT_FACTORS)), np.log10(ADAPT_FACTORS))
    return {"percentiles": [5, 50, 95], "smoothing": [[float(m * 10.0**x) for x in e] for m in mus]}


def _coef_centres(knots: np.ndarray, m: int, step: int) -> np.ndarray:
    """Centres of the ``m`` uniform cubic basis functions (knot ``j + 2``), clipped to the domain."""
    return np.clip(knots[2 : 2 + m], knots[3], knots[-4])[::step]


def _adapt_grid(Zh, ax, ay, ku, kv, mus, sigma):
    """Locally adapted coefficients on a grid: :func:`_ici_choice` over the sandwich fits at
    ``ADAPT_FACTORS`` times the GCV smoothing, second derivatives and their exact standard
    deviations (separable: the columns of ``W`` are orthonormal) at the coefficient centres."""
    m0, m1 = len(ax.d), len(ay.d)
    step = max(1, -(-max(m0, m1) // ADAPT_EVAL_MAX))
    Ax = [basis_matrix(ku, 3, _coef_centres(ku, m0, step), d) @ ax.T for d in range(3)]
    Ay = [basis_matrix(kv, 3, _coef_centres(kv, m1, step), d) @ ay.T for d in range(3)]
    K = len(ADAPT_FACTORS)
    est = np.empty((K, 3, Ax[0].shape[0], Ay[0].shape[0]))
    sd = np.empty_like(est)
    Cs = []
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        for k, f in enumerate(ADAPT_FACTORS):
            sx, sy = ax.shrink(mus[0] * f), ay.shrink(mus[1] * f)
            S = sx[:, None] * Zh * sy[None, :]
            Cs.append(ax.T @ S @ ay.T.T)
            for c, (a, b) in enumerate(((2, 0), (1, 1), (0, 2))):
                est[k, c] = Ax[a] @ S @ Ay[b].T
                vx = ((Ax[a] * sx[None, :]) ** 2).sum(axis=1)
                vy = ((Ay[b] * sy[None, :]) ** 2).sum(axis=1)
                sd[k, c] = sigma * np.sqrt(np.outer(vx, vy))
    return _blend(Cs, _ici_choice(est, sd), step)


def _fit_grid(pts: np.ndarray, grid: GridLayout, opts: FitOptions, progress=None):
    nx, ny = grid.shape
    ku = _knots(grid.x[0], grid.x[-1], _spans_for(nx, opts))
    kv = _knots(grid.y[0], grid.y[-1], _spans_for(ny, opts))
    ax, ay = _AxisSmoother(grid.x, ku), _AxisSmoother(grid.y, kv)
    Z = np.full((nx, ny), np.nan)
    Z[grid.ix, grid.iy] = pts[:, 2]
    have = np.isfinite(Z)
    used = have.copy()
    z_mean = float(np.nanmean(Z))
    Zw = np.where(have, Z, z_mean)
    zr = max(float(np.ptp(pts[:, 2])), 1e-3)
    mus = [opts.smoothing, opts.smoothing]

    def converge(Zw, used, max_iter=400):
        """Fit; where nodes are missing, fill them with the fit and refit (EM, over-relaxed by
        ``EM_RELAX``: plain EM needed hundreds of sweeps to close a 3 mm hole) until stable."""
        prev = None
        for it in range(max_iter):
            Zh = ax.W.T @ Zw @ ay.W
            if opts.smoothing is None and (it < 3 or it % 5 == 0):
                mx, my = _gcv_grid(Zw, Zh, ax, ay, int(used.sum()))
                mus[:] = [mx * opts.smoothing_boost, my * opts.smoothing_boost]
            sx, sy = ax.shrink(mus[0]), ay.shrink(mus[1])
            with np.errstate(over="ignore", invalid="ignore"):
                C = ax.T @ (sx[:, None] * Zh * sy[None, :]) @ ay.T.T
                F = ax.B @ C @ ay.B.T
            if used.all() and (opts.smoothing is not None or it >= 2):
                return C, F
            change = np.inf if prev is None else float(np.abs(F - prev).max())
            prev = F
            Zw = np.where(used, Z, Zw + EM_RELAX * (F - Zw)) if it >= 3 else np.where(used, Z, F)
            if change < 1e-8 * zr and it >= 3:
                return C, F
        return C, F

    # probe misfires first, at a fixed moderate smoothing: GCV with the spikes in would follow them
    mus[:] = [SCREEN_SMOOTHING, SCREEN_SMOOTHING] if opts.smoothing is None else mus
    Zh = ax.W.T @ Z @ ay.W
    F0 = ax.B @ (ax.T @ (ax.shrink(mus[0])[:, None] * Zh * ay.shrink(mus[1])[None, :]) @ ay.T.T) @ ay.B.T
    r = Z - F0
    sig = 1.4826 * np.median(np.abs(r))
    out = _isolated_spikes(r, max(opts.outlier_sigma * sig, opts.outlier_floor_mm))
    thr = max(opts.outlier_sigma * sig, opts.outlier_floor_mm)
    used &= ~out
    mus[:] = [opts.smoothing, opts.smoothing]
    # isolated missing nodes: the EM fill converges in a few sweeps (large holes go to the sparse solver)
    C, F = converge(np.where(used, Z, F0), used)
    back = out & (np.abs(Z - F) <= thr)  # a suspect the final surface explains is a point, not a misfire
    if back.any():
        used |= back
        C, F = converge(np.where(used, Z, F), used)
    mu_x, mu_y = mus
    extra = {}
    if opts.smoothing is None and opts.adaptive:
        Zw = np.where(used, Z, F)
        n_used = int(used.sum())
        tr = float(ax.shrink(mu_x).sum() * ay.shrink(mu_y).sum())
        sigma = float(np.sqrt(np.sum((Z - F)[used] ** 2) / max(n_used - tr, 1.0)))
        C, ch = _adapt_grid(ax.W.T @ Zw @ ay.W, ax, ay, ku, kv, (mu_x, mu_y), sigma)
        F = ax.B @ C @ ay.B.T
        extra["adaptive_smoothing"] = _adapt_report(ch, (mu_x, mu_y))
    outliers = np.zeros(0, dtype=np.int64)
    node_out = have & ~used
    if node_out.any():
        lookup = np.full((nx, ny), -1, dtype=np.int64)
        lookup[grid.ix, grid.iy] = np.arange(len(pts))
        outliers = np.sort(lookup[node_out])
    surf = _clamped_surface(ku, kv, C)
    z_fit = F[grid.ix, grid.iy]
    # between samples: cell centres against the bilinear mean of the four corners present
    cx = 0.5 * (grid.x[:-1] + grid.x[1:])
    cy = 0.5 * (grid.y[:-1] + grid.y[1:])
    Fc = basis_matrix(ku, 3, cx) @ C @ basis_matrix(kv, 3, cy).T
    Zc = np.where(used, Z, np.nan)
    corners = np.stack([Zc[:-1, :-1], Zc[1:, :-1], Zc[:-1, 1:], Zc[1:, 1:]])
    ok = np.isfinite(corners).all(axis=0)
    between = np.abs(Fc - corners.mean(axis=0))[ok]
    layout = "grid" if have.all() else "grid_with_holes"
    return surf, z_fit, outliers, float(between.max()) if between.size else 0.0, layout, (mu_x, mu_y), extra


def _isolated_spikes(r: np.ndarray, thr: float) -> np.ndarray:
    """Probe misfires on a grid: residuals over ``thr`` and over 3x the median of the 8 neighbours.

    A misfire is one point (its neighbours' residuals are what the pull of the spike leaves); an
    unresolved sharp feature (a pit narrower than the pitch) leaves a patch of large residuals,
    which is the surface, not an outlier.
    """
    a = np.abs(r)
    pad = np.pad(a, 1, mode="edge")
    nx, ny = a.shape
    neigh = np.stack([pad[1 + di : 1 + di + nx, 1 + dj : 1 + dj + ny]
                      for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj])
    # the spike, not its pull
    return (a > thr) & (a > 3.0 * np.median(neigh, axis=0)) & (a >= neigh.max(axis=0))


def _isolated_points(xy: np.ndarray, r: np.ndarray, thr: float) -> np.ndarray:
    """:func:`_isolated_spikes` for points anywhere: over ``thr`` and 3x the median of the 8 nearest."""
    from scipy.spatial import cKDTree

    a = np.abs(r)
    cand = np.flatnonzero(a > thr)
    out = np.zeros(len(r), bool)
    if cand.size:
        _, nb = cKDTree(xy).query(xy[cand], k=9)
        na = a[nb[:, 1:]]
        out[cand] = (a[cand] > 3.0 * np.median(na, axis=1)) & (a[cand] >= na.max(axis=1))
    return out


def _gcv_grid(Zw, Zh, ax, ay, n_used):
    """(μ_x, μ_y) minimising GCV over a log grid; RSS from the diagonalised form."""
    total = float(np.sum(Zw * Zw)) - float(np.sum(Zh * Zh))  # part outside the spline space
    mus = np.logspace(-9, 6, 61)
    Sx = 1.0 / (1.0 + np.outer(mus, ax.d))  # (k, mx)
    Sy = 1.0 / (1.0 + np.outer(mus, ay.d))
    Zh2 = Zh * Zh
    n = Zw.size
    best, arg = np.inf, (mus[0], mus[0])
    for i, sx in enumerate(Sx):
        # RSS(i, j) = total + sum_ab (1 - sx_a sy_b)^2 Zh2_ab, for all j at once
        one = (1.0 - sx)[:, None]
        # (1 - sx sy)^2 = 1 - 2 sx sy + sx^2 sy^2
        A0 = Zh2.sum()
        A1 = (sx @ Zh2) @ Sy.T  # (k,)
        A2 = ((sx * sx) @ Zh2) @ (Sy * Sy).T
        rss = total + A0 - 2 * A1 + A2
        tr = sx.sum() * Sy.sum(axis=1)
        gcv = n * np.maximum(rss, 1e-300) / np.maximum(n - tr, 1e-9) ** 2
        j = int(np.argmin(gcv))
        del one
        if gcv[j] < best:
            best, arg = gcv[j], (mus[i], mus[j])
    return float(arg[0]), float(arg[1])


def _adapt_scattered(factor, rhs, A, ku, kv, shape, sigma, n_noise: int = ADAPT_NOISE_SAMPLES):
    """:func:`_adapt_grid` for the sparse solver: the candidates are sparse LU solves, and the
    standard deviations of their second derivatives come from ``n_noise`` simulated noise clouds
    (the same ones for every candidate) fitted alike, smoothed over a knot span or so.

    Parameters
    ----------
    factor : callable
        ``factor(f)`` -> the LU factorisation of the system at ``f`` times the GCV smoothing.
    rhs : (m,) float
        ``A^T z``.
    A : sparse (n, m)
        Design matrix of the points used.
    shape : (m0, m1)
        Coefficient grid.
    sigma : float
        Noise standard deviation, mm.
    """
    from scipy.ndimage import gaussian_filter

    m0, m1 = shape
    step = max(1, -(-max(m0, m1) // ADAPT_EVAL_MAX))
    Ex = [basis_matrix(ku, 3, _coef_centres(ku, m0, step), d) for d in range(3)]
    Ey = [basis_matrix(kv, 3, _coef_centres(kv, m1, step), d) for d in range(3)]
    noise = A.T @ np.random.default_rng(2024).standard_normal((A.shape[0], n_noise))
    K = len(ADAPT_FACTORS)
    est = np.empty((K, 3, Ex[0].shape[0], Ey[0].shape[0]))
    sd = np.empty_like(est)
    Cs = [None] * K
    # the GCV weight (factor 1) first: its factorisation is the one at hand
    for k in sorted(range(K), key=lambda k: abs(np.log(ADAPT_FACTORS[k]))):
        lu = factor(ADAPT_FACTORS[k])
        C = lu.solve(rhs).reshape(m0, m1)
        N = lu.solve(noise).T.reshape(n_noise, m0, m1)
        Cs[k] = C
        for c, (a, b) in enumerate(((2, 0), (1, 1), (0, 2))):
            est[k, c] = Ex[a] @ C @ Ey[b].T
            var = np.mean((Ex[a] @ N @ Ey[b].T) ** 2, axis=0)
            sd[k, c] = sigma * np.sqrt(gaussian_filter(var, 1.0 / step, mode="nearest"))
    return _blend(Cs, _ici_choice(est, sd), step)


def _design(x, knots):
    from scipy.interpolate import BSpline

    return BSpline.design_matrix(x, knots, 3).tocsr()


def _fit_scattered(pts: np.ndarray, opts: FitOptions, progress=None, *, grid: GridLayout | None = None,
                   layout: str = "scattered"):
    """Sparse penalised least squares on the points as they are (scattered clouds, grids with holes
    or with probe misfires left out: exact for the points present, where EM filling was not)."""
    import scipy.sparse as sp

    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    n = len(x)
    x0, x1, y0, y1 = x.min(), x.max(), y.min(), y.max()
    if grid is not None:  # a knot per grid line, as on a complete grid
        sx_, sy_ = _spans_for(grid.shape[0], opts), _spans_for(grid.shape[1], opts)
    else:
        # one knot span per ~1.5 mean spacings: scattered samples leave gaps a knot per sample would
        # have to bridge, and the sparse solve costs grow with the square of the coefficients
        spacing = np.sqrt((x1 - x0) * (y1 - y0) / n)
        sx_ = _spans_for(int(round((x1 - x0) / (SCATTER_SPACING * spacing))) + 1, opts)
        sy_ = _spans_for(int(round((y1 - y0) / (SCATTER_SPACING * spacing))) + 1, opts)
    ku, kv = _knots(x0, x1, sx_), _knots(y0, y1, sy_)
    Bu, Bv = _design(x, ku), _design(y, kv)
    mu_, mv_ = Bu.shape[1], Bv.shape[1]
    du = Bu.data.reshape(n, 4)
    dv = Bv.data.reshape(n, 4)
    iu = Bu.indices.reshape(n, 4)
    iv = Bv.indices.reshape(n, 4)
    data = (du[:, :, None] * dv[:, None, :]).reshape(-1)
    cols = (iu[:, :, None] * mv_ + iv[:, None, :]).reshape(-1)
    indptr = np.arange(0, 16 * n + 1, 16)
    A = sp.csr_matrix((data, cols, indptr), shape=(n, mu_ * mv_))
    G = (A.T @ A).tocsc()
    Pu, Pv = sp.csr_matrix(_diff_penalty(mu_)), sp.csr_matrix(_diff_penalty(mv_))
    Iu, Iv = sp.identity(mu_, format="csr"), sp.identity(mv_, format="csr")
    P = (sp.kron(Pu, Iv) + sp.kron(Iu, Pv)).tocsc()
    scale = G.diagonal().sum() / P.diagonal().sum()
    used = np.ones(n, bool)
    rhs = A.T @ z
    rng = np.random.default_rng(12345)
    probes = rng.choice([-1.0, 1.0], size=(mu_ * mv_, 6))
    ridge = 1e-10 * scale * sp.identity(mu_ * mv_, format="csc")

    last = {}

    def factor(mu, G_):
        from scipy.sparse.linalg import splu

        # sparse LU of the symmetric positive definite system, symmetric ordering, no pivoting:
        # 0.11 s at 70 x 70 coefficients, 4.5 s at 214 x 214 here (COLAMD with pivoting: 0.25 s
        # and 11 s; LAPACK's banded Cholesky took ~1.9 s at 101 x 101)
        key = (float(mu), id(G_))
        if key not in last:
            last.clear()
            last[key] = splu((G_ + (mu * scale) * P + ridge).tocsc(), permc_spec="MMD_AT_PLUS_A",
                             diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        return last[key]

    def solve(mu, G_, rhs_, want_trace=False):
        lu = factor(mu, G_)
        c = lu.solve(rhs_)
        tr = None
        if want_trace:
            tr = float(np.mean(np.sum(probes * lu.solve(G_ @ probes), axis=0)))
        return c, tr

    def gcv(log_mu, G_, rhs_, A_, z_):
        c, tr = solve(10.0**log_mu, G_, rhs_, True)
        rss = float(np.sum((A_ @ c - z_) ** 2))
        m = len(z_)
        return m * rss / max(m - tr, 1e-9) ** 2, c

    def search(G_, rhs_, A_, z_):
        if opts.smoothing is not None:
            return opts.smoothing, solve(opts.smoothing, G_, rhs_)[0]
        grid = np.arange(-6.0, 6.01, 2.0)
        vals = [gcv(g, G_, rhs_, A_, z_)[0] for g in grid]
        k = int(np.argmin(vals))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        phi = (np.sqrt(5) - 1) / 2
        a, b = hi - phi * (hi - lo), lo + phi * (hi - lo)
        fa, fb = gcv(a, G_, rhs_, A_, z_)[0], gcv(b, G_, rhs_, A_, z_)[0]
        for _ in range(4):
            if fa < fb:
                hi, b, fb = b, a, fa
                a = hi - phi * (hi - lo)
                fa = gcv(a, G_, rhs_, A_, z_)[0]
            else:
                lo, a, fa = a, b, fb
                b = lo + phi * (hi - lo)
                fb = gcv(b, G_, rhs_, A_, z_)[0]
        mu = 10.0 ** (0.5 * (lo + hi))
        return mu, solve(mu, G_, rhs_)[0]

    # probe misfires first, at a fixed moderate smoothing (GCV with the spikes in would follow them)
    c0, _ = solve(SCREEN_SMOOTHING if opts.smoothing is None else opts.smoothing, G, rhs)
    r = A @ c0 - z
    sig = 1.4826 * np.median(np.abs(r))
    out = _isolated_points(pts[:, :2], r, max(opts.outlier_sigma * sig, opts.outlier_floor_mm))
    Au, zu = A, z
    if out.any():
        used = ~out
        Au, zu = A[used], z[used]
        G = (Au.T @ Au).tocsc()
        rhs = Au.T @ zu
    mu, c = search(G, rhs, Au, zu)
    extra = {}
    C = c.reshape(mu_, mv_)
    if opts.smoothing is None and opts.adaptive:
        lu = factor(mu, G)
        tr = float(np.mean(np.sum(probes * lu.solve(G @ probes), axis=0)))
        sigma = float(np.sqrt(np.sum((Au @ c - zu) ** 2) / max(len(zu) - tr, 1.0)))
        C, ch = _adapt_scattered(lambda f: factor(mu * f, G), rhs, Au, ku, kv, (mu_, mv_), sigma)
        c = C.ravel()
        extra["adaptive_smoothing"] = _adapt_report(ch, (mu, mu))
    surf = _clamped_surface(ku, kv, C)
    z_fit = A @ c
    # between samples: midpoints of nearest-neighbour pairs against the data's linear mean
    from scipy.spatial import cKDTree

    sub = np.flatnonzero(used)[:: max(1, int(used.sum()) // 200_000)]
    tree = cKDTree(pts[used][:, :2])
    _, nb = tree.query(pts[sub, :2], k=2)
    j = np.flatnonzero(used)[nb[:, 1]]
    mid = 0.5 * (pts[sub, :2] + pts[j, :2])
    between = np.abs(surf.height(mid[:, 0], mid[:, 1]) - 0.5 * (z[sub] + z[j]))
    return surf, z_fit, np.flatnonzero(~used), float(between.max()), layout, (mu, mu), extra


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
            done = _fit_grid(pts, grid, opts, progress)  # None when misfires are found
        if done is None and grid is not None:
            layout = "grid" if len(pts) == grid.shape[0] * grid.shape[1] else "grid_with_holes"
            done = _fit_scattered(pts, opts, progress, grid=grid, layout=layout)
        if done is None:
            done = _fit_scattered(pts, opts, progress)
        surf, z_fit, outliers, between, layout, mus, extra = done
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
        layout=layout,
        outliers=np.asarray(outliers, dtype=np.int64),
        smoothing=(float(mus[0]), float(mus[1])),
        extra=extra,
        grid=grid,
    )
