"""The scattered solver: exact normal equations from cell moments, the iterative solve against a direct
one (square and round supports), exactness on quadratics, the fast evaluation at the samples, and the
knot spacing over the measured area."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.interpolate import BSpline
from scipy.sparse.linalg import splu

from freeseg_cad.curvature import sample_curvature, surface_curvature
from freeseg_cad.fit import FitOptions, fit_surface
from freeseg_cad.fit_normal import _stencil_csr, normal_equations
from freeseg_cad.fit_scattered import _Model, choose_knots
from freeseg_cad.fit_spline import KnotGrid, evaluate


def _design(grid: KnotGrid, x, y):
    """The (n, m0 m1) design matrix, row-wise Kronecker product of the axis bases."""
    n = len(x)
    m0, m1 = grid.shape
    Bu = BSpline.design_matrix(x, grid.knots(0), 3).tocsr()
    Bv = BSpline.design_matrix(y, grid.knots(1), 3).tocsr()
    vals = (Bu.data.reshape(n, 4)[:, :, None] * Bv.data.reshape(n, 4)[:, None, :]).ravel()
    cols = (Bu.indices.reshape(n, 4)[:, :, None] * m1 + Bv.indices.reshape(n, 4)[:, None, :]).ravel()
    return sp.csr_matrix((vals, cols, np.arange(0, 16 * n + 1, 16)), shape=(n, m0 * m1))


def _disc_points(n, rng, r=20.0):
    x, y = rng.uniform(-r, r, 3 * n), rng.uniform(-r, r, 3 * n)
    keep = x * x + y * y <= r * r
    return x[keep][:n] + 50.0, y[keep][:n] - 30.0


def test_normal_equations_from_cell_moments_are_those_of_the_design_matrix():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 30, 4000), rng.uniform(5, 20, 4000)
    z = np.sin(x / 5) + y**2 / 100
    grid = KnotGrid((x.min(), y.min()), (x.max(), y.max()), (20, 11))
    eqs = normal_equations(grid, x, y, z)
    A = _design(grid, x, y)
    G = A.T @ A
    assert abs(G - _stencil_csr(eqs.gram_stencil.transpose(2, 3, 0, 1))).max() < 1e-12 * abs(G).max()
    assert np.abs(A.T @ z - eqs.rhs.ravel()).max() < 1e-12 * np.abs(A.T @ z).max()
    assert eqs.zz == pytest.approx(z @ z, rel=1e-14) and eqs.n == 4000
    assert eqs.counts.sum() == 4000
    C = rng.standard_normal(grid.shape)
    assert np.abs(evaluate(grid, C, x, y) - A @ C.ravel()).max() < 1e-12


@pytest.mark.parametrize("round_part", [False, True])
def test_the_iterative_solve_is_the_direct_one(round_part):
    rng = np.random.default_rng(4)
    n = 6000
    x, y = _disc_points(n, rng) if round_part else (rng.uniform(0, 40, n), rng.uniform(0, 40, n))
    z = 0.02 * (x - 45) ** 2 - 0.01 * (y + 25) ** 2 + np.sin(x / 3) + rng.normal(0, 0.0035, x.size)
    model = _Model.build(choose_knots(x, y, FitOptions()), x, y, z)
    active = model.solver.pen.active
    assert active.all() != round_part  # a round part leaves its box's corners out
    idx = np.flatnonzero(active.ravel())
    for mu in (0.3, 30.0, 3000.0):
        C = model.solve([(mu, mu)])[0]
        A = model.solver.matrix((mu, mu))[idx][:, idx].tocsc()
        ref = np.zeros(active.size)
        ref[idx] = splu(A).solve(model.eqs.rhs.ravel()[idx])
        grid = model.eqs.grid
        err = np.abs(evaluate(grid, C, x, y) - evaluate(grid, ref.reshape(active.shape), x, y)).max()
        assert err < 1e-6  # mm: a 3500th of the noise (the solves stop at a relative residual of 1e-10)
        assert np.all(C[~active] == 0)


@pytest.mark.parametrize("round_part", [False, True])
def test_a_quadratic_is_reproduced_exactly_from_scattered_points(round_part):
    # the penalty (full, or restricted to the coefficients a round part reaches) leaves cubics free
    rng = np.random.default_rng(5)
    x, y = _disc_points(3000, rng) if round_part else (rng.uniform(0, 40, 3000), rng.uniform(0, 40, 3000))
    z = 0.01 * x**2 - 0.004 * x * y + 0.02 * y**2 + 0.1 * x + 3.0
    for mu in (0.1, 1.0, 1e4):  # 1e4: far heavier than any GCV choice; a quadratic is still free
        fit = fit_surface(np.column_stack([x, y, z]), FitOptions(smoothing=mu))
        assert fit.layout == "scattered"
        assert fit.max_deviation_mm < 1e-6  # mm: the solves' tolerance; a penalised quadratic is off by ~0.1
        c = surface_curvature(fit.surface, x[:50], y[:50])
        fx, fy = 0.02 * x[:50] - 0.004 * y[:50] + 0.1, -0.004 * x[:50] + 0.04 * y[:50]
        K = (0.02 * 0.04 - 0.004**2) / (1 + fx * fx + fy * fy) ** 2
        assert np.allclose(c.K, K, rtol=1e-5, atol=0)


@pytest.mark.parametrize("scattered", [False, True])
def test_curvature_at_the_samples_is_that_of_the_clamped_surface(cloud_of, scattered):
    pts = cloud_of("paper", 30, 0.5, 0.0035, 1, scattered)
    fit = fit_surface(pts)
    fast = sample_curvature(fit)
    ref = surface_curvature(fit.surface, pts[:, 0], pts[:, 1])
    assert fit.spline is not None
    for a, b in ((fast.K, ref.K), (fast.H, ref.H), (fast.k1, ref.k1), (fast.k2, ref.k2)):
        assert np.abs(a - b).max() < 1e-9 * (1 + np.abs(b).max())


def test_knot_spacing_follows_the_measured_area():
    # a round part has 1/0.785 as many points per area as its box: the spans follow the part
    rng = np.random.default_rng(6)
    n = 20000
    x, y = _disc_points(n, rng, r=50.0)
    grid = choose_knots(x, y, FitOptions())
    expected = 1.5 * np.sqrt(np.pi * 50.0**2 / n)
    assert grid.h[0] == pytest.approx(expected, rel=0.06) and grid.h[1] == pytest.approx(expected, rel=0.06)
    square = choose_knots(rng.uniform(0, 100, n), rng.uniform(0, 100, n), FitOptions())
    assert square.h[0] == pytest.approx(1.5 * np.sqrt(1e4 / n), rel=0.06)  # spans: 3 fewer, as on grids


@pytest.mark.parametrize("round_part", [False, True])
def test_the_density_scaling_cuts_the_iterations_of_light_smoothing(round_part, monkeypatch):
    """Random samples vary the density from cell to cell: the separable preconditioner scaled to the
    system's diagonal converges in fewer iterations than the plain one, to the same coefficients."""
    import freeseg_cad.fit_normal as fn

    rng = np.random.default_rng(5)
    n = 20000
    x, y = _disc_points(n, rng) if round_part else (rng.uniform(0, 40, n), rng.uniform(0, 40, n))
    z = 0.02 * (x - 45) ** 2 - 0.01 * (y + 25) ** 2 + np.sin(x / 3) + rng.normal(0, 0.0035, x.size)
    grid = choose_knots(x, y, FitOptions())
    mus = [(0.1, 0.1), (1.0, 1.0)]
    scaled = _Model.build(grid, x, y, z)
    C = scaled.solve(mus, tol=1e-8)
    s = scaled.solver._factors(mus[1])[4][scaled.solver.pen.active]
    assert np.percentile(s, 1) < 0.95 and np.percentile(s, 99) > 1.05  # the density does vary
    monkeypatch.setattr(fn, "_density_scaling", lambda da, dx, dy, strip: np.ones_like(da))
    plain = _Model.build(grid, x, y, z)
    C0 = plain.solve(mus, tol=1e-8)
    its, its0 = scaled.solver.iterations[-1], plain.solver.iterations[-1]
    assert its < 0.85 * its0, (its, its0)
    for k in range(len(mus)):  # both stop at a relative residual of 1e-8: within 0.1 µm at μ = 0.1
        assert np.abs(evaluate(grid, C[k], x, y) - evaluate(grid, C0[k], x, y)).max() < 1e-4


