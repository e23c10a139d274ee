"""The segmentation stage (freeseg_cad.regions.segment_surface): tiling, regions, properties.

Surfaces are cubic interpolating splines of exact heights (the fitter is tested elsewhere); the
kinds and k1 come either from the exact workpiece or from the spline's own curvature.
"""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.interpolate import RectBivariateSpline
from scipy.spatial import cKDTree

from freeseg_cad.constants import KINDS
from freeseg_cad.curvature import classify, planar_curvature, surface_curvature
from freeseg_cad.errors import InputError
from freeseg_cad.occ.surface import face_area
from freeseg_cad.occ.trim import tiling_report
from freeseg_cad.regions import segment_surface, surface_area
from freeseg_cad.surface import BSplineSurface
from freeseg_cad.workpieces import gaussian, workpiece


def surface_of(f, domain, n=61) -> BSplineSurface:
    u0, u1, v0, v1 = domain
    x, y = np.linspace(u0, u1, n), np.linspace(v0, v1, n)
    X, Y = np.meshgrid(x, y, indexing="ij")
    spl = RectBivariateSpline(x, y, f(X, Y), kx=3, ky=3, s=0)
    tx, ty, c = spl.tck
    return BSplineSurface.from_heights(tx, ty, 3, 3, c.reshape(len(tx) - 4, len(ty) - 4))


def kinds_of(surf: BSplineSurface, uv: np.ndarray):
    u0, u1, v0, v1 = surf.domain
    c = surface_curvature(surf, uv[:, 0], uv[:, 1])
    return classify(c, planar_k=planar_curvature(np.hypot(u1 - u0, v1 - v0))), c.k1


def grid_points(domain, m):
    u0, u1, v0, v1 = domain
    U, V = np.meshgrid(np.linspace(u0, u1, m), np.linspace(v0, v1, m), indexing="ij")
    return np.column_stack([U.ravel(), V.ravel()])


