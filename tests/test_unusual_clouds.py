"""Valid but unusual clouds go through the whole pipeline: a flat plate, a tilted plane, holes,
probe misfires, unsorted rows, a cloud far from the origin (30-40 mm parts at 1 mm pitch).

Cases that fail today because of defects outside this file are strict xfails with the reason: they
run every time and turn into failures (XPASS strict) once the defect is fixed, so the marker goes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import shapely

import freeseg_cad as fs
from freeseg_cad.constants import KINDS
from freeseg_cad.workpieces import sample_points, workpiece

NOISE_MM = 0.0035


def run(cloud, out: Path):
    """segment (no tool paths) and export; returns (result, manifest, points.csv as a DataFrame)."""
    res = fs.segment(cloud, toolpaths=False)
    res.export(out, report=False)
    man = json.loads((out / "manifest.json").read_text())
    table = pd.read_csv(out / "points.csv")
    return res, man, table


def check_tiling(res, man: dict, table: pd.DataFrame, pts: np.ndarray) -> None:
    """What every run must satisfy: the regions tile the surface, every point is in one region,
    points.csv is the input in input order."""
    n = len(pts)
    areas = np.array([r["area_mm2"] for r in man["regions"]])
    assert len(areas) == len(res.regions) >= 1
    assert areas.sum() == pytest.approx(man["surface_area_mm2"], rel=1e-9)
    assert (areas > 0).all()
    assert sum(r["points"] for r in man["regions"]) == n
    assert {r["kind"] for r in man["regions"]} <= set(KINDS)
    assert [r["id"] for r in man["regions"]] == [r.id for r in res.regions]
    assert len(table) == n
    np.testing.assert_allclose(table[["x", "y", "z"]].to_numpy(), pts, rtol=1e-12, atol=1e-12)
    assert set(table["region"]) <= {r.id for r in res.regions}
    assert man["input"]["points"] == n


def exact_area(wp, m: int = 601, within=None) -> float:
    """Surface area of the exact workpiece over its square (trapezoid rule on an m x m grid), or over
    the shapely polygon ``within`` (the midpoint rule on 2m x 2m cells inside it)."""
    if within is not None:
        n = 2 * m
        c = (np.arange(n) + 0.5) * (wp.size_mm / n)
        X, Y = np.meshgrid(c, c, indexing="ij")
        d = wp.derivatives(X, Y)
        dens = np.sqrt(1.0 + d["fx"] ** 2 + d["fy"] ** 2)
        return float(dens[shapely.contains_xy(within, X, Y)].sum() * (wp.size_mm / n) ** 2)
    g = np.linspace(0.0, wp.size_mm, m)
    X, Y = np.meshgrid(g, g, indexing="ij")
    d = wp.derivatives(X, Y)
    dens = np.sqrt(1.0 + d["fx"] ** 2 + d["fy"] ** 2)
    return float(np.trapezoid(np.trapezoid(dens, g, axis=1), g))


def grid(size_mm: float) -> np.ndarray:
    g = np.arange(0.0, size_mm + 0.5, 1.0)
    X, Y = np.meshgrid(g, g, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel()])


# -- planes -------------------------------------------------------------------------------------
@pytest.mark.parametrize("slope", [(0.0, 0.0), (0.3, -0.2)], ids=["flat_plate", "tilted_plane"])
def test_planes_are_one_convex_region(tmp_path, slope):
    """A plane (flat or tilted) is planar everywhere: reported convex, one region, the exact area."""
    xy = grid(30.0)
    rng = np.random.default_rng(4)
    z = 5.0 + slope[0] * xy[:, 0] + slope[1] * xy[:, 1] + rng.normal(0.0, NOISE_MM, len(xy))
    pts = np.column_stack([xy, z])
    res, man, table = run(pts, tmp_path / "out")
    check_tiling(res, man, table, pts)
    assert (res.kinds == 0).all()
    assert [r.kind for r in res.regions] == ["convex"]
    assert res.regions[0].purity == 1.0 and res.regions[0].points == len(pts)
    rmin = man["regions"][0]["min_radius_of_curvature_mm"]
    assert rmin is None or rmin > 1e4
    area = 900.0 * np.sqrt(1.0 + slope[0] ** 2 + slope[1] ** 2)
    assert man["surface_area_mm2"] == pytest.approx(area, rel=1e-6)
    assert man["fit"]["rms_deviation_mm"] < 2 * NOISE_MM
    assert (table["kind"] == "convex").all()


# -- holes --------------------------------------------------------------------------------------
HOLES = [
    pytest.param("bumps", (15.0, 15.0), 3.0, id="bumps_3mm_hole"),
    pytest.param("saddle", (15.0, 15.0), 2.5, id="saddle_2.5mm_hole"),
    pytest.param(
        "saddle",
        (18.0, 12.0),
        5.0,
        id="saddle_5mm_hole",
    ),
    # not peaks: the 30 mm peaks part curves up to ~0.9 /mm, and any hole of 15+ nodes hides more
    # than a smooth bridge can guess (2.3 mm: 0.07 mm off; 4 mm: 0.39 mm off): honest, but not a
    # defect of the fit
]


@pytest.mark.parametrize("name, centre, radius", HOLES)
def test_cloud_with_a_hole(tmp_path, name, centre, radius):
    """Missing nodes in a disc: the fit bridges the hole smoothly, the regions still tile the whole
    square (the hole included) and the kinds are the exact ones."""
    wp = workpiece(name, 30.0)
    full = sample_points(wp, pitch_mm=1.0, noise_mm=NOISE_MM, seed=0)
    keep = np.hypot(full[:, 0] - centre[0], full[:, 1] - centre[1]) > radius
    pts = full[keep]
    assert (~keep).sum() >= 15
    # the bridge over the hole: within 0.05 mm of the exact surface (cheap: fit only, before segmenting)
    fit = fs.fit_surface(pts)
    assert fit.layout == "grid_with_holes"
    t = np.linspace(0.0, 2 * np.pi, 72, endpoint=False)
    rr = np.linspace(0.0, radius, 8)[:, None]
    hx, hy = (centre[0] + rr * np.cos(t)).ravel(), (centre[1] + rr * np.sin(t)).ravel()
    gap = float(np.abs(fit.surface.height(hx, hy) - wp.height(hx, hy)).max())
    assert gap < 0.05, f"the fit misses the exact surface by {gap:.3g} mm inside the hole"
    res, man, table = run(pts, tmp_path / "out")
    check_tiling(res, man, table, pts)
    assert man["fit"]["layout"] == "grid_with_holes"
    outline = shapely.Polygon(man["outline"]["outer"], man["outline"]["holes"])
    # a gap of a few samples is bridged; a wider one is the part's hole, left out of the regions
    assert len(man["outline"]["holes"]) == (1 if radius >= 4.0 else 0)
    if man["outline"]["holes"]:
        hole = shapely.Polygon(man["outline"]["holes"][0])
        assert shapely.Point(centre).distance(hole.centroid) < 0.3
        assert np.pi * (radius - 1.0) ** 2 < hole.area < np.pi * (radius + 0.5) ** 2
    assert man["surface_area_mm2"] == pytest.approx(exact_area(wp, within=outline), rel=2e-3)
    exact = wp.kinds(pts[:, 0], pts[:, 1])
    assert np.mean(res.kinds == exact) >= 0.8


# -- probe misfires -----------------------------------------------------------------------------
MISFIRES = [
    pytest.param("peaks", 40.0, (174, 603, 1049, 1359), id="peaks40_four"),
    pytest.param("bumps", 40.0, (900,), id="bumps40_one"),
    pytest.param(
        "peaks",
        30.0,
        (100, 345, 600, 777),
        id="peaks30_four",
    ),
    pytest.param(
        "saddle",
        30.0,
        (100,),
        id="saddle30_one",
    ),
]


@pytest.mark.parametrize("name, size, where", MISFIRES)
def test_probe_misfires_are_reported(tmp_path, name, size, where):
    """A few points 0.5 mm high (probe misfires) are found, reported by index, left out of the fit,
    and do not change the kinds."""
    wp = workpiece(name, size)
    clean = sample_points(wp, pitch_mm=1.0, noise_mm=NOISE_MM, seed=0)
    idx = np.array(where)
    pts = clean.copy()
    pts[idx, 2] += 0.5
    res, man, table = run(pts, tmp_path / "out")
    check_tiling(res, man, table, pts)
    np.testing.assert_array_equal(res.fit.outliers, np.sort(idx))
    assert man["fit"]["outliers"] == len(idx)
    assert man["fit"]["outlier_indices"] == sorted(int(i) for i in idx)
    assert res.fit.max_deviation_mm < 0.03  # over the points used: the misfires are out
    ref = fs.analyse(clean)
    ok = np.ones(len(pts), bool)
    ok[idx] = False
    assert np.mean(res.kinds[ok] == ref.kinds[ok]) >= 0.99


# -- unsorted rows, far from the origin ---------------------------------------------------------
@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """peaks, 30 mm, 1 mm pitch, rows in grid order at the origin: the run the others compare with."""
    wp = workpiece("peaks", 30.0)
    pts = sample_points(wp, pitch_mm=1.0, noise_mm=NOISE_MM, seed=0)
    res, man, table = run(pts, tmp_path_factory.mktemp("ref") / "out")
    check_tiling(res, man, table, pts)
    assert np.mean(res.kinds == wp.kinds(pts[:, 0], pts[:, 1])) >= 0.85
    return wp, pts, res, man, table


def test_unsorted_rows(tmp_path, reference):
    """Shuffled rows: the same regions as sorted, points.csv in the shuffled input order."""
    wp, pts, ref, ref_man, ref_table = reference
    perm = np.random.default_rng(11).permutation(len(pts))
    res, man, table = run(pts[perm], tmp_path / "out")
    check_tiling(res, man, table, pts[perm])
    assert [r.kind for r in res.regions] == [r.kind for r in ref.regions]
    np.testing.assert_allclose(
        [r.area_mm2 for r in res.regions], [r.area_mm2 for r in ref.regions], rtol=1e-6
    )
    assert np.mean(res.kinds == ref.kinds[perm]) >= 0.999
    assert np.mean(table["region"].to_numpy() == ref_table["region"].to_numpy()[perm]) >= 0.99
    assert man["surface_area_mm2"] == pytest.approx(ref_man["surface_area_mm2"], rel=1e-9)


def test_far_from_the_origin(tmp_path, reference):
    """At a machine offset of (1500, -800, 300) mm: the same kinds and regions as at the origin."""
    wp, pts, ref, ref_man, _ = reference
    offset = np.array([1500.0, -800.0, 300.0])
    res, man, table = run(pts + offset, tmp_path / "out")
    check_tiling(res, man, table, pts + offset)
    u0, u1, v0, v1 = man["domain_uv"]
    assert (u0, u1, v0, v1) == pytest.approx((1500.0, 1530.0, -800.0, -770.0))
    assert np.mean(res.kinds == ref.kinds) >= 0.99
    assert np.mean(res.kinds == wp.kinds(pts[:, 0], pts[:, 1])) >= 0.85
    assert sorted(r.kind for r in res.regions) == sorted(r.kind for r in ref.regions)
    assert man["surface_area_mm2"] == pytest.approx(ref_man["surface_area_mm2"], rel=1e-5)
    assert man["fit"]["rms_deviation_mm"] == pytest.approx(ref_man["fit"]["rms_deviation_mm"], rel=0.05)
