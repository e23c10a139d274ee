"""The grid solver of :mod:`freeseg_cad.fit`: the separable sandwich smoother on a complete grid."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .fit_spline import (
    ADAPT_EVAL_MAX,
    ADAPT_FACTORS,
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



def fit_grid(pts: np.ndarray, grid: GridLayout, opts: FitOptions, progress=None) -> Solved | None:
    """The sandwich smoother on a complete grid: GCV over a 2D grid of (μx, μy), then the local
    adaptation.

    Returns None when the screening finds probe misfires: :func:`fit_surface` then fits the other
    points with the scattered solver on the same knots, which is exact for the points present. (Filling
    the misfires' nodes from the fit and refitting, EM, was not: GCV on the filled grid counted the
    filled nodes as samples the fit explained perfectly and chose ever lighter smoothing, until a
    complete grid with three misfires gave a surface with absurd poles.)
    """
    nx, ny = grid.shape
    ku = knots_for(grid.x[0], grid.x[-1], spans_for(nx, opts))
    kv = knots_for(grid.y[0], grid.y[-1], spans_for(ny, opts))
    ax, ay = AxisSmoother.at(grid.x, ku), AxisSmoother.at(grid.y, kv)
    Z = np.full((nx, ny), np.nan)
    Z[grid.ix, grid.iy] = pts[:, 2]
    Zh = ax.W.T @ Z @ ay.W

    def smooth(mus):
        with np.errstate(over="ignore", invalid="ignore"):
            C = ax.T @ (ax.shrink(mus[0])[:, None] * Zh * ay.shrink(mus[1])[None, :]) @ ay.T.T
        return C, ax.B @ C @ ay.B.T

    # probe misfires first, at a fixed moderate smoothing: GCV with the spikes in would follow them
    screen = SCREEN_SMOOTHING if opts.smoothing is None else opts.smoothing
    r = Z - smooth((screen, screen))[1]
    sig = 1.4826 * np.median(np.abs(r))
    if _isolated_spikes(r, max(opts.outlier_sigma * sig, opts.outlier_floor_mm)).any():
        return None
    if opts.smoothing is None:
        mx, my = _gcv_grid(Z, Zh, ax, ay, Z.size)
        mus = (mx * opts.smoothing_boost, my * opts.smoothing_boost)
    else:
        mus = (opts.smoothing, opts.smoothing)
    C, F = smooth(mus)
    extra = {}
    if opts.smoothing is None and opts.adaptive:
        tr = float(ax.shrink(mus[0]).sum() * ay.shrink(mus[1]).sum())
        sigma = float(np.sqrt(np.sum((Z - F) ** 2) / max(Z.size - tr, 1.0)))
        C, ch = _adapt_grid(Zh, ax, ay, ku, kv, mus, sigma)
        F = ax.B @ C @ ay.B.T
        extra["adaptive_smoothing"] = adapt_report(ch, mus)
    # between samples: cell centres against the bilinear mean of the four corners
    cx = 0.5 * (grid.x[:-1] + grid.x[1:])
    cy = 0.5 * (grid.y[:-1] + grid.y[1:])
    Fc = basis_matrix(ku, 3, cx) @ C @ basis_matrix(kv, 3, cy).T
    between = float(np.abs(Fc - 0.25 * (Z[:-1, :-1] + Z[1:, :-1] + Z[:-1, 1:] + Z[1:, 1:])).max())
    kg = KnotGrid((grid.x[0], grid.y[0]), (grid.x[-1], grid.y[-1]), (len(ku) - 7, len(kv) - 7))
    return Solved(clamped_surface(ku, kv, C), UniformSpline(kg, C), F[grid.ix, grid.iy],
                  np.zeros(0, dtype=np.int64), between, "grid", mus, extra)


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