def point_in_rings(pts, rings):
    inside = np.zeros(len(pts), bool)
    x, y = pts[:, 0], pts[:, 1]
    for ring in rings:
        for (x1, y1), (x2, y2) in zip(ring, np.roll(ring, -1, axis=0), strict=True):
            crosses = (y1 > y) != (y2 > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                xi = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            inside ^= crosses & (x < xi)
    return inside


def check_segmentation(seg, surf, uv, kinds, k1, *, tiling=True):
    """Everything a Segmentation promises, recomputed from scratch."""
    n = len(uv)
    R = len(seg.regions)
    pr = seg.point_region
    assert pr.shape == (n,) and pr.min() >= 0 and pr.max() < R
    # the Voronoi property and locate()
    _, near = cKDTree(seg.sites_uv).query(uv)
    np.testing.assert_array_equal(pr, seg.site_region[near])
    np.testing.assert_array_equal(seg.locate(uv), pr)
    counts = np.bincount(pr, minlength=R)
    # ids, order, kinds of sites, counts, purity, minimum radius
    assert [r.id for r in seg.regions] == [f"R{i + 1:0{max(2, len(str(R)))}d}" for i in range(R)]
    assert [r.kind_code for r in seg.regions] == sorted(r.kind_code for r in seg.regions)
    region_kind = np.array([r.kind_code for r in seg.regions])
    np.testing.assert_array_equal(seg.site_kind, region_kind[seg.site_region])
    for i, r in enumerate(seg.regions):
        assert r.points == counts[i]
        np.testing.assert_array_equal(np.sort(r.site_indices), np.flatnonzero(seg.site_region == i))
        own = pr == i
        if r.points:
            assert r.purity == pytest.approx(np.mean(kinds[own] == r.kind_code))
            kmax = k1[own].max()
            assert r.min_radius_of_curvature_mm == (pytest.approx(1 / kmax) if kmax > 1e-9 else None)
        else:
            assert r.purity == 1.0 and r.min_radius_of_curvature_mm is None
    assert seg.purity == pytest.approx(np.mean(kinds == region_kind[pr]))
    # areas: sum to the surface, and to the independent tensor-rule area of the whole surface
    areas = np.array([r.area_mm2 for r in seg.regions])
    assert (areas > 0).all()
    # two different quadratures (edge line integrals, tensor rule): ~1e-14 on the workpieces,
    # ~1e-9 on steep bumps over coarse knot spans; BRepGProp at tol 1e-9 is good to ~1e-8
    assert areas.sum() == pytest.approx(seg.parent_area_mm2, rel=1e-8)
    assert seg.parent_area_mm2 == pytest.approx(surface_area(surf), rel=1e-12)
    # cells (outer + holes) are the regions in uv, and tile the domain
    u0, u1, v0, v1 = surf.domain
    from freeseg_cad.boundary import ring_area

    uv_area = sum(ring_area(o) + sum(ring_area(h) for h in holes) for o, holes in seg.cells)
    assert uv_area == pytest.approx((u1 - u0) * (v1 - v0), rel=1e-12)
    # every point lies in exactly one region's cell polygons, the one point_region names
    inner = np.flatnonzero(
        (uv[:, 0] > u0 + 1e-9) & (uv[:, 0] < u1 - 1e-9) & (uv[:, 1] > v0 + 1e-9) & (uv[:, 1] < v1 - 1e-9)
    )
    sample = np.random.default_rng(0).choice(inner, size=min(len(inner), 400), replace=False)
    hits = np.array([point_in_rings(uv[sample], seg.partition.rings(i)) for i in range(R)])
    if len(sample):
        # a point on an edge (two sites equally near: symmetric clouds) may count twice or never
        d2, _ = cKDTree(seg.sites_uv).query(uv[sample], k=min(2, len(seg.sites_uv)))
        tie = (d2[:, 1] - d2[:, 0] < 1e-7 * (u1 - u0)) if d2.ndim == 2 else np.zeros(len(sample), bool)
        on_edge = (hits.sum(axis=0) != 1) | tie
        assert (hits.sum(axis=0) != 1)[~tie].mean() <= 0.01 if (~tie).any() else True
        np.testing.assert_array_equal(hits.argmax(axis=0)[~on_edge], pr[sample][~on_edge])
    # memberships of the fuzzy c-means fits sum to 1 per sample
    for _kind, (idx, U) in seg.memberships.items():
        if U.size:
            assert U.shape == (len(idx), U.shape[1])
            np.testing.assert_allclose(U.sum(axis=1), 1.0, atol=1e-9)
    if tiling:
        # validity and sewing; the areas were checked above (and against BRepGProp elsewhere)
        rep = tiling_report([r.face for r in seg.regions], seg.parent_face, areas=False)
        assert rep.ok, rep
    return areas


# -- the workpieces ---------------------------------------------------------------------------


@functools.cache
def _workpiece_case(name: str):
    wp = workpiece(name)
    surf = surface_of(wp.height, (0, 100, 0, 100), n=81)
    uv = grid_points(surf.domain, 91)
    kinds = wp.kinds(uv[:, 0], uv[:, 1])
    k1 = wp.curvature(uv[:, 0], uv[:, 1]).k1
    return name, surf, uv, kinds, k1


@pytest.fixture(params=["bumps", "paper"])
def wp_case(request):
    """A workpiece's spline, a 91 x 91 point grid and the exact kinds and k1 there."""
    return _workpiece_case(request.param)


def test_workpieces_both_modes(wp_case):
    name, surf, uv, kinds, k1 = wp_case
    paper = segment_surface(surf, uv, kinds, k1, boundary="paper")
    refined = segment_surface(surf, uv, kinds, k1)
    assert refined.boundary_mode == "refined" and paper.boundary_mode == "paper"
    check_segmentation(paper, surf, uv, kinds, k1)
    check_segmentation(refined, surf, uv, kinds, k1)
    # the paper's mode: one region per cluster site, of that site's kind
    assert len(paper.regions) == len(paper.sites_uv) == len(paper.cluster_sites_uv)
    # refined follows the kinds far more closely, with few regions
    assert refined.purity > 0.95 and refined.purity > paper.purity + 0.2
    assert len(refined.regions) <= 30
    # the sharpest concave spot (paper: r ~1.5 mm) is in a region whose minimum radius says so
    kmax = k1.max()
    rmin = min(r.min_radius_of_curvature_mm or np.inf for r in refined.regions)
    assert rmin == pytest.approx(1 / kmax)
    # cluster report is JSON-ready
    json.dumps(refined.cluster_report)
    assert {c["kind"] for c in refined.cluster_report} == {KINDS[k] for k in np.unique(kinds)}


def test_areas_agree_with_opencascade():
    # one workpiece: BRepGProp takes seconds per refined face
    name, surf, uv, kinds, k1 = _workpiece_case("bumps")
    seg = segment_surface(surf, uv, kinds, k1)
    occ = np.array([face_area(r.face) for r in seg.regions])
    np.testing.assert_allclose([r.area_mm2 for r in seg.regions], occ, rtol=1e-7)
    assert seg.parent_area_mm2 == pytest.approx(face_area(seg.parent_face), rel=1e-7)


def test_outdir_passes_the_project_checker(tmp_path):
    """Regions written the way docs/format.md lays out OUTDIR pass the checker's region and tiling checks."""
    name, surf, uv, kinds, k1 = _workpiece_case("paper")
    # a coarser cloud: fewer boundary edges, so the checker's BRepGProp areas take seconds, not tens
    keep = (np.round(uv / (100 / 90)) % 2 == 0).all(axis=1)
    uv, kinds, k1 = uv[keep], kinds[keep], k1[keep]
    seg = segment_surface(surf, uv, kinds, k1)
    out = tmp_path / "out"
    (out / "regions").mkdir(parents=True)
    entries = []
    for r in seg.regions:
        r.face.exportStep(str(out / "regions" / f"{r.id}.step"))
        entries.append({"id": r.id, "kind": r.kind, "step": f"regions/{r.id}.step", "area_mm2": r.area_mm2,
                        "points": r.points, "purity": r.purity})  # fmt: skip
    manifest = {"format": "freeseg-manifest", "version": 1, "surface_area_mm2": seg.parent_area_mm2,
                "domain_uv": list(surf.domain), "regions": entries}  # fmt: skip
    (out / "manifest.json").write_text(json.dumps(manifest))
    ids = np.array([r.id for r in seg.regions])[seg.point_region]
    lines = ["x,y,region"] + [f"{x},{y},{i}" for (x, y), i in zip(uv, ids, strict=True)]
    (out / "points.csv").write_text("\n".join(lines) + "\n")
    from freeseg_cad.check import _check_regions, _check_tiling
    from freeseg_cad.manifest import read_manifest

    man = read_manifest(out)
    faces_of, figures = {}, {}
    regions = [
        p
        for p in _check_regions(out, man, faces_of)
        if "attribute" not in p and "colour" not in p and "STEP names" not in p
    ]
    assert regions == [] and _check_tiling(man, faces_of, figures) == []
    assert figures["free_edges"] > 0 and figures["free_edges_inside"] == 0 and figures["multiple_edges"] == 0


# -- unusual but valid clouds -----------------------------------------------------------------


@pytest.mark.parametrize("mode", ["refined", "paper"])
def test_flat_plate_is_one_region(mode):
    dom = (10.0, 70.0, -5.0, 35.0)
    surf = surface_of(lambda x, y: 0 * x + 4.0, dom, n=21)
    uv = grid_points(dom, 50)
    kinds, k1 = kinds_of(surf, uv)
    assert (kinds == 0).all()
    seg = segment_surface(surf, uv, kinds, k1, boundary=mode)
    assert len(seg.regions) == 1
    (r,) = seg.regions
    assert r.kind == "convex" and r.points == len(uv) and r.purity == 1.0
    assert r.min_radius_of_curvature_mm is None
    assert r.area_mm2 == pytest.approx(60 * 40, rel=1e-12)
    check_segmentation(seg, surf, uv, kinds, k1)


def test_tilted_plane_area_is_exact():
    dom = (0.0, 80.0, 0.0, 50.0)
    surf = surface_of(lambda x, y: 0.3 * x - 0.2 * y + 7, dom, n=21)
    uv = np.random.default_rng(2).uniform([0, 0], [80, 50], (3000, 2))
    kinds, k1 = kinds_of(surf, uv)
    seg = segment_surface(surf, uv, kinds, k1)
    assert len(seg.regions) == 1 and seg.regions[0].kind == "convex"
    assert seg.regions[0].area_mm2 == pytest.approx(80 * 50 * np.sqrt(1 + 0.09 + 0.04), rel=1e-12)
    check_segmentation(seg, surf, uv, kinds, k1)


def test_unchecked_faces_are_the_same_faces():
    name, surf, uv, kinds, k1 = _workpiece_case("bumps")
    a = segment_surface(surf, uv, kinds, k1)
    b = segment_surface(surf, uv, kinds, k1, check_faces=False)
    assert [r.area_mm2 for r in a.regions] == [r.area_mm2 for r in b.regions]
    rep = tiling_report([r.face for r in b.regions], b.parent_face, areas=False)
    assert rep.ok and rep.n_valid == len(b.regions)


def test_cloud_with_a_hole_still_tiles_the_surface():
    wp = workpiece("bumps")
    surf = surface_of(wp.height, (0, 100, 0, 100), n=61)
    uv = grid_points(surf.domain, 90)
    uv = uv[np.hypot(uv[:, 0] - 50, uv[:, 1] - 50) > 15]  # no points in a 30 mm disc
    kinds, k1 = kinds_of(surf, uv)
    for mode in ("refined", "paper"):
        seg = segment_surface(surf, uv, kinds, k1, boundary=mode)
        check_segmentation(seg, surf, uv, kinds, k1)
        assert seg.regions  # the hole is covered by the regions around it
        centre = seg.locate(np.array([[50.0, 50.0]]))
        assert 0 <= centre[0] < len(seg.regions)


def test_tiny_regions_are_merged_and_keep_their_curvature():
    surf = surface_of(lambda x, y: 0 * x, (0, 100, 0, 100), n=11)
    uv = grid_points(surf.domain, 201)  # 0.5 mm pitch
    kinds = np.zeros(len(uv), np.int8)
    k1 = np.zeros(len(uv))
    speck = np.hypot(uv[:, 0] - 30, uv[:, 1] - 30) < 1.6  # ~8 mm^2: under 1e-3 of the domain
    patch = np.hypot(uv[:, 0] - 70, uv[:, 1] - 60) < 6.0  # ~113 mm^2: a region of its own
    kinds[speck | patch] = 1
    k1[speck] = 0.5  # a sharp concave spot: radius 2 mm
    k1[patch] = 0.05
    seg = segment_surface(surf, uv, kinds, k1, min_region_share=1e-3)
    assert seg.merged_regions >= 1
    assert [r.kind for r in seg.regions] == ["convex", "concave"]
    convex, concave = seg.regions
    # the speck's points now count against the convex region's purity, and its radius holds
    assert seg.point_region[speck].tolist() == [0] * int(speck.sum())
    assert convex.purity < 1.0
    assert convex.min_radius_of_curvature_mm == pytest.approx(2.0)
    assert concave.min_radius_of_curvature_mm == pytest.approx(20.0)
    # points 0.5 mm apart place a 6 mm circle only to +-0.25 mm: +-8 % of its area
    assert concave.area_mm2 == pytest.approx(np.pi * 36, rel=0.08)
    check_segmentation(seg, surf, uv, kinds, k1)
    # without the merge thresholds the speck is a region of its own
    keep = segment_surface(surf, uv, kinds, k1, min_region_share=0.0, min_region_points=0, harmless_share=0)
    assert len(keep.regions) == 3 and keep.merged_regions == 0


def test_small_gentle_specks_go_small_sharp_pits_stay():
    surf = surface_of(lambda x, y: 0 * x, (0, 100, 0, 100), n=11)
    uv = grid_points(surf.domain, 201)  # 0.5 mm pitch
    kinds = np.zeros(len(uv), np.int8)
    k1 = np.full(len(uv), 1 / 500)  # the plate: radius 500 mm
    gentle = np.hypot(uv[:, 0] - 30, uv[:, 1] - 30) < 4.0  # ~50 mm^2 of saddle flicker, R 400 mm
    pit = np.hypot(uv[:, 0] - 70, uv[:, 1] - 60) < 4.0  # the same size, but R 2 mm
    flicker = np.random.default_rng(0).random(len(uv)) < 0.7  # 70 % saddle, 30 % convex
    kinds[gentle & flicker] = 2
    kinds[pit] = 1
    k1[gentle] = 1 / 400
    k1[pit] = 0.5
    seg = segment_surface(surf, uv, kinds, k1)
    assert [r.kind for r in seg.regions] == ["convex", "concave"]
    assert seg.merged_regions >= 1
    plate, pit_region = seg.regions
    assert pit_region.min_radius_of_curvature_mm == pytest.approx(2.0)
    assert (seg.point_region[gentle] == 0).all()
    check_segmentation(seg, surf, uv, kinds, k1)
    # a small sharply curved region stays (radius 10 mm, under a quarter of the part)
    k1[gentle] = 1 / 10
    assert len(segment_surface(surf, uv, kinds, k1).regions) == 3
    # and so does a clean (pure) one, however gentle
    k1[gentle] = 1 / 400
    clean = kinds.copy()
    clean[gentle] = 2
    assert len(segment_surface(surf, uv, clean, k1).regions) == 3
    # and a gentle one stays where the merge would shrink its neighbour's radius by over 20 %
    # (curvature rising inside the speck only, so that no rim point lends it to the plate)
    k1[gentle] = 1 / 500
    k1[np.hypot(uv[:, 0] - 30, uv[:, 1] - 30) < 2.5] = 1 / 30
    k1[pit] = 1 / 500
    seg = segment_surface(surf, uv, kinds, k1)
    assert [r.kind for r in seg.regions] == ["convex", "concave", "saddle"]


DEGENERATE = {
    "one point": np.array([[37.0, 61.0]]),
    "one point fifty times": np.tile([[30.0, 40.0]], (50, 1)),
    "points on a line": np.column_stack([np.linspace(0, 100, 500), np.full(500, 50.0)]),
    "points in one corner": np.random.default_rng(0).uniform(0, 5, (300, 2)),
    "points on the boundary only": np.array(
        [[0, 0], [100, 100], [0, 100], [100, 0], [50, 0], [0, 50]], float
    ),
}


@pytest.mark.parametrize("name", list(DEGENERATE))
def test_degenerate_clouds_still_tile(name):
    surf = surface_of(workpiece("paper").height, (0, 100, 0, 100), n=41)
    uv = DEGENERATE[name]
    kinds, k1 = kinds_of(surf, uv)
    for mode in ("refined", "paper"):
        seg = segment_surface(surf, uv, kinds, k1, boundary=mode)
        check_segmentation(seg, surf, uv, kinds, k1)


def test_explicit_cluster_count_in_the_paper_mode():
    wp = workpiece("peaks")
    surf = surface_of(wp.height, (0, 100, 0, 100), n=61)
    uv = grid_points(surf.domain, 70)
    kinds, k1 = kinds_of(surf, uv)
    seg = segment_surface(surf, uv, kinds, k1, boundary="paper", clusters=3)
    for c in seg.cluster_report:
        if c["samples"]:
            assert c["clusters"] == 3 and c["validity"] == {}
    fits = {kc.kind: kc for kc in seg.cluster_fits}
    n_sites = sum(len(kc.sites_uv) for kc in fits.values())
    assert len(seg.regions) == n_sites == len(seg.sites_uv)
    check_segmentation(seg, surf, uv, kinds, k1, tiling=False)


def test_deterministic_for_a_seed():
    wp = workpiece("paper")
    surf = surface_of(wp.height, (0, 100, 0, 100), n=61)
    uv = np.random.default_rng(7).uniform(0, 100, (3000, 2))
    kinds, k1 = kinds_of(surf, uv)
    for mode in ("paper", "refined"):
        a = segment_surface(surf, uv, kinds, k1, boundary=mode, seed=5)
        b = segment_surface(surf, uv, kinds, k1, boundary=mode, seed=5)
        np.testing.assert_array_equal(a.point_region, b.point_region)
        np.testing.assert_array_equal(a.sites_uv, b.sites_uv)
        assert [(r.id, r.kind, r.area_mm2) for r in a.regions] == [
            (r.id, r.kind, r.area_mm2) for r in b.regions
        ]


def test_bad_input():
    surf = surface_of(lambda x, y: 0 * x, (0, 10, 0, 10), n=11)
    uv = grid_points(surf.domain, 10)
    k = np.zeros(len(uv), np.int8)
    k1 = np.zeros(len(uv))
    with pytest.raises(InputError):
        segment_surface(surf, uv[:0], k[:0], k1[:0])
    with pytest.raises(ValueError, match="outside"):
        segment_surface(surf, uv + 20, k, k1)
    with pytest.raises(ValueError, match="codes"):
        segment_surface(surf, uv, k + 5, k1)
    with pytest.raises(ValueError, match="boundary"):
        segment_surface(surf, uv, k, k1, boundary="voronoi")
    with pytest.raises(ValueError):
        segment_surface(surf, uv, k[:-1], k1)
    with pytest.raises(ValueError, match="clusters"):
        segment_surface(surf, uv, k, k1, clusters=0)


# -- properties on random smooth surfaces ------------------------------------------------------


@st.composite
def smooth_surfaces(draw):
    u0 = draw(st.floats(-200, 200))
    v0 = draw(st.floats(-200, 200))
    w = draw(st.floats(30, 120))
    h = draw(st.floats(30, 120))
    terms = []
    for _ in range(draw(st.integers(1, 5))):
        cx = draw(st.floats(u0, u0 + w))
        cy = draw(st.floats(v0, v0 + h))
        amp = draw(st.floats(-8, 8))
        sigma = draw(st.floats(0.08, 0.3)) * min(w, h)
        terms.append(gaussian(cx, cy, amp, sigma))
    tilt = draw(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)))
    return (u0, u0 + w, v0, v0 + h), tuple(terms), tilt


