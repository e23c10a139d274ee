"""The scattered solver of :mod:`freeseg_cad.fit`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .fit_spline import (
    ADAPT_EVAL_MAX,
    ADAPT_FACTORS,
    ADAPT_NOISE_SAMPLES,
    SCATTER_SPACING,
    SCREEN_SMOOTHING,
    adapt_report,
    blend,
    clamped_surface,
    coef_centres,
    diff_penalty,
    ici_choice,
    knots_for,
    spans_for,
)
from .surface import basis_matrix

if TYPE_CHECKING:
    from .fit import FitOptions, GridLayout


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



def _adapt_scattered(factor, rhs, A, ku, kv, shape, sigma, n_noise: int = ADAPT_NOISE_SAMPLES):
    """:func:`fit_grid._adapt_grid` for the sparse solver: the candidates are sparse LU solves, and the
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
    Ex = [basis_matrix(ku, 3, coef_centres(ku, m0, step), d) for d in range(3)]
    Ey = [basis_matrix(kv, 3, coef_centres(kv, m1, step), d) for d in range(3)]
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
    return blend(Cs, ici_choice(est, sd), step)


def _design(x, knots):
    from scipy.interpolate import BSpline

    return BSpline.design_matrix(x, knots, 3).tocsr()


def fit_scattered(pts: np.ndarray, opts: FitOptions, progress=None, *, grid: GridLayout | None = None,
                   layout: str = "scattered"):
    """Sparse penalised least squares on the points as they are (scattered clouds, grids with holes
    or with probe misfires left out: exact for the points present, where EM filling was not)."""
    import scipy.sparse as sp

    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    n = len(x)
    x0, x1, y0, y1 = x.min(), x.max(), y.min(), y.max()
    if grid is not None:  # a knot per grid line, as on a complete grid
        sx_, sy_ = spans_for(grid.shape[0], opts), spans_for(grid.shape[1], opts)
    else:
        # one knot span per ~1.5 mean spacings: scattered samples leave gaps a knot per sample would
        # have to bridge, and the sparse solve costs grow with the square of the coefficients
        spacing = np.sqrt((x1 - x0) * (y1 - y0) / n)
        sx_ = spans_for(int(round((x1 - x0) / (SCATTER_SPACING * spacing))) + 1, opts)
        sy_ = spans_for(int(round((y1 - y0) / (SCATTER_SPACING * spacing))) + 1, opts)
    ku, kv = knots_for(x0, x1, sx_), knots_for(y0, y1, sy_)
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
    Pu, Pv = sp.csr_matrix(diff_penalty(mu_)), sp.csr_matrix(diff_penalty(mv_))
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
        extra["adaptive_smoothing"] = adapt_report(ch, (mu, mu))
    surf = clamped_surface(ku, kv, C)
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


