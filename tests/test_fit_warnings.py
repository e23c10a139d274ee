"""The fit's warnings (issue 12): each fires on a cloud made to trigger it and stays quiet on clean samples
of the workpieces; the noise estimate they rest on, against known noise."""

from __future__ import annotations

import numpy as np
import pytest

from freeseg_cad.fit import FitOptions, fit_notices, fit_surface
from freeseg_cad.fit_checks import estimate_noise, height_step
from freeseg_cad.fit_spline import KnotGrid

NOISE = 0.0035


def _codes(fit, **kw):
    return [n.code for n in fit_notices(fit, **kw)]


@pytest.mark.parametrize("sigma", [0.001, 0.01])
def test_the_noise_estimate_finds_known_noise_on_a_curved_surface(sigma):
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 50, (20000, 2))
    z = 0.002 * (xy[:, 0] - 20) ** 2 - 0.001 * xy[:, 0] * xy[:, 1] + 0.3 * np.sin(xy[:, 1] / 8)
    grid = KnotGrid((0.0, 0.0), (50.0, 50.0), (60, 60))
    est = estimate_noise(xy, z + rng.normal(0, sigma, len(z)), grid)
    assert est == pytest.approx(sigma, rel=0.06)


def test_the_noise_estimate_of_a_cubic_is_zero():
    """Every window's least-squares cubic reproduces a cubic surface (its normal equations, built
    from the windows' sums of monomials, are right): no noise found."""
    rng = np.random.default_rng(2)
    xy = rng.uniform(0, 50, (20000, 2))
    x, y = xy[:, 0] - 25, xy[:, 1] - 25
    z = 1.0 + 0.01 * x - 0.02 * y + 3e-3 * x * y - 2e-3 * y * y + 4e-5 * x**3 - 3e-5 * x * x * y + 1e-5 * y**3
    est = estimate_noise(xy, z, KnotGrid((0.0, 0.0), (50.0, 50.0), (60, 60)))
    assert est < 1e-9


@pytest.mark.parametrize("name", ["paper", "peaks", "bumps", "saddle"])
@pytest.mark.parametrize("scattered", [False, True])
def test_clean_samples_of_the_workpieces_give_no_warning(cloud_of, name, scattered):
    pts = cloud_of(name, 40, 0.4, NOISE, 3, scattered)
    fit = fit_surface(pts)
    assert _codes(fit) == []
    assert fit.noise_mm == pytest.approx(NOISE, rel=0.2)  # a cubic over a few samples leaves the shape out
    assert fit.height_step_mm == 0.0
    rep = fit.report()
    assert rep["noise_mm"] == fit.noise_mm and rep["height_step_mm"] == 0.0


def test_features_finer_than_the_knots_warn_fit_above_noise(cloud_of):
    # knots 3.3 mm apart on a 0.4 mm grid of the 40 mm paper part, whose pit is 1.2 mm wide: the surface
    # cannot follow the samples, which scatter by only 3.5 µm about their local shape
    pts = cloud_of("paper", 40, 0.4, NOISE, 3)
    fit = fit_surface(pts, FitOptions(max_spans=12))
    assert fit.noise_mm == pytest.approx(NOISE, rel=0.2)
    assert fit.rms_deviation_mm > 4 * fit.noise_mm
    codes = _codes(fit)
    assert "fit_above_noise" in codes and "quantised_heights" not in codes
    assert "fit_above_noise" not in _codes(fit_surface(pts))


def test_noise_beyond_a_tenth_of_the_allowance_warns(cloud_of):
    pts = cloud_of("bumps", 40, 0.4, 0.05, 3)  # 50 µm of noise: the fit follows it no closer
    fit = fit_surface(pts)
    codes = _codes(fit, allowance_mm=0.3)
    assert "fit_above_allowance" in codes and "fit_above_noise" not in codes
    assert "fit_above_allowance" not in _codes(fit, allowance_mm=1.0)


def test_quantised_heights_warn(cloud_of):
    pts = cloud_of("paper", 40, 0.4, NOISE, 3)
    coarse = pts.copy()
    coarse[:, 2] = np.round(coarse[:, 2] / 0.02) * 0.02  # a height lattice of 20 µm
    fit = fit_surface(coarse)
    assert fit.height_step_mm == pytest.approx(0.02, rel=1e-6)
    notes = fit_notices(fit)
    assert [n.code for n in notes].count("quantised_heights") == 1
    assert "0.02 mm" in next(n.message for n in notes if n.code == "quantised_heights")
    fine = pts.copy()
    fine[:, 2] = np.round(fine[:, 2], 4)  # four decimals, as CMMs write: the step is far below the noise
    fit = fit_surface(fine)
    assert fit.height_step_mm == pytest.approx(1e-4, rel=1e-6)
    assert "quantised_heights" not in _codes(fit)


def test_height_step_of_a_lattice_and_of_floats():
    z = np.random.default_rng(0).normal(0, 1, 5000)
    assert height_step(z) == 0.0
    assert height_step(np.round(z / 0.25) * 0.25 + 3.0) == pytest.approx(0.25)


def test_probe_misfires_left_out_warn(cloud_of):
    pts = cloud_of("paper", 40, 0.4, NOISE, 2)
    pts[[17, 300, 901], 2] += 0.5
    fit = fit_surface(pts)
    notes = [n for n in fit_notices(fit) if n.code == "outliers_dropped"]
    assert len(notes) == 1 and notes[0].message.startswith("3 samples")
    assert notes[0].region is None
