"""Fuzzy c-means adapter, cluster-count choice and patch coverage (freeseg_cad.cluster)."""

from __future__ import annotations

import numpy as np
import pytest

from freeseg_cad.cluster import (
    choose_cluster_count,
    cluster_kinds,
    fuzzy_cmeans,
    raster_patches,
    xie_beni,
)

CENTRES = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.9], [1.2, 1.1], [-0.4, 1.0]])


def blobs(c: int, n_each: int = 400, sigma: float = 0.06, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.vstack([rng.normal(CENTRES[i], sigma, (n_each, 2)) for i in range(c)])


def test_fcm_finds_blob_centres_and_memberships_sum_to_one():
    X = blobs(3)
    fit = fuzzy_cmeans(X, 3, seed=1)
    assert fit.converged
    assert fit.memberships.shape == (len(X), 3)
    np.testing.assert_allclose(fit.memberships.sum(axis=1), 1.0, atol=1e-12)
    # centres sorted lexicographically; each true centre has a fitted one within 0.02
    d = np.linalg.norm(fit.centres[:, None, :] - CENTRES[None, :3, :], axis=2)
    assert d.min(axis=0).max() < 0.02
    assert np.all(np.diff(fit.centres[:, 0]) >= 0)
    assert fit.fpc > 0.9


def test_fcm_wants_samples_first():
    X = blobs(3)
    # (features, samples) by mistake: 2 "samples" cannot hold 3 clusters
    with pytest.raises(ValueError, match="between 1 and the number of samples"):
        fuzzy_cmeans(X.T, 3)
    with pytest.raises(ValueError):
        fuzzy_cmeans(np.array([[0.0, np.nan]]), 1)
    with pytest.raises(ValueError, match="fuzzifier"):
        fuzzy_cmeans(X, 2, m=1.0)


def test_fcm_deterministic_and_leaves_numpy_global_state_alone():
    X = blobs(4)
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = fuzzy_cmeans(X, 4, seed=7)
    after = np.random.get_state()[1]
    np.testing.assert_array_equal(before, after)
    b = fuzzy_cmeans(X, 4, seed=7)
    np.testing.assert_array_equal(a.centres, b.centres)
    np.testing.assert_array_equal(a.memberships, b.memberships)


def test_fcm_reports_non_convergence():
    X = blobs(4, sigma=0.3)
    fit = fuzzy_cmeans(X, 4, maxiter=2, tol=1e-12)
    assert fit.iterations == 2
    assert not fit.converged
    assert fuzzy_cmeans(X, 4, maxiter=500).converged


def test_fcm_stop_test_scales_with_the_number_of_samples(monkeypatch):
    # cmeans compares the Frobenius norm of the membership change over c * n entries with its
    # `error`: the adapter must pass tol * sqrt(c * n) so that tol is a per-entry RMS change
    import skfuzzy

    seen = []
    real = skfuzzy.cmeans

    def spy(data, c, m, error, maxiter, **kw):
        seen.append((data.shape, c, error))
        return real(data, c, m, error, maxiter, **kw)

    monkeypatch.setattr(skfuzzy, "cmeans", spy)
    for n_each in (300, 3000):
        X = blobs(3, n_each, sigma=0.25, seed=2)
        fit = fuzzy_cmeans(X, 3, tol=1e-4)
        assert fit.converged
        shape, c, error = seen[-1]
        assert shape == (2, len(X))  # (features, samples)
        assert error == pytest.approx(1e-4 * np.sqrt(3 * len(X)))


def test_one_cluster_is_the_mean():
    X = blobs(2)
    fit = fuzzy_cmeans(X, 1)
    np.testing.assert_allclose(fit.centres[0], X.mean(axis=0))
    assert np.isnan(fit.xie_beni)
    assert fit.memberships.shape == (len(X), 1)


@pytest.mark.parametrize("true_c", [2, 3, 4, 5])
def test_xie_beni_finds_the_true_count_of_separated_blobs(true_c):
    X = blobs(true_c, 300, seed=true_c)
    fit, tried = choose_cluster_count(X, c_min=1, c_max=7, seed=0)
    assert len(fit.centres) == true_c
    assert min(tried, key=tried.get) == true_c
    assert tried[true_c] < 0.06


@pytest.mark.parametrize("shape", ["square", "disc"])
def test_uniform_patch_stays_one_cluster(shape):
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (3000, 2))
    if shape == "disc":
        X = X[np.hypot(*(X - 0.5).T) < 0.5]
    fit, tried = choose_cluster_count(X, c_min=1, seed=0)
    assert len(fit.centres) == 1
    assert min(tried.values()) >= 0.06


