"""Curvature against analytic surfaces, and the paper's classification rules."""

from __future__ import annotations

import numpy as np
import pytest

from freeseg_cad.constants import KIND_CODES
from freeseg_cad.curvature import Curvature, classify, curvature_from_derivatives, planar_curvature
from freeseg_cad.workpieces import WORKPIECES, workpiece


def _graph(fx, fy, fxx, fxy, fyy):
    n = np.size(fx)
    one, zero = np.ones(n), np.zeros(n)
    return curvature_from_derivatives(
        {
            "Su": np.column_stack([one, zero, fx]),
            "Sv": np.column_stack([zero, one, fy]),
            "Suu": np.column_stack([zero, zero, fxx]),
            "Suv": np.column_stack([zero, zero, fxy]),
            "Svv": np.column_stack([zero, zero, fyy]),
        }
    )


@pytest.mark.parametrize("r", [2.0, 15.0, 300.0])
def test_sphere_bowl_and_cap(r):
    # lower hemisphere (a bowl): z = r - sqrt(r^2 - x^2 - y^2); K = 1/r^2, H = +1/r (concave, upward normal)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-0.5, 0.5, (2, 200)) * r
    w = np.sqrt(r * r - x * x - y * y)
    fx, fy = x / w, y / w
    fxx = (r * r - y * y) / w**3
    fyy = (r * r - x * x) / w**3
    fxy = x * y / w**3
    bowl = _graph(fx, fy, fxx, fxy, fyy)
    assert bowl.K == pytest.approx(np.full(200, 1 / r**2), rel=1e-9)
    assert bowl.H == pytest.approx(np.full(200, 1 / r), rel=1e-9)
    assert bowl.k1 == pytest.approx(np.full(200, 1 / r), rel=1e-6)
    cap = _graph(-fx, -fy, -fxx, -fxy, -fyy)
    assert cap.H == pytest.approx(np.full(200, -1 / r), rel=1e-9)
    pk = planar_curvature(141.0)
    kinds_bowl, kinds_cap = classify(bowl, planar_k=pk), classify(cap, planar_k=pk)
    if 1 / r > pk:
        assert (kinds_bowl == KIND_CODES["concave"]).all()
        assert (kinds_cap == KIND_CODES["convex"]).all()
    else:  # a 300 mm sphere on a 100 mm part is flatter than the planar tolerance
        assert (kinds_bowl == KIND_CODES["convex"]).all()


def test_cylinder_trough():
    # z = r - sqrt(r^2 - x^2): K = 0, H = 1/(2r), k1 = 1/r, k2 = 0
    r = 7.0
    x = np.linspace(-5, 5, 50)
    w = np.sqrt(r * r - x * x)
    c = _graph(x / w, 0 * x, r * r / w**3, 0 * x, 0 * x)
    assert np.abs(c.K).max() < 1e-15
    assert c.H == pytest.approx(np.full(50, 1 / (2 * r)), rel=1e-9)
    assert c.k1 == pytest.approx(np.full(50, 1 / r), rel=1e-9)
    assert np.abs(c.k2).max() < 1e-12
    assert (classify(c, planar_k=1e-3) == KIND_CODES["concave"]).all()


def test_hyperbolic_paraboloid_is_saddle():
    c = _graph(np.zeros(3), np.zeros(3), np.full(3, 0.1), np.zeros(3), np.full(3, -0.05))
    assert c.K == pytest.approx(np.full(3, -0.005))
    assert (classify(c, planar_k=1e-3) == KIND_CODES["saddle"]).all()


def test_planar_points_are_convex():
    c = Curvature(
        np.array([1e-9, -1e-9]), np.array([1e-5, -1e-5]), np.array([2e-5, 1e-5]), np.array([0.0, -3e-5])
    )
    assert (classify(c, planar_k=1e-3) == KIND_CODES["convex"]).all()


def test_planar_tolerance_scales_with_part():
    assert planar_curvature(1414.0) == pytest.approx(planar_curvature(141.4) / 10)


def test_concave_radius():
    c = Curvature(np.zeros(3), np.zeros(3), np.array([0.5, 0.0, -1.0]), np.array([0.0, -1.0, -2.0]))
    assert list(c.concave_radius_mm) == [2.0, np.inf, np.inf]


@pytest.mark.parametrize("name", WORKPIECES)
def test_workpiece_derivatives_match_finite_differences(name):
    wp = workpiece(name, 60.0)
    rng = np.random.default_rng(3)
    x, y = rng.uniform(5, 55, (2, 20))
    h = 1e-4
    d = wp.derivatives(x, y)
    f = wp.height
    assert d["fx"] == pytest.approx((f(x + h, y) - f(x - h, y)) / (2 * h), rel=1e-6, abs=1e-8)
    h = 1e-3  # second differences: truncation ~h^2, rounding ~eps f / h^2
    assert d["fyy"] == pytest.approx((f(x, y + h) - 2 * f(x, y) + f(x, y - h)) / h**2, rel=1e-4, abs=1e-5)
    fxy = (f(x + h, y + h) - f(x + h, y - h) - f(x - h, y + h) + f(x - h, y - h)) / (4 * h * h)
    assert d["fxy"] == pytest.approx(fxy, rel=1e-4, abs=1e-5)


def test_paper_workpiece_radii_match_the_paper():
    wp = workpiece("paper")
    g = np.linspace(0, 100, 801)
    X, Y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    c, k = wp.curvature(X, Y), wp.kinds(X, Y)
    assert 1 / c.k1[k == KIND_CODES["concave"]].max() == pytest.approx(1.5, abs=0.1)
    assert 1 / c.k1[k == KIND_CODES["saddle"]].max() == pytest.approx(2.5, abs=0.15)
    assert {0, 1, 2} <= set(np.unique(k))
