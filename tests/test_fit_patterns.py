"""Kinds and mean curvature on every measuring pattern against the exact workpieces (issue 12): rings
on a round part, laser lines, scattered samples, grids on round, L-shaped and holed parts; and the
causes of the misses that were (the GCV trace, the knots across a line scan)."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from test_fit import _checker_metrics  # tests/ is on sys.path (pytest prepend import mode)

from freeseg_cad.fit import FitOptions, fit_surface
from freeseg_cad.fit_normal import normal_equations
from freeseg_cad.fit_scattered import _Model, choose_knots
from freeseg_cad.workpieces import sample_points, workpiece

NOISE = 0.0035


@functools.cache
def _cloud(name, pattern, outline, seed, n_points=None):
    return sample_points(
        workpiece(name), pattern=pattern, outline=outline, noise_mm=NOISE, seed=seed, n_points=n_points
    )


def _assert_targets(name, pts):
    fit = fit_surface(pts)
    agree_all, agree_far, h_rel = _checker_metrics(workpiece(name), pts, fit)
    assert agree_far >= 0.99, f"kinds beyond 2 mm {agree_far:.2%}"
    assert agree_all >= 0.97, f"kinds overall {agree_all:.2%}"
    assert h_rel <= 0.05, f"H relative RMS error {h_rel:.3f}"
    return fit


def test_a_round_mirror_measured_in_rings():
    # 0.5 mm between rings and along them: 15-18 % wrong kinds before (GCV chose 1e-5 of the weight)
    fit = _assert_targets("paper", _cloud("paper", "rings", "disc", 1))
    assert fit.layout == "scattered"


def test_a_bumpy_part_sampled_at_12k_scattered_points():
    _assert_targets("bumps", _cloud("bumps", "scattered", "square", 1, 12_000))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "peaks", "bumps"])
@pytest.mark.parametrize(
    "pattern,outline,n_points",
    [
        ("rings", "disc", None),
        ("lines", "square", None),
        ("lines", "disc", None),
        ("scattered", "square", 12_000),
        ("scattered", "disc", 12_000),
        ("scattered", "holes", 30_000),
        ("grid", "disc", None),
        ("grid", "L", None),
        ("grid", "holes", None),
    ],
)
def test_kinds_on_every_pattern(name, pattern, outline, n_points):
    _assert_targets(name, _cloud(name, pattern, outline, 2, n_points))


def test_the_trace_of_the_uniform_density_model_is_that_of_the_samples():
    # GCV needs tr(S); on rings a stochastic estimate in coefficient space (a non-symmetric matrix)
    # spread by the size of the trace itself, and GCV followed the spread. The uniform-density trace
    # against a data-space estimate (symmetric hat matrix: a few per cent spread with 8 probes):
    pts = _cloud("paper", "rings", "disc", 1)
    x, y, z = pts.T
    model = _Model.build(choose_knots(x, y, FitOptions()), x, y, z)
    W = np.random.default_rng(7).choice([-1.0, 1.0], size=(8, len(x)))
    R = np.stack([normal_equations(model.eqs.grid, x, y, w).rhs for w in W])
    for mu in (3.0, 30.0):
        C = model.solver.solve([(mu, mu)] * len(W), R, tol=1e-8)
        stochastic = float(np.mean(np.einsum("kij,kij->k", R, C)))
        assert model.trace((mu, mu)) == pytest.approx(stochastic, rel=0.08)


def test_knots_across_a_line_scan_are_no_finer_than_its_lines():
    pts = _cloud("paper", "lines", "square", 1)  # lines 0.5 mm apart along x, samples 0.05 mm apart
    grid = choose_knots(pts[:, 0], pts[:, 1], FitOptions())
    assert grid.h[1] >= 0.5 and grid.h[0] <= 0.35  # across: every knot row holds a line; along: 300 spans
    counts = grid.counts(pts[:, 0], pts[:, 1])
    assert np.mean(counts == 0) < 0.01
