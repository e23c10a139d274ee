"""The spline model shared by the grid and the scattered solvers of :mod:`freeseg_cad.fit`.

A cubic tensor-product P-spline: uniform knots (fitted unclamped, clamped exactly afterwards), a
fourth-order difference penalty on the coefficients, one axis of the separable ("sandwich")
smoother diagonalised (:class:`AxisSmoother`), and the locally adapted smoothing (Lepski's method,
:func:`ici_choice` and :func:`blend`). No OpenCascade here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .surface import BSplineSurface, basis_matrix

PENALTY_ORDER = 4
#: b_a(s) = CUBIC[a] @ (1, s, s^2, s^3): the four uniform cubic B-splines that are non-zero on a span
CUBIC = np.array([[1, -3, 3, -1], [4, 0, -6, 3], [1, 3, 3, -3], [0, 0, 0, 1]], float) / 6.0
#: the partial derivatives (a, b) = d^(a+b) / dx^a dy^b that curvature needs
DERIVATIVES = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))

if TYPE_CHECKING:
    from .fit import FitOptions


def knots_for(lo: float, hi: float, spans: int, degree: int = 3) -> np.ndarray:
    """Uniform *unclamped* knots whose valid range ``[t_3, t_-4]`` is ``[lo, hi]``.

    Fitting on uniform, full-support basis functions and clamping afterwards (exactly:
    :func:`_clamp`) keeps the curvature right up to the edges; a clamped basis fitted directly had
    curvature errors ~30x the interior's in the outer 3 mm of a 1 mm grid.
    """
    h = (hi - lo) / spans
    t = lo + h * np.arange(-degree, spans + degree + 1)
    t[degree], t[-degree - 1] = lo, hi
    return t


def clamp_knots(knots: np.ndarray, degree: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Clamped knots with the same interior knots, and the matrix taking coefficients on
    ``knots`` to coefficients on them (exact: both span the same space on ``[lo, hi]``)."""
    lo, hi = knots[degree], knots[-degree - 1]
    kc = np.r_[[lo] * (degree + 1), knots[degree + 1 : -degree - 1], [hi] * (degree + 1)]
    from .surface import greville

    g = greville(kc, degree)
    T = np.linalg.solve(basis_matrix(kc, degree, g), basis_matrix(knots, degree, g))
    return kc, T


def clamped_surface(ku, kv, C) -> BSplineSurface:
    kcu, Tu = clamp_knots(ku)
    kcv, Tv = clamp_knots(kv)
    return BSplineSurface.from_heights(kcu, kcv, 3, 3, Tu @ C @ Tv.T)


SCATTER_SPACING = 1.5
SCREEN_SMOOTHING = 1.0  # relative smoothing of the fit that screens for probe misfires
EM_RELAX = 1.5  # over-relaxation of the grid solver's fill of misfire nodes
ADAPT_FACTORS = 10.0 ** np.arange(-1.0, 4.01)  # candidate smoothings, relative to GCV's
ADAPT_GAMMA = 2.0  # confidence-interval half width, standard deviations (Lepski / ICI rule)
ADAPT_BLUR_SPANS = 3.0  # the chosen smoothing varies over about this many knot spans
ADAPT_EVAL_MAX = 160  # most evaluation points per axis for the choice (every k-th coefficient)
ADAPT_NOISE_SAMPLES = 16  # simulated noise clouds for the scattered solver's standard deviations


def diff_penalty(m: int, order: int = PENALTY_ORDER) -> np.ndarray:
    """Difference penalty ``D^T D`` of ``order`` on ``m`` coefficients.

    Order 4 leaves cubics unpenalised. With order 3 (quadratics free) the smoothing biased the
    second derivative across the cloud's edge by up to 3e-3 /mm on ``peaks`` (a one-sided window
    extrapolates the curvature there, so its bias is of first order in the window); a heavier
    penalty weight at the border (tried: 31x) traded that bias for variance at best. The local
    adaptation (:func:`fit_grid._adapt_grid`) now sets the smoothing at the edges as elsewhere. With
    ``m <= order`` coefficients (a single knot span: 4) the order drops to ``m - 1``.
    """
    D = np.diff(np.eye(m), n=min(order, m - 1), axis=0)
    return D.T @ D