def test_the_strip_band_solves_the_strip_system():
    """The strip along a round part's outline, ordered into a band (reverse Cuthill-McKee) and
    factorised by LAPACK, solves the strip's rows and columns of the system matrix (SuperLU reference);
    its band is far narrower than the strip."""
    rng = np.random.default_rng(6)
    x, y = _disc_points(8000, rng)
    z = 0.02 * (x - 45) ** 2 + np.sin(y / 4) + rng.normal(0, 0.0035, x.size)
    model = _Model.build(choose_knots(x, y, FitOptions()), x, y, z)
    solver = model.solver
    strip = solver.strip
    assert strip.size > 500 and solver._band.bw < strip.size / 10
    for mu in (1.0, 1000.0):
        A_s = solver.matrix((mu, mu))[strip][:, strip].tocsc()
        b = rng.standard_normal(strip.size)
        got = solver._factors((mu, mu))[3].solve(b)
        ref = splu(A_s).solve(b)
        res, res_ref = np.abs(A_s @ got - b).max(), np.abs(A_s @ ref - b).max()
        assert res < max(10 * res_ref, 1e-12 * np.abs(b).max()), (res, res_ref)
        assert np.abs(got - ref).max() < 1e-6 * np.abs(ref).max()  # the strip's condition, ~1e8 at μ = 1


