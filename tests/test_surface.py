"""BSplineSurface evaluation against OpenCascade, and the OCP round trip."""

from __future__ import annotations

import numpy as np
import pytest

from freeseg_cad.surface import BSplineSurface, greville


def _random_surface(seed=0, nu=9, nv=7, span=(0.0, 10.0, -5.0, 15.0)):
    rng = np.random.default_rng(seed)
    u0, u1, v0, v1 = span
    ku = np.r_[[u0] * 4, np.sort(rng.uniform(u0, u1, nu - 4)), [u1] * 4]
    kv = np.r_[[v0] * 4, np.sort(rng.uniform(v0, v1, nv - 4)), [v1] * 4]
    return BSplineSurface.from_heights(ku, kv, 3, 3, rng.normal(size=(nu, nv)))


def test_graph_surface_reproduces_xy():
    s = _random_surface()
    rng = np.random.default_rng(1)
    u, v = rng.uniform(0, 10, 500), rng.uniform(-5, 15, 500)
    p = s.evaluate(u, v)
    assert np.abs(p[:, 0] - u).max() < 1e-12
    assert np.abs(p[:, 1] - v).max() < 1e-12


def test_derivatives_agree_with_geomlprop():
    from OCP.GeomLProp import GeomLProp_SLProps

    from freeseg_cad.occ.surface import to_geom_surface

    s = _random_surface(3)
    g = to_geom_surface(s)
    rng = np.random.default_rng(2)
    u, v = rng.uniform(0, 10, 40), rng.uniform(-5, 15, 40)
    d = s.derivatives(u, v, 2)
    for i in range(len(u)):
        pr = GeomLProp_SLProps(g, float(u[i]), float(v[i]), 2, 1e-9)
        for name, f in [
            ("S", pr.Value),
            ("Su", pr.D1U),
            ("Sv", pr.D1V),
            ("Suu", pr.D2U),
            ("Svv", pr.D2V),
            ("Suv", pr.DUV),
        ]:
            p = f()
            assert np.allclose([p.X(), p.Y(), p.Z()], d[name][i], rtol=0, atol=1e-10), name


def test_grid_derivatives_equal_pointwise():
    s = _random_surface(4)
    gu, gv = np.linspace(0, 10, 13), np.linspace(-5, 15, 11)
    G = s.grid_derivatives(gu, gv)
    U, V = np.meshgrid(gu, gv, indexing="ij")
    D = s.derivatives(U.ravel(), V.ravel())
    for k in D:
        assert np.abs(G[k].reshape(-1, 3) - D[k]).max() < 1e-11


def test_occ_round_trip_and_area():
    from freeseg_cad.occ.surface import face_area, from_geom_surface, to_face, to_geom_surface

    ku = np.r_[[0.0] * 4, [25.0, 50.0, 75.0], [100.0] * 4]
    flat = BSplineSurface.from_heights(ku, ku, 3, 3, np.full((7, 7), 3.0))
    assert face_area(to_face(flat)) == pytest.approx(100.0 * 100.0, rel=1e-9)
    s = _random_surface(5)
    back = from_geom_surface(to_geom_surface(s))
    assert np.array_equal(back.poles, s.poles)
    assert np.allclose(back.knots_u, s.knots_u) and np.allclose(back.knots_v, s.knots_v)


def test_greville_of_uniform_clamped_knots():
    t = np.r_[[0.0] * 4, 1.0, 2.0, [3.0] * 4]
    assert np.allclose(greville(t, 3), [0, 1 / 3, 1, 2, 8 / 3, 3])


def test_shape_mismatch_is_refused():
    with pytest.raises(ValueError):
        BSplineSurface(np.r_[[0.0] * 4, [1.0] * 4], np.r_[[0.0] * 4, [1.0] * 4], 3, 3, np.zeros((3, 4, 3)))
