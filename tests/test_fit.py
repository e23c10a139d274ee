"""The surface fit: exactness on polynomials, noise level, accuracy against the exact workpieces,
holes, outliers, offsets, and refusal of an oscillating fit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from freeseg_cad.curvature import classify, planar_curvature, surface_curvature
from freeseg_cad.errors import FitError
from freeseg_cad.fit import FitOptions, detect_grid, fit_surface
from freeseg_cad.workpieces import workpiece

NOISE = 0.0035


def _checker_metrics(wp, pts, fit):
    """The figures of `freeseg check --truth` (`classify`): kind agreement overall (1 mm slack) and
    beyond 2 mm of a change of exact kind (pure signs, near-planar may be convex), H relative RMS error."""
    c = surface_curvature(fit.surface, pts[:, 0], pts[:, 1])
    t = wp.curvature(pts[:, 0], pts[:, 1])
    got = classify(c, planar_k=planar_curvature(wp.size_mm * np.sqrt(2)))
    cls = np.where(t.K < 0, 2, np.where(t.H > 0, 1, 0))
    xy = pts[:, :2]
    away = np.full(len(pts), np.inf)
    for k in range(3):
        if (cls != k).any() and (cls == k).any():
            away[cls == k] = cKDTree(xy[cls != k]).query(xy[cls == k])[0]
    near_planar = np.maximum(np.abs(t.k1), np.abs(t.k2)) < 2e-3
    strict = (got == cls) | (near_planar & (got == 0))
    tolerant = strict.copy()
    for k in range(3):
        if (cls == k).any():
            d, _ = cKDTree(xy[cls == k]).query(xy, distance_upper_bound=1.0 + 1e-9)
            tolerant |= (got == k) & np.isfinite(d)
    h_rel = np.sqrt(np.mean((c.H - t.H) ** 2)) / np.sqrt(np.mean(t.H**2))
    return float(tolerant.mean()), float(strict[away > 2].mean()), float(h_rel)


def test_quadratic_is_reproduced_exactly_whatever_the_smoothing():
    g = np.linspace(-20, 20, 41)
    X, Y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    z = 0.01 * X**2 - 0.004 * X * Y + 0.02 * Y**2 + 0.1 * X + 3.0
    pts = np.column_stack([X, Y, z])
    for mu in (1e-6, 1.0, 1e4):
        fit = fit_surface(pts, FitOptions(smoothing=mu))
        assert fit.max_deviation_mm < 1e-9
        c = surface_curvature(fit.surface, np.array([0.0, 10.0]), np.array([0.0, -7.0]))
        # at the origin: fxx = 0.02, fyy = 0.04, fxy = -0.004, fx = 0.1, fy = 0
        W = 1 + 0.1**2
        H0 = ((1 + 0) * 0.02 + (1 + 0.01) * 0.04 - 0) / (2 * W**1.5)
        assert c.H[0] == pytest.approx(H0, rel=1e-7)


@pytest.mark.parametrize("m", [4, 5, 7])
@pytest.mark.parametrize("jitter", [False, True])
def test_a_cloud_of_one_or_two_knot_spans_is_fitted(m, jitter):
    # 4 or 5 samples per axis leave one knot span (4 coefficients): the penalty order must drop to fit them
    rng = np.random.default_rng(m)
    g = np.linspace(0, 10, m)
    X, Y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    if jitter:
        X, Y = X + rng.uniform(-0.1, 0.1, X.size), Y + rng.uniform(-0.1, 0.1, Y.size)
    z = 0.01 * X**2 - 0.004 * X * Y + 0.02 * Y**2 + 0.1 * X + 3.0
    fit = fit_surface(np.column_stack([X, Y, z]))
    assert fit.layout == ("scattered" if jitter else "grid")
    assert fit.max_deviation_mm < 1e-6
    c = surface_curvature(fit.surface, np.array([5.0]), np.array([5.0]))
    fx = fy = 0.18  # at (5, 5); fxx = 0.02, fxy = -0.004, fyy = 0.04
    K = (0.02 * 0.04 - 0.004**2) / (1 + fx * fx + fy * fy) ** 2
    assert c.K[0] == pytest.approx(K, rel=1e-5)


def test_grid_detection():
    g = np.linspace(0, 10, 11)
    X, Y = (a.ravel() for a in np.meshgrid(g, g + 500.0, indexing="ij"))
    grid = detect_grid(np.column_stack([X, Y]))
    assert grid is not None and grid.shape == (11, 11)
    keep = (X - 5) ** 2 + (Y - 505) ** 2 > 6  # a hole
    assert detect_grid(np.column_stack([X[keep], Y[keep]])).shape == (11, 11)
    rng = np.random.default_rng(0)
    assert detect_grid(rng.uniform(0, 10, (200, 2))) is None


@pytest.mark.parametrize("scattered", [False, True])
def test_residuals_are_at_the_noise_level(cloud_of, scattered):
    pts = cloud_of("bumps", 40, 1.0, NOISE, 1, scattered)
    fit = fit_surface(pts)
    assert 0.7 * NOISE < fit.rms_deviation_mm < 1.2 * NOISE  # it smooths the noise, does not interpolate it
    assert fit.max_deviation_mm < 6 * NOISE
    assert fit.layout == ("scattered" if scattered else "grid")


# Issue 2's acceptance: H within 5 % rel. RMS; kinds >= 99 % beyond 2 mm of a kind change, >= 95 % overall.
# Measured (3.5 µm noise, seed 1; overall / beyond 2 mm / H rel. RMS), 1 mm grid: paper 99.95 / 99.97 / 1.5 %,
# saddle 100 / 100 / 0.3 %, peaks 99.4 / 99.4 / 0.6 %, bumps 99.5 / 99.4 / 1.3 %; scattered (10 201 random
# points): paper 99.7 / 99.9 / 2.2 %, saddle 100 / 100 / 0.4 %, peaks 99.4 / 99.5 / 0.6 %,
# bumps 99.3 / 99.3 / 1.3 % (seeds 1-6: 99.28 % beyond 2 mm at worst). On peaks and bumps the exact kind of
# wide areas hangs on a smaller principal curvature of ~1e-4 /mm: the locally adapted smoothing (heavy where
# the surface is gentle) and the fourth-order penalty (no curvature bias across the part's edge) got them
# there from 96-98 % with GCV's one smoothing and a third-order penalty.


@pytest.mark.slow
@pytest.mark.parametrize(
    "name,scattered",
    [
        ("paper", False),
        ("saddle", False),
        ("peaks", False),
        ("bumps", False),
        ("paper", True),
        ("saddle", True),
        ("peaks", True),
        ("bumps", True),
    ],
)
def test_accuracy_against_exact_workpieces(cloud_of, name, scattered):
    wp = workpiece(name)
    pts = cloud_of(name, 100, 1.0, NOISE, 1, scattered)
    fit = fit_surface(pts)
    agree_all, agree_far, h_rel = _checker_metrics(wp, pts, fit)
    assert h_rel <= 0.05
    assert agree_all >= 0.95
    assert agree_far >= 0.99


def test_holes_outliers_and_offsets_are_handled(cloud_of):
    wp = workpiece("paper", 40)
    pts = cloud_of("paper", 40, 0.4, NOISE, 2)  # 101 x 101: the 40 mm part keeps the 100 mm one's resolution
    keep = (pts[:, 0] - 34) ** 2 + (pts[:, 1] - 34) ** 2 > 9  # a hole of radius 3 mm
    pts = pts[keep]
    bad = np.array([17, 300, 901])
    pts[bad, 2] += 0.5  # probe misfires
    shifted = pts + np.array([1500.0, -800.0, 300.0])
    fa, fb = fit_surface(pts), fit_surface(shifted)
    assert fa.layout == "grid_with_holes"
    assert list(fa.outliers) == list(bad) == list(fb.outliers)
    assert fa.max_deviation_mm < 10 * NOISE
    ca = surface_curvature(fa.surface, pts[:, 0], pts[:, 1])
    cb = surface_curvature(fb.surface, shifted[:, 0], shifted[:, 1])
    # locally adapted, a rounding-level difference may tip the choice at a borderline coefficient, which
    # moves H near it by up to ~0.2 % of its RMS; with one smoothing the fits agree to rounding (1e-5 /mm
    # when the heights were fitted as they are rather than above their plane: the tolerance is relative)
    assert np.abs(ca.H - cb.H).max() < 5e-3 * np.sqrt(np.mean(ca.H**2))
    kinds = classify(ca, planar_k=1e-3) == classify(cb, planar_k=1e-3)
    assert kinds.mean() >= 0.999
    one = FitOptions(adaptive=False)
    c1 = surface_curvature(fit_surface(pts, one).surface, pts[:, 0], pts[:, 1])
    c2 = surface_curvature(fit_surface(shifted, one).surface, shifted[:, 0], shifted[:, 1])
    assert np.abs(c1.H - c2.H).max() < 1e-8
    t = wp.curvature(pts[:, 0], pts[:, 1])
    assert np.sqrt(np.mean((ca.H - t.H) ** 2)) / np.sqrt(np.mean(t.H**2)) < 0.08


def test_an_oscillating_fit_is_refused(cloud_of):
    # no penalty at all: the barely supported outer basis functions swing between the samples
    pts = cloud_of("bumps", 30, 1.0, NOISE, 1)
    with pytest.raises(FitError, match="oscillat"):
        fit_surface(pts, FitOptions(smoothing=0.0))
