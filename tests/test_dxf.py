"""DXF containment boundaries: written with ezdxf, read back with ezdxf, areas against shapely and
against closed forms; the real partition of a segmented workpiece tiles its xy domain."""

from __future__ import annotations

import math

import ezdxf
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst
from shapely.geometry import Polygon

from freeseg_cad.constants import KIND_COLOURS
from freeseg_cad.dxf import read_region_dxf, write_region_dxf

SQUARE = [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)]
HOLE = [(10.0, 10.0), (10.0, 40.0), (30.0, 40.0), (30.0, 10.0)]  # 20 x 30
HOLE2 = [(60.0, 60.0), (70.0, 60.0), (70.0, 70.0), (60.0, 70.0)]  # 10 x 10, counter-clockwise on purpose


def _signed_area(ring) -> float:
    x, y = np.asarray(ring, float).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_square_with_holes_closed_form(tmp_path):
    path = tmp_path / "R07.dxf"
    area = write_region_dxf(path, "R07", SQUARE[::-1], [HOLE, HOLE2], rgb=KIND_COLOURS["concave"])
    assert area == pytest.approx(100 * 100 - 20 * 30 - 10 * 10, rel=1e-15)
    doc = ezdxf.readfile(path)
    assert doc.header["$INSUNITS"] == 4 and doc.header["$MEASUREMENT"] == 1
    assert doc.dxfversion == "AC1024"  # R2010
    auditor = doc.audit()
    assert not auditor.has_errors, [str(e) for e in auditor.errors]
    lines = list(doc.modelspace().query("LWPOLYLINE"))
    assert len(lines) == 3 and len(doc.modelspace()) == 3
    assert all(e.closed and e.dxf.layer == "R07" for e in lines)
    assert doc.layers.get("R07").rgb == (230, 159, 0)  # #E69F00
    rings = [np.array(list(e.get_points("xy"))) for e in lines]
    assert [len(r) for r in rings] == [4, 4, 4]  # the first point is not repeated
    assert _signed_area(rings[0]) == pytest.approx(10000.0)  # outer counter-clockwise
    assert _signed_area(rings[1]) == pytest.approx(-600.0)
    assert _signed_area(rings[2]) == pytest.approx(-100.0)  # given counter-clockwise, written clockwise
    back = read_region_dxf(path)
    assert back.layer == "R07" and back.units == 4 and back.closed and len(back.holes) == 2
    assert back.area_xy_mm2 == pytest.approx(area, rel=1e-12)


def test_the_dxf_job_returns_the_files_and_writes_nothing(tmp_path, monkeypatch):
    """The job a worker runs (export.region_dxf_files): the files' bytes by OUTDIR name, at the
    program zero, read back as the rings given; nothing written in the current folder."""
    from freeseg_cad.export import region_dxf_files

    monkeypatch.chdir(tmp_path)
    zero = (10.0, 20.0, 5.0)
    files = region_dxf_files(["R01", "R02"], ["convex", "saddle"], [(SQUARE, [HOLE]), (HOLE2, [])], zero)
    assert list(files) == ["boundaries/R01.dxf", "boundaries/R02.dxf"] and not any(tmp_path.iterdir())
    for name, data in files.items():
        (tmp_path / name.split("/")[1]).write_bytes(data)
    one, two = read_region_dxf(tmp_path / "R01.dxf"), read_region_dxf(tmp_path / "R02.dxf")
    assert one.layer == "R01" and len(one.holes) == 1 and two.layer == "R02" and not two.holes
    assert one.area_xy_mm2 == pytest.approx(100 * 100 - 20 * 30, rel=1e-12)
    assert np.asarray(two.outer).min(axis=0) == pytest.approx([50.0, 40.0])  # HOLE2 at (60, 60) - zero
    assert ezdxf.readfile(tmp_path / "R02.dxf").layers.get("R02").rgb == tuple(
        int(round(255 * c)) for c in KIND_COLOURS["saddle"]
    )


