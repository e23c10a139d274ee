"""The grid solver of :mod:`freeseg_cad.fit`: the separable sandwich smoother on a complete grid."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .fit_spline import (
    ADAPT_EVAL_MAX,
    ADAPT_FACTORS,
    EM_RELAX,
    SCREEN_SMOOTHING,
    AxisSmoother,
    KnotGrid,
    Solved,
    UniformSpline,
    adapt_report,
    blend,
    clamped_surface,
    coef_centres,
    ici_choice,
    knots_for,
    spans_for,
)
from .surface import basis_matrix

if TYPE_CHECKING:
    from .fit import FitOptions, GridLayout


def _adapt_grid(Zh, ax, ay, ku, kv, mus, sigma):
    """Locally adapted coefficients on a grid: :func:`_ici_choice` over the sandwich fits at
    ``ADAPT_FACTORS`` times the GCV smoothing, second derivatives and their exact standard
    deviations (separable: the columns of ``W`` are orthonormal) at the coefficient centres."""
    m0, m1 = len(ax.d), len(ay.d)
    step = max(1, -(-max(m0, m1) // ADAPT_EVAL_MAX))
    Ax = [basis_matrix(ku, 3, coef_centres(ku, m0, step), d) @ ax.T for d in range(3)]
    Ay = [basis_matrix(kv, 3, coef_centres(kv, m1, step), d) @ ay.T for d in range(3)]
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
    return blend(Cs, ici_choice(est, sd), step)



def fit_grid(pts: np.ndarray, grid: GridLayout, opts: FitOptions, progress=None):
    nx, ny = grid.shape
    ku = knots_for(grid.x[0], grid.x[-1], spans_for(nx, opts))
    kv = knots_for(grid.y[0], grid.y[-1], spans_for(ny, opts))
    ax, ay = AxisSmoother.at(grid.x, ku), AxisSmoother.at(grid.y, kv)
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
        extra["adaptive_smoothing"] = adapt_report(ch, (mu_x, mu_y))
    outliers = np.zeros(0, dtype=np.int64)
    node_out = have & ~used
    if node_out.any():
        lookup = np.full((nx, ny), -1, dtype=np.int64)
        lookup[grid.ix, grid.iy] = np.arange(len(pts))
        outliers = np.sort(lookup[node_out])
    surf = clamped_surface(ku, kv, C)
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
    kg = KnotGrid((grid.x[0], grid.y[0]), (grid.x[-1], grid.y[-1]), (len(ku) - 7, len(kv) - 7))
    spline = UniformSpline(kg, C)
    return Solved(surf, spline, z_fit, outliers, float(between.max()) if between.size else 0.0, layout,
                  (mu_x, mu_y), extra)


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