def height_fn(terms, tilt):
    def f(x, y):
        z = tilt[0] * x + tilt[1] * y
        for t in terms:
            z = z + t.derivatives(x, y)["f"]
        return z

    return f


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    case=smooth_surfaces(),
    n=st.integers(300, 4000),
    mode=st.sampled_from(["refined", "paper"]),
    clusters=st.sampled_from(["auto", 1, 3]),
    seed=st.integers(0, 2**16),
)
def test_property_regions_tile_random_surfaces(case, n, mode, clusters, seed):
    domain, terms, tilt = case
    surf = surface_of(height_fn(terms, tilt), domain, n=41)
    u0, u1, v0, v1 = domain
    uv = np.random.default_rng(seed).uniform([u0, v0], [u1, v1], (n, 2))
    kinds, k1 = kinds_of(surf, uv)
    seg = segment_surface(surf, uv, kinds, k1, boundary=mode, clusters=clusters, seed=seed)
    check_segmentation(seg, surf, uv, kinds, k1)
    # areas by the line integrals agree with the faces OpenCascade built (a few faces suffice)
    for r in seg.regions[:3]:
        assert r.area_mm2 == pytest.approx(face_area(r.face), rel=1e-6)


@settings(max_examples=6, deadline=None)
@given(
    case=smooth_surfaces(),
    angle=st.floats(0, 2 * np.pi),
    shift=st.tuples(st.floats(-300, 300), st.floats(-300, 300), st.floats(-50, 50)),
)
def test_property_kinds_unchanged_by_translation_and_rotation_about_z(case, angle, shift):
    domain, terms, tilt = case
    f = height_fn(terms, tilt)
    u0, u1, v0, v1 = domain
    w, h = u1 - u0, v1 - v0
    # points well inside the domain (the splines' ends are the least accurate)
    rng = np.random.default_rng(0)
    p = rng.uniform([u0 + 0.1 * w, v0 + 0.1 * h], [u1 - 0.1 * w, v1 - 0.1 * h], (2000, 2))
    n_grid = int(np.clip(max(w, h) / 0.5, 81, 241))
    surf = surface_of(f, domain, n=n_grid)
    diag = np.hypot(w, h)
    c0 = surface_curvature(surf, p[:, 0], p[:, 1])
    k0 = classify(c0, planar_k=planar_curvature(diag))

    # translated copy: same heights on a shifted grid (and z shifted)
    dx, dy, dz = shift
    moved = surface_of(lambda x, y: f(x - dx, y - dy) + dz, (u0 + dx, u1 + dx, v0 + dy, v1 + dy), n=n_grid)
    ct = surface_curvature(moved, p[:, 0] + dx, p[:, 1] + dy)
    kt = classify(ct, planar_k=planar_curvature(diag))
    assert np.mean(kt == k0) > 0.999

    # rotated copy about z: heights g(q) = f(R^-1 q) on the rotated domain's bounding box
    c, s = np.cos(angle), np.sin(angle)
    centre = np.array([(u0 + u1) / 2, (v0 + v1) / 2])

    def g(x, y):
        xr = c * (x - centre[0]) + s * (y - centre[1]) + centre[0]
        yr = -s * (x - centre[0]) + c * (y - centre[1]) + centre[1]
        return f(xr, yr)

    corners = np.array([[u0, v0], [u1, v0], [u0, v1], [u1, v1]]) - centre
    rot = corners @ np.array([[c, s], [-s, c]]) + centre
    dom_r = (rot[:, 0].min(), rot[:, 0].max(), rot[:, 1].min(), rot[:, 1].max())
    spun = surface_of(g, dom_r, n=int(n_grid * 1.42))
    q = (p - centre) @ np.array([[c, s], [-s, c]]) + centre
    cr = surface_curvature(spun, q[:, 0], q[:, 1])
    kr = classify(cr, planar_k=planar_curvature(diag))
    # K and H are invariants: equal up to the two splines' interpolation error
    scale = np.abs(c0.H).max() + 1e-9
    assert np.abs(cr.H - c0.H).max() < 0.05 * scale
    # kinds agree except where the exact classification is on a knife edge
    margin = np.minimum(np.abs(c0.K) / (np.abs(c0.K).max() + 1e-12), np.abs(c0.H) / scale)
    clear = margin > 0.05
    if clear.any():
        assert (kr[clear] == k0[clear]).mean() > 0.995
    assert np.mean(kr == k0) > 0.97