def _star(n: int, seed: int, r0: float):
    """A star-shaped (hence simple) polygon around (50, 50): radii in [r0, 40] mm."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 2 * np.pi, n))
    t = t[np.r_[True, np.diff(t) > 1e-6]]
    r = rng.uniform(r0, 40.0, len(t))
    return np.c_[50 + r * np.cos(t), 50 + r * np.sin(t)]


@settings(max_examples=40, deadline=None)
@given(n=hst.integers(3, 400), seed=hst.integers(0, 2**31), hole=hst.booleans())
def test_area_matches_the_polygons_read_back(tmp_path_factory, n, seed, hole):
    outer = _star(n, seed, 10.0)
    t = np.linspace(0, 2 * np.pi, 17)[:-1]
    holes = [50 + 4.0 * np.c_[np.cos(t), np.sin(t)]] if hole else []
    if len(np.unique(outer, axis=0)) < 3 or not Polygon(outer, holes).is_valid:
        return
    path = tmp_path_factory.mktemp("dxf") / "R01.dxf"
    area = write_region_dxf(path, "R01", outer, holes)
    assert area == pytest.approx(Polygon(outer, holes).area, rel=1e-12)
    back = read_region_dxf(path)
    assert back.closed and len(back.holes) == len(holes)
    assert abs(back.area_xy_mm2 - area) <= 1e-6 * area  # the manifest's figure is the file's
    assert np.array_equal(np.unique(back.outer, axis=0), np.unique(outer, axis=0))  # coordinates exact


def test_repeated_points_are_dropped(tmp_path):
    ring = SQUARE + [SQUARE[0]]  # explicitly closed, and a doubled corner
    ring.insert(2, ring[1])
    area = write_region_dxf(tmp_path / "R02.dxf", "R02", ring)
    back = read_region_dxf(tmp_path / "R02.dxf")
    assert area == 10000.0 and len(back.outer) == 4


@pytest.mark.parametrize(
    ("outer", "holes", "match"),
    [
        ([(0, 0), (1, 1), (1, 0), (0, 1)], [], "not a valid polygon"),  # a bow-tie
        (SQUARE, [[(90, 90), (120, 90), (120, 120), (90, 120)]], "not a valid polygon"),  # hole sticks out
        ([(0, 0), (1, 0), (0, 0)], [], "three distinct"),
        ([(0, 0, 0), (1, 0, 0), (1, 1, 0)], [], r"\(k, 2\)"),
        ([(0, 0), (1, math.nan), (1, 1)], [], "non-finite"),
    ],
)
def test_bad_outlines_raise_and_write_nothing(tmp_path, outer, holes, match):
    with pytest.raises(ValueError, match=match):
        write_region_dxf(tmp_path / "R03.dxf", "R03", outer, holes)
    assert list(tmp_path.iterdir()) == []


def test_a_name_that_cannot_be_a_layer(tmp_path):
    with pytest.raises(ValueError, match="layer"):
        write_region_dxf(tmp_path / "x.dxf", "R01/2", SQUARE)
    assert list(tmp_path.iterdir()) == []


def test_partition_of_a_segmented_part_tiles_its_domain(tmp_path):
    """Every region of a real segmentation: the DXF areas sum to the xy domain, each equals its
    cell's shapely area, and the outlines read back closed on the region's layer."""
    import freeseg_cad as fs

    res = fs.segment(fs.sample_points(fs.workpiece("paper", 40.0), pitch_mm=1.0, seed=4), toolpaths=False)
    seg = res.segmentation
    u0, u1, v0, v1 = res.surface.domain
    total = 0.0
    for r, (outer, holes) in zip(seg.regions, seg.cells, strict=True):
        path = tmp_path / f"{r.id}.dxf"
        area = write_region_dxf(path, r.id, outer, holes, rgb=KIND_COLOURS[r.kind])
        assert area == pytest.approx(Polygon(outer, holes).area, rel=1e-12)
        back = read_region_dxf(path)
        assert back.layer == r.id and back.closed and back.units == 4 and len(back.holes) == len(holes)
        assert abs(back.area_xy_mm2 - area) <= 1e-6 * area
        total += area
    assert len(seg.regions) >= 3
    assert total == pytest.approx((u1 - u0) * (v1 - v0), rel=1e-9)
