"""The spline model shared by the grid and the scattered solvers of :mod:`freeseg_cad.fit`.

A cubic tensor-product P-spline: uniform knots (fitted unclamped, clamped exactly afterwards), a
fourth-order difference penalty on the coefficients, one axis of the separable ("sandwich")
smoother diagonalised (:class:`AxisSmoother`), and the locally adapted smoothing (Lepski's method,
:func:`ici_choice` and :func:`blend`). No OpenCascade here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .surface import BSplineSurface, basis_matrix

PENALTY_ORDER = 4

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
EM_RELAX = 1.5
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
    """

    def __init__(self, x: np.ndarray, knots: np.ndarray):
        from scipy.linalg import eigh

        B = basis_matrix(knots, 3, x)
        G = B.T @ B
        P = diff_penalty(B.shape[1])
        self.scale = float(np.trace(G) / np.trace(P))
        theta, V = eigh(G, G + self.scale * P)
        theta = np.clip(theta, 1e-300, 1.0)
        self.d = (1.0 - theta) / theta
        self.T = V / np.sqrt(theta)[None, :]  # coefficients = T diag(shrink) W^T data
        self.W = B @ self.T
        self.B = B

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