def test_xie_beni_value():
    X = np.array([[0.0, 0.0], [0.0, 0.2], [1.0, 0.0], [1.0, 0.2]])
    centres = np.array([[0.0, 0.1], [1.0, 0.1]])
    U = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    # compactness 4 * 0.01 over n * min separation^2 = 4 * 1
    assert xie_beni(X, centres, U) == pytest.approx(0.01)


def _field(n_side=120, size=100.0):
    g = np.linspace(0, size, n_side)
    X, Y = np.meshgrid(g, g, indexing="ij")
    uv = np.column_stack([X.ravel(), Y.ravel()])
    kinds = np.zeros(len(uv), np.int8)
    big = np.hypot(uv[:, 0] - 35, uv[:, 1] - 40) < 22
    small = np.hypot(uv[:, 0] - 85, uv[:, 1] - 85) < 5
    kinds[big | small] = 1
    return uv, kinds, big, small


def test_raster_patches_counts_separate_patches():
    uv, kinds, big, small = _field()
    point_patch, patch_kind, shape, cell = raster_patches(uv, kinds, (0, 100, 0, 100), cells=64)
    assert sorted(patch_kind.tolist()) == [0, 1, 1]
    assert cell == pytest.approx(100 / 64)
    pb = np.unique(point_patch[big & (point_patch >= 0)])
    ps = np.unique(point_patch[small & (point_patch >= 0)])
    assert len(pb) == 1 and len(ps) == 1 and pb[0] != ps[0]
    assert patch_kind[pb[0]] == 1 and patch_kind[ps[0]] == 1
    # nearly every point lies in its own kind's patch (only cells cut by the circles differ)
    assert np.mean(point_patch >= 0) > 0.97


def test_every_patch_gets_a_site_of_its_kind():
    uv, kinds, big, small = _field()
    # one cluster per kind would put the concave centre in the big disc and miss the small one
    cs = cluster_kinds(uv, kinds, (0, 100, 0, 100), clusters=1)
    concave = [kc for kc in cs.report if kc.kind == "concave"][0]
    assert concave.clusters == 1
    assert len(concave.added_uv) == 1
    assert np.hypot(*(concave.added_uv[0] - [85, 85])) < 5
    sites = cs.sites_uv[cs.site_kind == 1]
    assert len(sites) == 2
    # auto: the two patches are the lower bound of the count
    auto = cluster_kinds(uv, kinds, (0, 100, 0, 100), clusters="auto")
    kc = [k for k in auto.report if k.kind == "concave"][0]
    assert kc.n_patches == 2 and kc.clusters >= 2
    assert min(kc.validity) == 2


def test_cluster_kinds_subsamples_deterministically():
    uv, kinds, _, _ = _field(200)
    a = cluster_kinds(uv, kinds, (0, 100, 0, 100), max_samples=1500, seed=3)
    b = cluster_kinds(uv, kinds, (0, 100, 0, 100), max_samples=1500, seed=3)
    for ka, kb in zip(a.report, b.report, strict=True):
        assert ka.n_samples == min(1500, ka.n_points)
        np.testing.assert_array_equal(ka.sample_index, kb.sample_index)
        np.testing.assert_array_equal(ka.centres_uv, kb.centres_uv)
        assert (kinds[ka.sample_index] == ["convex", "concave", "saddle"].index(ka.kind)).all()
        np.testing.assert_allclose(ka.memberships.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(a.sites_uv, b.sites_uv)


@pytest.mark.parametrize("bad", [0, -2, True, "three", 2.5])
def test_bad_cluster_counts(bad):
    uv, kinds, _, _ = _field(30)
    with pytest.raises(ValueError, match="clusters"):
        cluster_kinds(uv, kinds, (0, 100, 0, 100), clusters=bad)


def test_tiny_kinds_get_no_cluster():
    uv, kinds, _, _ = _field(100)
    kinds = kinds.copy()
    kinds[:] = 0
    kinds[:2] = 2  # two saddle points among 10000: under min_kind_share
    cs = cluster_kinds(uv, kinds, (0, 100, 0, 100))
    saddle = [kc for kc in cs.report if kc.kind == "saddle"][0]
    assert saddle.clusters == 0 and saddle.n_points == 2
    assert (cs.site_kind == 0).all()