@pytest.mark.parametrize("round_part", [False, True])
def test_the_penalty_stencils_are_the_penalty_operator(round_part):
    """The three penalty terms' stencils, as sparse matrices, multiply like the operator they are
    read off (restricted to a round part's coefficients, or the box's Kronecker products)."""
    rng = np.random.default_rng(7)
    n = 6000
    x, y = _disc_points(n, rng) if round_part else (rng.uniform(0, 40, n), rng.uniform(0, 40, n))
    z = np.sin(x / 3) + rng.normal(0, 0.0035, x.size)
    pen = _Model.build(choose_knots(x, y, FitOptions()), x, y, z).solver.pen
    assert pen.full != round_part
    V = rng.standard_normal((1,) + pen.active.shape) * pen.active
    T = pen.apply(V)
    for S, t in zip(pen.stencils(), T, strict=True):
        got = (_stencil_csr(S) @ V.ravel()).reshape(pen.active.shape)
        want = t[0] * pen.active
        assert np.abs(got - want).max() < 1e-12 * np.abs(want).max()


def test_a_large_round_part_keeps_the_wide_strip_that_cuts_its_iterations(monkeypatch):
    """A large round part's ring orders into a band proportional to its width, so the wider strip is
    kept: fewer iterations than the narrow one, to the same coefficients. A small part, whose wide
    ring RCM cannot band that narrowly, keeps the narrow strip."""
    import freeseg_cad.fit_normal as fn

    rng = np.random.default_rng(8)
    x, y = _disc_points(60000, rng, r=50.0)
    z = 0.002 * (x - 45) ** 2 - 0.001 * (y + 25) ** 2 + np.sin(x / 6) + rng.normal(0, 0.0035, x.size)
    grid = choose_knots(x, y, FitOptions())
    mus = [(1e2, 1e2), (1e5, 1e5)]
    wide = _Model.build(grid, x, y, z)
    assert wide.solver.strip_width == fn.STRIP_WIDTHS[0] > fn.STRIP_WIDTHS[-1]
    assert wide.solver._band.bw <= fn.STRIP_BAND_PER_WIDTH * wide.solver.strip_width
    C = wide.solve(mus, tol=1e-8)
    monkeypatch.setattr(fn, "STRIP_WIDTHS", fn.STRIP_WIDTHS[-1:])
    narrow = _Model.build(grid, x, y, z)
    C0 = narrow.solve(mus, tol=1e-8)
    its, its0 = wide.solver.iterations[-1], narrow.solver.iterations[-1]
    assert its < 0.8 * its0, (its, its0)
    for k in range(len(mus)):
        assert np.abs(evaluate(grid, C[k], x, y) - evaluate(grid, C0[k], x, y)).max() < 1e-4
    monkeypatch.undo()
    xs, ys = _disc_points(6000, rng)
    small = _Model.build(choose_knots(xs, ys, FitOptions()), xs, ys, np.sin(xs / 3)).solver
    assert small.strip_width == fn.STRIP_WIDTHS[-1]


def test_the_adapted_candidates_share_the_gcv_scans_systems(monkeypatch):
    """The locally adapted smoothing's candidates sit on GCV's decades: every system factorised is a
    decade's, each once, and the candidates below the top are the scan's own."""
    import freeseg_cad.fit_normal as fn

    rng = np.random.default_rng(9)
    x, y = _disc_points(20000, rng, r=30.0)
    z = 0.002 * (x - 45) ** 2 + np.sin(y / 5) + rng.normal(0, 0.0035, x.size)
    built: list[tuple[float, float]] = []
    factors = fn.PenalisedSolver._factors

    def counted(self, mu):
        key = (float(mu[0]), float(mu[1]))
        if key not in self._cache:
            built.append(key)
        return factors(self, mu)

    monkeypatch.setattr(fn.PenalisedSolver, "_factors", counted)
    fit = fit_surface(np.column_stack([x, y, z]), FitOptions())
    assert "adaptive_smoothing" in fit.extra
    logs = np.log10([k[0] for k in built])
    assert np.allclose(logs, np.round(logs), atol=1e-9)  # decades only
    assert len(built) == len(set(built))  # none factorised twice
    assert len(built) <= 4 + 2 + 2  # the scan's first four, its extensions, the two heaviest candidates


def test_the_scattered_fit_asks_for_small_pages_and_restores_numpys_setting(monkeypatch):
    import freeseg_cad.fit_scattered as fsc

    multiarray = pytest.importorskip("numpy._core.multiarray")
    seen = []
    inner = fsc._fit_scattered

    def spy(*args):
        seen.append(multiarray._get_madvise_hugepage())
        return inner(*args)

    monkeypatch.setattr(fsc, "_fit_scattered", spy)
    before = multiarray._set_madvise_hugepage(True)
    try:
        rng = np.random.default_rng(10)
        x, y = rng.uniform(0, 30, 3000), rng.uniform(0, 30, 3000)
        fsc.fit_scattered(np.column_stack([x, y, np.sin(x / 4)]), FitOptions())
        assert seen == [False] and multiarray._get_madvise_hugepage() is True
    finally:
        multiarray._set_madvise_hugepage(before)
