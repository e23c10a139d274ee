"""The part's outline from its samples, against the exact outlines of the parametric parts."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from freeseg_cad.errors import InputError
from freeseg_cad.outline import Outline, box_outline, find_outline, outline_from_json
from freeseg_cad.workpieces import OUTLINES, PATTERNS, sample_points, workpiece, workpiece_outline


@functools.cache
def _found(pattern: str, outline: str, seed: int = 0):
    pts = sample_points(workpiece("paper"), pattern=pattern, outline=outline, seed=seed)
    return pts[:, :2].copy(), find_outline(pts[:, :2])


def _ccw(ring) -> bool:
    return shapely.LinearRing(ring).is_ccw


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("outline", OUTLINES)
def test_outline_matches_the_exact_part(pattern, outline):
    xy, got = _found(pattern, outline)
    exact = workpiece_outline("paper", outline)
    # the figure: within 1 % of the exact part's area, at the densities of the issue
    assert got.area_xy_mm2 == pytest.approx(exact.area_xy_mm2, rel=0.01)
    assert len(got.holes) == len(exact.holes)
    # where it lies: within a few spacings of the exact outline everywhere (reflex corners are cut
    # at about three spacings), and it misses no sample
    assert shapely.hausdorff_distance(got.polygon, exact.polygon) <= 4.5 * got.spacing_mm
    assert shapely.distance(got.polygon, shapely.points(xy)).max() <= 1e-9
    # simple, oriented rings of a few hundred vertices at most
    assert got.polygon.is_valid and _ccw(got.outer) and not any(_ccw(h) for h in got.holes)
    assert len(got.outer) <= 400 and all(len(h) <= 200 for h in got.holes)
    assert got.area_xy_mm2 == pytest.approx(got.polygon.area, rel=1e-12)
    assert not got.notices


def test_the_outermost_samples_are_not_the_edge():
    """Why the outline is pushed out: a concave hull through the outermost samples of a 1 mm grid
    disc loses over 1 % of its area; the found outline is within 0.2 %."""
    xy, got = _found("grid", "disc")
    exact = workpiece_outline("paper", "disc").area_xy_mm2
    hull = shapely.concave_hull(shapely.multipoints(xy), ratio=0.01)
    assert hull.area < 0.988 * exact
    assert got.area_xy_mm2 == pytest.approx(exact, rel=0.002)


@pytest.mark.parametrize("outline", ["disc", "holes"])
def test_scattered_areas_hold_across_seeds(outline):
    exact = workpiece_outline("paper", outline).area_xy_mm2
    errs = [_found("scattered", outline, seed)[1].area_xy_mm2 / exact - 1 for seed in range(1, 5)]
    assert max(abs(e) for e in errs) < 0.01


@pytest.mark.parametrize(
    "kw",
    [
        dict(size=100, pitch_mm=1.0, origin_mm=(0.0, 0.0, 0.0)),
        dict(size=40, pitch_mm=0.4, origin_mm=(250.0, -40.0, 12.0)),
        dict(size=100, pitch_mm=0.1, origin_mm=(-10.0, 3.5, 0.0)),
    ],
)
def test_a_square_grid_gives_exactly_its_rectangle(kw):
    pts = sample_points(workpiece("bumps", kw["size"]), pitch_mm=kw["pitch_mm"], origin_mm=kw["origin_mm"])
    got = find_outline(pts[:, :2])
    x0, y0 = pts[:, 0].min(), pts[:, 1].min()
    x1, y1 = pts[:, 0].max(), pts[:, 1].max()
    assert len(got.outer) == 4
    assert set(map(tuple, got.outer.tolist())) == {(x0, y0), (x1, y0), (x1, y1), (x0, y1)}
    assert got.area_xy_mm2 == (x1 - x0) * (y1 - y0)
    assert got.holes == () and not got.notices


def test_json_round_trip_and_box():
    _, got = _found("rings", "holes")
    d = got.to_json()
    assert set(d) == {"outer", "holes", "area_xy_mm2"}
    assert len(d["holes"]) == 2 and all(len(p) == 2 for p in d["outer"])
    back = outline_from_json(d)
    assert back.polygon.equals_exact(got.polygon, tolerance=1e-12)
    assert back.area_xy_mm2 == pytest.approx(got.area_xy_mm2, rel=1e-12)
    b = box_outline(0.0, 20.0, -5.0, 5.0)
    assert b.area_xy_mm2 == 200.0 and b.bounds == (0.0, 20.0, -5.0, 5.0) and _ccw(b.outer)
    assert b.contains([[0.0, 0.0], [20.0, 5.0], [21.0, 0.0]]).tolist() == [True, True, False]
    with pytest.raises(InputError, match="outline"):
        outline_from_json({"outer": [[0, 0], [1, 1], [1, 0], [0, 1]], "holes": []})  # a bow tie


def test_from_polygon_orients_its_rings():
    cw_outer = [(0, 0), (0, 10), (10, 10), (10, 0)]
    ccw_hole = [(4, 4), (6, 4), (6, 6), (4, 6)]
    o = Outline.from_polygon(Polygon(cw_outer, [ccw_hole]))
    assert _ccw(o.outer) and not _ccw(o.holes[0]) and o.area_xy_mm2 == 96.0


def _plate(pitch=1.0):
    return sample_points(workpiece("paper"), pitch_mm=pitch)[:, :2]


def test_many_and_small_holes_are_noticed():
    xy = _plate()
    keep = np.ones(len(xy), bool)
    for cx, cy in [(20, 20), (50, 20), (80, 20), (20, 70), (50, 70), (80, 70)]:
        keep &= np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) > 4.0
    got = find_outline(xy[keep])
    assert len(got.holes) == 6
    codes = [n.code for n in got.notices]
    assert codes == ["outline_many_holes", "outline_small_holes"]
    assert "6 holes" in got.notices[0].message and "--outline box" in got.notices[0].message
    # the holes' area comes out right too (each an 8 mm circle)
    assert got.area_xy_mm2 == pytest.approx(1e4 - 6 * np.pi * 16, rel=0.003)


def test_stray_samples_and_separate_pieces_are_noticed():
    xy = _plate()
    piece = np.array([[150, 150], [151, 150], [150, 151], [151, 151], [150.5, 150.5]], float)
    got = find_outline(np.vstack([xy, piece, [[130.0, 10.0]]]))
    assert [n.code for n in got.notices] == ["outline_pieces", "outline_stray_samples"]
    assert "2 separate pieces" in got.notices[0].message
    assert "1 samples" in got.notices[1].message
    # the plate without the rest; the box now reaches the strays, so the plate's far sides lie half
    # a pitch beyond its last rows (as for any side that is not the samples' bounding box)
    assert got.area_xy_mm2 == pytest.approx(100.5**2, rel=1e-3)


def test_narrow_gaps_are_bridged_wide_ones_are_holes():
    xy = _plate()
    strip = xy[(xy[:, 1] < 40) | (xy[:, 1] > 43)]  # 3 rows missing: bridged, no hole
    assert find_outline(strip).holes == ()
    gap = xy[np.hypot(xy[:, 0] - 50, xy[:, 1] - 50) > 6.0]  # a 12 mm gap: a hole
    got = find_outline(gap)
    assert len(got.holes) == 1
    assert Polygon(got.holes[0]).area == pytest.approx(np.pi * 36, rel=0.08)


@pytest.mark.parametrize(
    "bad,match",
    [
        (np.zeros((2, 2)), "at least 3"),
        (np.column_stack([np.arange(10.0), np.zeros(10)]), "at least 3 samples that span an area"),
        (np.column_stack([np.arange(10.0), 2 * np.arange(10.0)]), "on a line"),
        (np.array([[0.0, 0.0], [1.0, np.nan], [0.0, 1.0], [1.0, 1.0]]), "finite"),
        (np.zeros(6), r"\(n, 2\)"),
    ],
)
def test_bad_samples_are_input_errors(bad, match):
    with pytest.raises(InputError, match=match):
        find_outline(bad)


def test_clip_box_and_binning():
    xy, full = _found("lines", "disc")
    # binned to 30 000 sites by default (314 228 samples); a finer binning agrees within 0.2 %
    fine = find_outline(xy, max_sites=80_000)
    assert fine.area_xy_mm2 == pytest.approx(full.area_xy_mm2, rel=0.002)
    half = find_outline(xy, clip_box=(0.0, 50.0, 0.0, 100.0))
    assert half.bounds[1] == 50.0
    assert half.area_xy_mm2 == pytest.approx(np.pi * 2500 / 2, rel=0.01)