def spans_for(n_samples: int, opts: FitOptions) -> int:
    return int(max(1, min(opts.max_spans, round((n_samples - 1) * opts.knots_per_sample) - 3)))


class AxisSmoother:
    """One axis of the sandwich smoother, diagonalised: ``S(μ) = W diag(1/(1+μd)) W^T``.

    Uses the generalised eigenproblem ``G v = θ (G + sP) v`` (θ in [0, 1], the penalty's null
    space at θ = 1 exactly to rounding); the textbook Cholesky form ``R^-1 P R^-T`` lost the null
    space (cond(G) ~ 2e11 with the outer, barely supported basis functions) and biased quadratics.

    Parameters
    ----------
    G : (m, m) float
        The axis' Gram matrix: ``B^T B`` of the grid lines (:meth:`at`), or the reference Gram of the
        scattered solver (the basis' integral products times the sample density).
    B : (n, m) float, optional
        The basis at the grid lines; gives ``W = B T`` (the data-space transform of the grid solver).

    Attributes
    ----------
    scale : float
        ``tr G / tr P``: the relative smoothing μ means the penalty weight ``λ = μ · scale``.
    d : (m,) float
        Eigenvalues of ``scale · P`` relative to ``G``.
    T : (m, m) float
        Coefficients from the diagonalised data: ``T^T G T = I``, ``T^T (scale P) T = diag(d)``.
    """

    def __init__(self, G: np.ndarray, *, B: np.ndarray | None = None):
        from scipy.linalg import eigh

        P = diff_penalty(G.shape[0])
        self.G, self.P = G, P
        self.scale = float(np.trace(G) / np.trace(P))
        theta, V = eigh(G, G + self.scale * P)
        theta = np.clip(theta, 1e-300, 1.0)
        self.d = (1.0 - theta) / theta
        self.T = V / np.sqrt(theta)[None, :]  # coefficients = T diag(shrink) W^T data
        self.B = B
        self.W = None if B is None else B @ self.T

    @classmethod
    def at(cls, x: np.ndarray, knots: np.ndarray) -> AxisSmoother:
        """The axis smoother of samples at ``x`` (a grid's lines)."""
        B = basis_matrix(knots, 3, x)
        return cls(B.T @ B, B=B)

    def shrink(self, mu: float) -> np.ndarray:
        return 1.0 / (1.0 + mu * self.d)


def ici_choice(est: np.ndarray, sd: np.ndarray) -> np.ndarray:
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


