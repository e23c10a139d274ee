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

GCV_REFILLS = 5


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


def fit_grid(pts: np.ndarray, grid: GridLayout, opts: FitOptions, progress=None) -> Solved:
    """The sandwich smoother on a complete grid: GCV over a 2D grid of (μx, μy), then the local
    adaptation.

    Probe misfires (found at a fixed moderate smoothing) are left out: their nodes are filled from the
    fit and the fit repeated at the same smoothing until stable (EM, which converges to the penalised
    fit of the other nodes); GCV chooses the smoothing on a converged fill, and again on the fill at
    its choice, until the choice repeats (at most ``GCV_REFILLS`` times). (GCV re-evaluated inside the
    EM loop, on fills not yet converged, chose ever lighter smoothing: three misfires on a 101 x 101
    grid gave a surface with absurd poles.)
    """
    nx, ny = grid.shape
    ku = knots_for(grid.x[0], grid.x[-1], spans_for(nx, opts))
    kv = knots_for(grid.y[0], grid.y[-1], spans_for(ny, opts))
    ax, ay = AxisSmoother.at(grid.x, ku), AxisSmoother.at(grid.y, kv)
    Z = np.full((nx, ny), np.nan)
    Z[grid.ix, grid.iy] = pts[:, 2]
    zr = max(float(np.ptp(pts[:, 2])), 1e-3)

    def smooth(Zw, mus):
        Zh = ax.W.T @ Zw @ ay.W
        with np.errstate(over="ignore", invalid="ignore"):
            C = ax.T @ (ax.shrink(mus[0])[:, None] * Zh * ay.shrink(mus[1])[None, :]) @ ay.T.T
        return C, ax.B @ C @ ay.B.T

    def converge(Zw, used, mus, max_iter=400):
        """The fit at ``mus``; where nodes are left out, filled with the fit and refitted (EM,
        over-relaxed by ``EM_RELAX``) until stable."""
        prev = None
        for it in range(max_iter):
            C, F = smooth(Zw, mus)
            if used.all():
                return C, F
            change = np.inf if prev is None else float(np.abs(F - prev).max())
            prev = F
            Zw = np.where(used, Z, Zw + EM_RELAX * (F - Zw)) if it >= 3 else np.where(used, Z, F)
            if change < 1e-8 * zr and it >= 3:
                return C, F
        return C, F

    # probe misfires first, at a fixed moderate smoothing: GCV with the spikes in would follow them
    screen = SCREEN_SMOOTHING if opts.smoothing is None else opts.smoothing
    F0 = smooth(Z, (screen, screen))[1]
    r = Z - F0
    thr = max(opts.outlier_sigma * 1.4826 * np.median(np.abs(r)), opts.outlier_floor_mm)
    out = _isolated_spikes(r, thr)
    used = ~out
    Zw = np.where(used, Z, F0)
    mus = (opts.smoothing, opts.smoothing)
    for _ in range(GCV_REFILLS if opts.smoothing is None else 0):  # GCV on the converged fill, again
        mx, my = _gcv_grid(Zw, ax.W.T @ Zw @ ay.W, ax, ay, int(used.sum()))
        new = (mx * opts.smoothing_boost, my * opts.smoothing_boost)
        if new == mus:
            break
        mus = new
        if used.all():
            break
        Zw = np.where(used, Z, converge(Zw, used, mus)[1])
    C, F = converge(Zw, used, mus)
    back = out & (np.abs(Z - F) <= thr)  # a suspect the final surface explains is a point, not a misfire
    if back.any():
        used |= back
        C, F = converge(np.where(used, Z, F), used, mus)
    extra = {}
    if opts.smoothing is None and opts.adaptive:
        Zw = np.where(used, Z, F)
        tr = float(ax.shrink(mus[0]).sum() * ay.shrink(mus[1]).sum())
        sigma = float(np.sqrt(np.sum((Z - F)[used] ** 2) / max(int(used.sum()) - tr, 1.0)))
        C, ch = _adapt_grid(ax.W.T @ Zw @ ay.W, ax, ay, ku, kv, mus, sigma)
        F = ax.B @ C @ ay.B.T
        extra["adaptive_smoothing"] = adapt_report(ch, mus)
    lookup = np.full((nx, ny), -1, dtype=np.int64)
    lookup[grid.ix, grid.iy] = np.arange(len(pts))
    outliers = np.sort(lookup[~used])
    # between samples: cell centres against the bilinear mean of the four corners used
    cx = 0.5 * (grid.x[:-1] + grid.x[1:])
    cy = 0.5 * (grid.y[:-1] + grid.y[1:])
    Fc = basis_matrix(ku, 3, cx) @ C @ basis_matrix(kv, 3, cy).T
    Zc = np.where(used, Z, np.nan)
    corners = np.stack([Zc[:-1, :-1], Zc[1:, :-1], Zc[:-1, 1:], Zc[1:, 1:]])
    ok = np.isfinite(corners).all(axis=0)
    between = np.abs(Fc - corners.mean(axis=0))[ok]
    kg = KnotGrid((grid.x[0], grid.y[0]), (grid.x[-1], grid.y[-1]), (len(ku) - 7, len(kv) - 7))
    return Solved(
        clamped_surface(ku, kv, C),
        UniformSpline(kg, C),
        F[grid.ix, grid.iy],
        outliers,
        float(between.max()) if between.size else 0.0,
        "grid",
        mus,
        extra,
    )


def _isolated_spikes(r: np.ndarray, thr: float) -> np.ndarray:
    """Probe misfires on a grid: residuals over ``thr`` and over 3x the median of the neighbours.

    A misfire is one point (its neighbours' residuals are what the pull of the spike leaves); an
    unresolved sharp feature (a pit narrower than the pitch) leaves a patch of large residuals,
    which is the surface, not an outlier. The neighbours are the nodes that exist (5 at an edge, 3 at
    a corner): padding the grid by repeating its edge put the spike among its own neighbours, and a
    misfire on the edge went unfound (then GCV followed it: a surface with absurd poles).
    """
    a = np.abs(r)
    nx, ny = a.shape
    pad = np.pad(a, 1, constant_values=np.nan)
    out = np.zeros(a.shape, bool)
    ci, cj = np.nonzero(a > thr)
    if ci.size:
        offsets = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
        neigh = np.stack([pad[1 + di + ci, 1 + dj + cj] for di, dj in offsets])
        ac = a[ci, cj]  # the spike, not its pull:
        out[ci, cj] = (ac > 3.0 * np.nanmedian(neigh, axis=0)) & (ac >= np.nanmax(neigh, axis=0))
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
