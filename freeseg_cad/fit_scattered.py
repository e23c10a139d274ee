"""The scattered solver of :mod:`freeseg_cad.fit`: the P-spline of the grid solver for points anywhere.

The points enter through the exact normal equations on the knot grid (:mod:`freeseg_cad.fit_normal`):
49 + 16 moments per knot cell, one pass over the points. Everything after that costs as much for 1e6
points as for 1e4: the penalised systems are solved by preconditioned conjugate gradients (a few tens
of iterations, several smoothings at once), GCV takes its residuals from those solves and its trace
from the separable-density model of the preconditioner (each axis' own sample density over the
measured part: exact for complete grids and line scans, within a few per cent of a stochastic estimate
on rings and random samples), and the standard deviations of the locally adapted smoothing come
from that model too, scaled by the local sample density.

Knots: one span per ~1.5 sample spacings where the part is measured (the measured area, not the box,
sets the spacing), coarser across a line scan whose lines are farther apart than that, so that every
knot cell inside the part holds samples.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .fit_normal import (
    NormalEquations,
    PenalisedSolver,
    RestrictedPenalty,
    marginal_gram,
    normal_equations,
    supported,
)
from .fit_spline import (
    ADAPT_EVAL_MAX,
    ADAPT_FACTORS,
    PENALTY_ORDER,
    SCATTER_SPACING,
    SCREEN_SMOOTHING,
    AxisSmoother,
    KnotGrid,
    Solved,
    UniformSpline,
    adapt_report,
    blend,
    clamped_surface,
    coef_centres,
    evaluate,
    ici_choice,
    spans_for,
)
from .surface import basis_matrix

if TYPE_CHECKING:
    from .fit import FitOptions, GridLayout

GCV_LOG_RANGE = (-3.0, 6.0)  # decades of the relative smoothing scanned by GCV
SCAN_TOL = 1e-6  # relative residual of the GCV scan's solves (the RSS error is of its square)
ADAPT_TOL = 1e-8  # ... of the locally adapted candidates (curvature errors ~1e-7 /mm)
FIT_TOL = 1e-10  # relative residual of the fits kept
MIN_SPAN_POINTS = 0.5  # floor of the mean count in the empty-cell share of random sampling
KNOT_GROWTH = 1.25  # the spans across rows of empty knot cells grow by this factor, and again
EMPTY_SHARE = 0.01  # empty cells inside the part allowed beyond random sampling's (the outline's edge)


# -- knots ---------------------------------------------------------------------------------------
def _measured_cells(counts: np.ndarray) -> np.ndarray:
    """The knot cells inside the measured part: the occupied cells with the gaps between samples
    closed (a morphological closing whose erosion does not eat into the box's border)."""
    from scipy.ndimage import binary_dilation, binary_erosion

    occ = counts > 0
    box = np.ones((3, 3), bool)
    return binary_erosion(binary_dilation(occ, box), box, border_value=1) | occ


def choose_knots(x: np.ndarray, y: np.ndarray, opts: FitOptions) -> KnotGrid:
    """Knot spans for scattered points (n,) mm: spans of ``SCATTER_SPACING`` sample spacings over
    the measured area, per axis coarser where rows (or columns) of knot cells inside the part hold no
    sample: a line scan's lines farther apart than the spacing along them.

    The sample spacing is ``sqrt(area / n)`` with the measured area (occupied cells, gaps closed) at
    the current spans, iterated: a round part in its square box has 21 % fewer points per box area
    than per part area.
    """
    lo, hi = (float(x.min()), float(y.min())), (float(x.max()), float(y.max()))
    ext = np.maximum(np.subtract(hi, lo), 1e-12)
    n = len(x)

    def grid_for(h):
        spans = (spans_for(int(round(e / hk)) + 1, opts) for e, hk in zip(ext, h, strict=True))
        return KnotGrid(lo, hi, tuple(spans))

    h = np.full(2, SCATTER_SPACING * np.sqrt(ext[0] * ext[1] / n))
    for _ in range(3):  # the measured area at the current spacing
        g = grid_for(h)
        inside = _measured_cells(g.counts(x, y))
        area = inside.sum() * g.h[0] * g.h[1]
        h = np.full(2, SCATTER_SPACING * np.sqrt(area / n))
    for _ in range(12):  # rows of empty cells inside the part: the spans across them grow
        g = grid_for(h)
        counts = g.counts(x, y)
        inside = _measured_cells(counts)
        empty = inside & (counts == 0)
        if empty.sum() <= max(2 * _poisson_empty(counts[inside]), EMPTY_SHARE) * inside.sum():
            break
        along_x = (empty[1:, :] & empty[:-1, :]).sum()  # empty neighbours along x: an empty row
        along_y = (empty[:, 1:] & empty[:, :-1]).sum()
        if along_x > 2 * along_y:
            h[1] *= KNOT_GROWTH
        elif along_y > 2 * along_x:
            h[0] *= KNOT_GROWTH
        else:
            h *= KNOT_GROWTH**0.5
    return grid_for(h)


def _poisson_empty(counts: np.ndarray) -> float:
    """The fraction of cells uniform random sampling leaves empty at these cells' mean count."""
    return float(np.exp(-max(float(np.mean(counts)), MIN_SPAN_POINTS))) if counts.size else 0.0


# -- the model -----------------------------------------------------------------------------------
def _reference_grams(grid: KnotGrid, x, y, inside: np.ndarray, per_cell: float):
    """The axis Grams of the separable-density model: each axis' samples, each weighted by one over
    the measured cells of its column (row), so a round part's chords count alike while a line scan's
    rows stay rows; scaled so that their Kronecker product is ``B^T B`` for samples of the part's
    mean density (``per_cell`` samples a knot cell). They enter the penalty (as the grid's axis Grams
    do on a grid) and the preconditioner."""
    i, _ = grid.locate(x, 0)
    j, _ = grid.locate(y, 1)
    cols, rows = np.maximum(inside.sum(axis=1), 1), np.maximum(inside.sum(axis=0), 1)
    gx = marginal_gram(grid, x, 0, 1.0 / cols[i])
    gy = marginal_gram(grid, y, 1, 1.0 / rows[j])
    scale = 1.0 / np.sqrt(max(per_cell, 1e-300))
    return gx * scale, gy * scale


@dataclass
class _Model:
    """The normal equations of the points used, the penalty, the solver and the separable-density
    model (axis smoothers) that gives GCV's trace and the standard deviations."""

    eqs: NormalEquations
    ax: AxisSmoother
    ay: AxisSmoother
    solver: PenalisedSolver
    inside: np.ndarray  # (sx, sy) bool: knot cells of the measured part
    density: np.ndarray  # (m0, m1): sample density near each coefficient relative to the mean

    @classmethod
    def build(cls, grid: KnotGrid, x, y, z) -> _Model:
        from scipy.ndimage import binary_dilation, gaussian_filter

        eqs = normal_equations(grid, x, y, z)
        inside = _measured_cells(eqs.counts)
        cell = grid.h[0] * grid.h[1]
        rho = len(x) / max(inside.sum() * cell, cell)  # points per mm² where the part is measured
        gx, gy = _reference_grams(grid, x, y, inside, rho * cell)
        ax, ay = AxisSmoother(gx), AxisSmoother(gy)
        active = supported(inside)
        if not active.all():  # the penalty reaches past the samples' last coefficients, as inside a box
            active = binary_dilation(active, iterations=PENALTY_ORDER)
        solver = PenalisedSolver(eqs, RestrictedPenalty(gx, gy, active), (ax.scale, ay.scale))
        dens = np.pad(eqs.counts / (rho * cell), ((2, 1), (2, 1)), mode="edge")
        dens = gaussian_filter(dens, 1.5, mode="nearest")  # about a basis function's support
        return cls(eqs, ax, ay, solver, inside, dens)

    def solve(self, mus, *, x0=None, tol: float | None = None) -> np.ndarray:
        R = np.broadcast_to(self.eqs.rhs, (len(mus),) + self.eqs.rhs.shape)
        tol = FIT_TOL if tol is None else tol
        return self.solver.solve(list(mus), np.ascontiguousarray(R), x0=x0, tol=tol)

    def rss(self, C: np.ndarray) -> np.ndarray:
        """``|z - B c|²`` (k,) of coefficient arrays (k, m0, m1) from the normal equations."""
        k = C.shape[0]
        flat = C.reshape(k, -1)
        GC = (self.solver.gram @ flat.T).T
        rss = self.eqs.zz - 2 * flat @ self.eqs.rhs.ravel() + np.einsum("ki,ki->k", flat, GC)
        return np.maximum(rss, 0.0)

    def trace(self, mu: tuple[float, float]) -> float:
        """Effective degrees of freedom at ``mu``: those of the separable-density model over the
        measured fraction of the box."""
        return float(self.inside.mean() * self.ax.shrink(mu[0]).sum() * self.ay.shrink(mu[1]).sum())


def _gcv(model: _Model) -> tuple[float, dict]:
    """The relative smoothing minimising GCV ``n RSS / (n - tr)²`` over decades of μ in
    ``GCV_LOG_RANGE``: 1e4 to 1e2 and the misfire screen's weight first, then lighter ones
    (warm-started) only until GCV has risen for two decades past its minimum, heavier ones only while
    the minimum is the heaviest yet, and the decades either side of the minimum; then a parabola
    through those three in log μ."""
    n = model.eqs.n
    lo, hi = GCV_LOG_RANGE
    logs, gcv, sols = [], [], []

    def run(batch):
        batch = [v for v in batch if lo <= v <= hi and v not in logs]
        if not batch:
            return
        mus = [(10.0**v, 10.0**v) for v in batch]
        near = None if not sols else sols[int(np.argmin(np.abs(np.array(logs) - batch[0])))]
        x0 = None if near is None else np.broadcast_to(near, (len(batch),) + near.shape)
        Cs = model.solve(mus, x0=x0, tol=SCAN_TOL)
        for v, C, r, mu in zip(batch, Cs, model.rss(Cs), mus, strict=True):
            logs.append(float(v))
            gcv.append(n * r / max(n - model.trace(mu), 1.0) ** 2)
            sols.append(C)

    run([4.0, 3.0, 2.0, float(np.log10(SCREEN_SMOOTHING))])  # the last is the misfire screen's fit
    while logs[int(np.argmin(gcv))] == max(logs) and max(logs) < hi:  # smoother still
        run([max(logs) + 1.0, max(logs) + 2.0])
    while logs[int(np.argmin(gcv))] - min(logs) < 2.0 and min(logs) > lo:  # lighter, until GCV rises
        run([min(logs) - 1.0, min(logs) - 2.0])
    best = logs[int(np.argmin(gcv))]
    run([best - 1.0, best + 1.0])  # the neighbours of the minimum (the screen's weight may sit apart)
    order = np.argsort(logs)
    logs_a, gcv_a = np.array(logs)[order], np.array(gcv)[order]
    k = int(np.argmin(gcv_a))
    best = logs_a[k]
    if 0 < k < len(logs_a) - 1:
        a, b, c = np.log(np.maximum(gcv_a[k - 1 : k + 2], 1e-300))  # decades apart, ascending
        den = a - 2 * b + c
        if den > 0:
            best = logs_a[k] + 0.5 * (a - c) / den
    scan = {"log_mu": logs_a, "gcv": gcv_a, "solutions": np.stack(sols)[order]}
    return float(10.0**best), scan


def _sd_model(model: _Model, mus: list, Ex: list, Ey: list, sigma: float, step: int) -> np.ndarray:
    """Standard deviations (k, 3, ex, ey) of fxx, fxy, fyy at the evaluation points for each μ:
    exact for the separable-density model (as on a grid), times ``1 / sqrt(local density)``."""
    dens = model.density[::step, ::step][: Ex[0].shape[0], : Ey[0].shape[0]]
    scale = sigma / np.sqrt(np.maximum(dens, 1e-6))
    EX = [(E @ model.ax.T) ** 2 for E in Ex]
    EY = [(E @ model.ay.T) ** 2 for E in Ey]
    out = np.empty((len(mus), 3, EX[0].shape[0], EY[0].shape[0]))
    for k, (mx, my) in enumerate(mus):
        sx2, sy2 = model.ax.shrink(mx) ** 2, model.ay.shrink(my) ** 2
        for c, (a, b) in enumerate(((2, 0), (1, 1), (0, 2))):
            out[k, c] = scale * np.sqrt(np.outer(EX[a] @ sx2, EY[b] @ sy2))
    return out


def _adapt(model: _Model, mu: float, x0: np.ndarray | None):
    """Locally adapted coefficients (:func:`~freeseg_cad.fit_spline.ici_choice` over the candidate
    smoothings ``mu`` times ``ADAPT_FACTORS``; ``mu`` one of GCV's decades, so that the candidates
    below the top share the scan's factorisations and start from its solutions): the candidates in
    one batch of solves, their second derivatives at every
    ``step``-th coefficient centre, the noise from the GCV candidate's residuals; where no sample is
    near (outside the part) every candidate passes."""
    grid = model.eqs.grid
    m0, m1 = grid.shape
    step = max(1, -(-max(m0, m1) // ADAPT_EVAL_MAX))
    ku, kv = grid.knots(0), grid.knots(1)
    Ex = [basis_matrix(ku, 3, coef_centres(ku, m0, step), d) for d in range(3)]
    Ey = [basis_matrix(kv, 3, coef_centres(kv, m1, step), d) for d in range(3)]
    # past the heaviest smoothing GCV looked at, the fits hardly change (the penalty's null space
    # is reached): candidates there are that one
    top = 10.0 ** GCV_LOG_RANGE[1]
    mus = [(min(mu * f, top), min(mu * f, top)) for f in ADAPT_FACTORS]
    uniq = sorted(set(mus))
    Cu = model.solve(uniq, x0=None if x0 is None else x0[[mus.index(m) for m in uniq]], tol=ADAPT_TOL)
    Cs = np.stack([Cu[uniq.index(m)] for m in mus])
    k1 = int(np.argmin(np.abs(np.log(ADAPT_FACTORS))))  # the GCV smoothing itself
    sigma = float(np.sqrt(model.rss(Cs[k1 : k1 + 1])[0] / max(model.eqs.n - model.trace(mus[k1]), 1.0)))
    est = np.stack([np.stack([Ex[a] @ C @ Ey[b].T for a, b in ((2, 0), (1, 1), (0, 2))]) for C in Cs])
    sd = _sd_model(model, mus, Ex, Ey, sigma, step)
    far = ~model.solver.pen.active[::step, ::step][: est.shape[2], : est.shape[3]]
    sd[:, :, far] = np.inf
    return blend(list(Cs), ici_choice(est, sd), step)


def _extend(C: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Coefficients no sample reaches, continued from the others as flat as they allow (least
    second differences along both axes): the surface outside the measured part."""
    if active.all():
        return C
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    m0, m1 = active.shape
    d2 = [sp.csr_matrix(np.diff(np.eye(m), n=min(2, m - 1), axis=0)) for m in (m0, m1)]
    P = (sp.kron(d2[0].T @ d2[0], sp.identity(m1)) + sp.kron(sp.identity(m0), d2[1].T @ d2[1])).tocsr()
    free = np.flatnonzero(~active.ravel())
    fixed = np.flatnonzero(active.ravel())
    out = C.ravel().copy()
    A = P[free][:, free].tocsc() + 1e-12 * sp.identity(free.size, format="csc")
    out[free] = splu(A).solve(-(P[free][:, fixed] @ out[fixed]))
    return out.reshape(m0, m1)


def _isolated_points(xy: np.ndarray, r: np.ndarray, thr: float) -> np.ndarray:
    """Probe misfires anywhere: residuals over ``thr`` and over 3x the median of the 8 nearest."""
    from scipy.spatial import cKDTree

    a = np.abs(r)
    cand = np.flatnonzero(a > thr)
    out = np.zeros(len(r), bool)
    if cand.size:
        _, nb = cKDTree(xy).query(xy[cand], k=9)
        na = a[nb[:, 1:]]
        out[cand] = (a[cand] > 3.0 * np.median(na, axis=1)) & (a[cand] >= na.max(axis=1))
    return out


def _between(grid: KnotGrid, surf, pts: np.ndarray, used: np.ndarray, max_pairs: int = 200_000) -> float:
    """Largest deviation of the surface from the data's linear mean at the midpoints of pairs of
    samples that share a knot cell (consecutive in cell order), at most ``max_pairs`` of them."""
    idx = np.flatnonzero(used)
    i, _ = grid.locate(pts[idx, 0], 0)
    j, _ = grid.locate(pts[idx, 1], 1)
    order = np.argsort(i * grid.spans[1] + j, kind="stable")
    cid = (i * grid.spans[1] + j)[order]
    same = np.flatnonzero(cid[1:] == cid[:-1])[:: max(1, -(-len(cid) // max_pairs))]
    if same.size == 0:
        return 0.0
    a, b = idx[order[same]], idx[order[same + 1]]
    mid = 0.5 * (pts[a, :2] + pts[b, :2])
    return float(np.abs(surf.height(mid[:, 0], mid[:, 1]) - 0.5 * (pts[a, 2] + pts[b, 2])).max())


@contextmanager
def _small_pages():
    """numpy's new arrays on the kernel's small pages (no transparent huge pages asked for) while the
    scattered fit runs: its large arrays (tens of MB: the systems' matrices, the strip's factors)
    live for a second, huge pages save little on their streaming access, and faulting huge pages in
    stalls (compaction) when the host is short of free ones: a round part's 1e5-point fit took
    2.7-3.8 s with them and 1.9-2.6 s without on the benchmarks' virtual machine (docs/benchmarks.md).
    The setting is numpy's own (``NUMPY_MADVISE_HUGEPAGE``), restored after."""
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:  # numpy 1.x
        try:
            from numpy.core.multiarray import _set_madvise_hugepage
        except ImportError:
            _set_madvise_hugepage = None
    if _set_madvise_hugepage is None:
        yield
        return
    before = _set_madvise_hugepage(False)
    try:
        yield
    finally:
        _set_madvise_hugepage(before)


def fit_scattered(
    pts: np.ndarray,
    opts: FitOptions,
    progress=None,
    *,
    grid: GridLayout | None = None,
    layout: str = "scattered",
):
    """Penalised least squares on the points as they are: scattered clouds, grids with holes or with
    probe misfires left out (a knot per grid line there, as on a complete grid).

    One BLAS thread: the dense work here is small (axis matrices of a few hundred), where threads
    cost more than they give on a busy host; and numpy's arrays on small pages (docs/benchmarks.md).
    """
    import scipy.linalg  # noqa: F401 - its BLAS loaded before the limit, so that the limit covers it
    import scipy.sparse.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"), _small_pages():
        return _fit_scattered(pts, opts, grid, layout)


def _plane(kg: KnotGrid, x, y, z) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares plane of the points: its heights (n,) and its coefficients (m0, m1) on ``kg``
    (a linear function's coefficients are its values at the Greville abscissae, ``lo + h (i - 1)``
    on uniform knots). The fit is of the heights above it: the same fit (the penalty ignores planes),
    with the solver's tolerances relative to the shape rather than to the part's height or tilt."""
    xc, yc = float(np.mean(x)), float(np.mean(y))
    A = np.column_stack([np.ones_like(x), x - xc, y - yc])
    p = np.linalg.lstsq(A, z, rcond=None)[0]
    m0, m1 = kg.shape
    gx = kg.lo[0] + kg.h[0] * (np.arange(m0) - 1.0) - xc
    gy = kg.lo[1] + kg.h[1] * (np.arange(m1) - 1.0) - yc
    return A @ p, p[0] + p[1] * gx[:, None] + p[2] * gy[None, :]


def _fit_scattered(pts: np.ndarray, opts: FitOptions, grid: GridLayout | None, layout: str):
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    if grid is not None:
        kg = KnotGrid(
            (float(x.min()), float(y.min())),
            (float(x.max()), float(y.max())),
            (spans_for(grid.shape[0], opts), spans_for(grid.shape[1], opts)),
        )
    else:
        kg = choose_knots(x, y, opts)
    zp, Cp = _plane(kg, x, y, z)
    zr = z - zp
    model = _Model.build(kg, x, y, zr)
    used = np.ones(len(z), bool)
    # probe misfires, at a fixed moderate smoothing (GCV with the spikes in would follow them): that
    # fit is one of GCV's scan, which is run again without the misfires if there are any
    screen = SCREEN_SMOOTHING if opts.smoothing is None else opts.smoothing
    scan = None if opts.smoothing is not None else _gcv(model)
    if scan is None:
        C0 = model.solve([(screen, screen)], tol=SCAN_TOL)[0]
    else:
        C0 = scan[1]["solutions"][int(np.argmin(np.abs(scan[1]["log_mu"] - np.log10(screen))))]
    r = evaluate(kg, C0, x, y) - zr
    sig = 1.4826 * np.median(np.abs(r))
    out = _isolated_points(pts[:, :2], r, max(opts.outlier_sigma * sig, opts.outlier_floor_mm))
    if out.any():
        used = ~out
        model = _Model.build(kg, x[used], y[used], zr[used])
        scan = None if scan is None else _gcv(model)
    extra = {"knot_spacing_mm": [float(h) for h in kg.h]}
    if scan is None:
        mu = float(opts.smoothing)
        C = model.solve([(mu, mu)], x0=C0[None])[0]
    else:
        mu, scan = scan
        near = [int(np.argmin(np.abs(scan["log_mu"] - np.log10(mu * f)))) for f in ADAPT_FACTORS]
        if opts.adaptive:
            # the candidates' ladder on the scan's decades, from the one nearest GCV's optimum (the
            # ladder's rungs are a decade apart): the scan's systems and solutions carry over
            centre = 10.0 ** float(scan["log_mu"][near[1]])
            near = [int(np.argmin(np.abs(scan["log_mu"] - np.log10(centre * f)))) for f in ADAPT_FACTORS]
            C, ch = _adapt(model, centre, scan["solutions"][near])
            extra["adaptive_smoothing"] = adapt_report(ch, (centre, centre))
        else:
            C = model.solve([(mu, mu)], x0=scan["solutions"][near[1:2]])[0]
    C = _extend(C, model.solver.pen.active) + Cp
    surf = clamped_surface(kg.knots(0), kg.knots(1), C)
    z_fit = evaluate(kg, C, x, y)
    extra["cg_iterations"] = int(sum(model.solver.iterations))
    between = _between(kg, surf, pts, used)
    return Solved(surf, UniformSpline(kg, C), z_fit, np.flatnonzero(~used), between, layout, (mu, mu), extra)