def blend(Cs: list[np.ndarray], choice: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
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


def adapt_report(ch: np.ndarray, mus) -> dict:
    """The manifest's summary of the adapted smoothing: relative weights (as ``smoothing``) at the
    5th, 50th and 95th percentile of the coefficients."""
    q = np.percentile(ch, [5, 50, 95])
    e = np.interp(q, np.arange(len(ADAPT_FACTORS)), np.log10(ADAPT_FACTORS))
    return {"percentiles": [5, 50, 95], "smoothing": [[float(m * 10.0**x) for x in e] for m in mus]}


def coef_centres(knots: np.ndarray, m: int, step: int) -> np.ndarray:
    """Centres of the ``m`` uniform cubic basis functions (knot ``j + 2``), clipped to the domain."""
    return np.clip(knots[2 : 2 + m], knots[3], knots[-4])[::step]


# -- uniform knot grids ---------------------------------------------------------------------------
@dataclass(frozen=True)
class KnotGrid:
    """Uniform knot spans over a box: ``spans[k]`` spans of width ``h[k]`` from ``lo[k]`` (mm).

    The basis is the uniform, unclamped cubic one of :func:`~freeseg_cad.fit_spline.knots_for`:
    ``spans + 3`` coefficients per axis; coefficient ``i + a`` (a = 0..3) is non-zero on span ``i``.
    """

    lo: tuple[float, float]
    hi: tuple[float, float]
    spans: tuple[int, int]

    @property
    def h(self) -> tuple[float, float]:
        return tuple((b - a) / s for a, b, s in zip(self.lo, self.hi, self.spans, strict=True))

    @property
    def shape(self) -> tuple[int, int]:
        """The coefficient grid."""
        return self.spans[0] + 3, self.spans[1] + 3

    def knots(self, axis: int) -> np.ndarray:
        return knots_for(self.lo[axis], self.hi[axis], self.spans[axis])

    def locate(self, c: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
        """Span index (n,) int and local coordinate in [0, 1] (n,) of coordinates ``c`` mm."""
        u = (np.asarray(c, float) - self.lo[axis]) / self.h[axis]
        i = np.clip(np.floor(u).astype(np.int64), 0, self.spans[axis] - 1)
        return i, u - i

    def counts(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Points per knot cell, (spans_x, spans_y) int."""
        i, _ = self.locate(x, 0)
        j, _ = self.locate(y, 1)
        return np.bincount(i * self.spans[1] + j, minlength=self.spans[0] * self.spans[1]).reshape(self.spans)


def local_basis(s: np.ndarray, nderiv: int = 0, h: float = 1.0) -> np.ndarray:
    """The four non-zero cubic B-splines (or a derivative, per mm with span ``h``) at local
    coordinates ``s``: (4, n)."""
    powers = np.stack([np.ones_like(s), s, s * s, s * s * s])
    C = CUBIC
    for _ in range(nderiv):
        C = C[:, 1:] * np.arange(1, C.shape[1])[None, :]
        powers = powers[:-1]
    return (C @ powers) / h**nderiv


def evaluate(grid: KnotGrid, C: np.ndarray, x: np.ndarray, y: np.ndarray, *, du: int = 0, dv: int = 0):
    """The spline of coefficients ``C`` (m0, m1) (or a partial derivative) at points (n,), mm."""
    return derivatives(grid, C, x, y, which=((du, dv),))[(du, dv)]


def derivatives(
    grid: KnotGrid, C: np.ndarray, x: np.ndarray, y: np.ndarray, *, which=DERIVATIVES, chunk: int = 250_000
) -> dict:
    """Partial derivatives ``{(a, b): d^(a+b) f / dx^a dy^b}`` (n,) each of the spline of coefficients
    ``C`` (m0, m1) on ``grid`` at points (n,) mm: 16 coefficients a point, in chunks of ``chunk``."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    out = {w: np.empty(len(x)) for w in which}
    nu, nv = max(w[0] for w in which), max(w[1] for w in which)
    for lo in range(0, len(x), chunk):
        sl = slice(lo, lo + chunk)
        i, s = grid.locate(x[sl], 0)
        j, t = grid.locate(y[sl], 1)
        bs = [local_basis(s, d, grid.h[0]) for d in range(nu + 1)]
        bt = [local_basis(t, d, grid.h[1]) for d in range(nv + 1)]
        acc = {w: np.zeros(len(s)) for w in which}
        for a in range(4):
            for c in range(4):
                g = C[i + a, j + c]
                for w in which:
                    acc[w] += bs[w[0]][a] * bt[w[1]][c] * g
        for w in which:
            out[w][sl] = acc[w]
    return out


@dataclass(frozen=True)
class UniformSpline:
    """A fitted spline on its uniform (unclamped) knots: fast exact evaluation at many points.

    Attributes
    ----------
    grid : KnotGrid
    coefficients : (m0, m1) float
        Height coefficients, mm (the same surface as the clamped :class:`BSplineSurface` on the domain).
    """

    grid: KnotGrid
    coefficients: np.ndarray

    def derivatives(self, x: np.ndarray, y: np.ndarray, which=DERIVATIVES) -> dict:
        return derivatives(self.grid, self.coefficients, x, y, which=which)


@dataclass(frozen=True)
class Solved:
    """What a solver hands back to :func:`freeseg_cad.fit.fit_surface`."""

    surface: BSplineSurface
    spline: UniformSpline
    z_fit: np.ndarray
    outliers: np.ndarray
    between_mm: float
    layout: str
    smoothing: tuple[float, float]
    extra: dict = field(default_factory=dict)
