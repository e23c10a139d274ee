"""verify_programs / verify_outdir / ``freeseg verify`` on planes with known answers."""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np
import pytest

from freeseg_cad.cli import main
from freeseg_cad.errors import InputError
from freeseg_cad.surface import BSplineSurface
from freeseg_cad.verify import Targets, render_residual, verify_outdir, verify_programs

R = 1.0
SQUARE = [[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]]


def plane(a=0.0, b=0.0, c=0.0, size=10.0) -> BSplineSurface:
    """z = a x + b y + c on [0, size]^2 (a cubic B-spline reproduces it exactly)."""
    k = np.r_[[0.0] * 4, [size] * 4]
    g = np.array([0.0, size / 3, 2 * size / 3, size])
    return BSplineSurface.from_heights(k, k, 3, 3, a * g[:, None] + b * g[None, :] + c)


def raster(ys, *, x0=0.0, x1=10.0, z=0.0, head="", tail="G0 Z5.0\n", lead="G0 Z5.0\nG0 X{x0} Y{y0}\n"):
    """Zig-zag passes along x at the given y on the plane z = const, ball D2 (T3), stay-down links."""
    out = ["%", "(tool T3 BM2: ball end mill D2 mm, 2 flutes)", "G21 G90 G94 G17", "T3 M6", "S20000 M3", head]
    out.append(lead.format(x0=x0, y0=ys[0]))
    out.append(f"G0 X{x0} Y{ys[0]} Z{z + 0.5}")
    out.append(f"G1 Z{z} F300")
    for k, y in enumerate(ys):
        a, b = (x0, x1) if k % 2 == 0 else (x1, x0)
        out.append(f"G1 X{a} Y{y} Z{z} F600")
        out.append(f"G1 X{b} Y{y} Z{z}")
    out += [tail, "M5", "M30", "%", ""]
    return "\n".join(out)


def cusp(s: float) -> float:
    return R - np.sqrt(R * R - (s / 2) ** 2)


def _verify(programs, regions=None, **kw):
    kw.setdefault("cell_mm", 0.05)
    return verify_programs(plane(), programs, regions or {"R01": SQUARE}, stock_mm=0.3, scallop_mm=0.05, **kw)


def test_a_raster_over_a_plane_passes_with_the_cusp_of_closed_form():
    ys = np.linspace(0.0, 10.0, 21)  # s = 0.5 mm, centres on both edges
    v = _verify({"R01": raster(ys)})
    f = v.segmented.figures
    assert v.passed, v.segmented.failures
    assert f.scallop_max_mm == pytest.approx(cusp(0.5), abs=1e-12)  # the midlines are rows of nodes
    assert f.max_gouge_mm == 0.0
    assert f.uncut_fraction == 0.0 and v.segmented.uncut_edge_mm2 == 0.0
    # the least rapid: down to 0.5 mm above the surface, i.e. 0.2 above the 0.3 mm stock
    assert v.segmented.min_rapid_clearance_mm == pytest.approx(0.2, abs=1e-12)
    assert v.regions["R01"].figures.area_xy_mm2 == pytest.approx(201 * 201 * 0.0025)
    j = v.to_json()
    json.dumps(j, allow_nan=False)
    for key in (
        "cell_mm",
        "max_gouge_mm",
        "scallop_p99_mm",
        "uncut_fraction",
        "min_rapid_clearance_mm",
        "passed",
        "regions",
        "whole",
    ):
        assert key in j
    assert j["regions"]["R01"]["passed"] is True


def test_a_coarse_raster_fails_its_scallop_and_a_short_one_leaves_the_edges():
    wide = _verify({"R01": raster(np.linspace(0.0, 10.0, 11))})  # s = 1 mm: cusp 0.134 mm
    assert not wide.passed
    assert wide.regions["R01"].figures.scallop_max_mm == pytest.approx(cusp(1.0), abs=1e-12)
    assert any("scallop p99" in f for f in wide.segmented.failures)
    short = _verify({"R01": raster(np.linspace(0.5, 9.5, 19))})  # the outer passes 0.5 mm inside
    assert short.segmented.uncut_edge_mm2 > 0
    assert any("along the part's edges" in f for f in short.segmented.failures)
    # the strip along y = 0: the ball at y = 0.5 leaves R - sqrt(R^2 - 0.5^2) at the edge
    assert short.segmented.figures.scallop_max_mm == pytest.approx(cusp(1.0), abs=1e-12)


def test_a_tool_below_the_surface_is_a_gouge():
    v = _verify({"R01": raster(np.linspace(0.0, 10.0, 21), z=-0.004)})
    assert v.segmented.figures.max_gouge_mm == pytest.approx(0.004, abs=1e-12)
    assert not v.passed and any("gouge" in f for f in v.segmented.failures)


def test_a_rapid_through_the_stock_has_negative_clearance():
    # after positioning, a lateral rapid at 0.1 mm above the surface across unmachined stock (0.3 mm)
    text = raster(np.linspace(0.0, 10.0, 21), lead="G0 Z5.0\nG0 X10 Y5\nG0 Z0.1\nG0 X{x0} Y{y0}\n")
    v = _verify({"R01": text})
    p = v.programs["R01"]
    assert p.min_rapid_clearance_mm == pytest.approx(-0.2, abs=1e-12)
    assert p.worst_rapid_line in (9, 10) and p.rapids_into_stock == 2  # down to 0.1, then across
    assert not v.passed and any("rapid" in f for f in v.segmented.failures)


def test_a_transfer_between_programs_is_checked_in_the_order_given():
    """R01 ends at 0.1 mm above its surface without a retract; R02 starts with a lateral G0: in the
    order R01, R02 that transfer runs through R02's unmachined stock."""
    left = [[[0.0, 0.0], [5.0, 0.0], [5.0, 10.0], [0.0, 10.0]]]
    right = [[[5.0, 0.0], [10.0, 0.0], [10.0, 10.0], [5.0, 10.0]]]
    ys = np.linspace(0.0, 10.0, 21)
    a = raster(ys, x0=0.0, x1=5.0, tail="G0 Z0.1")
    b = raster(ys, x0=5.0, x1=10.0, lead="G0 X{x0} Y{y0}\n")
    v = _verify({"R01": a, "R02": b}, {"R01": left, "R02": right}, order=["R01", "R02"])
    assert v.programs["R02"].transfer_in_clearance_mm == pytest.approx(-0.2, abs=1e-12)
    assert not v.passed
    back = _verify({"R01": a, "R02": b}, {"R01": left, "R02": right}, order=["R02", "R01"])
    assert back.programs["R02"].transfer_in_clearance_mm is None  # the first program has no transfer in


def test_whole_is_checked_on_its_own_and_regions_alone_and_together():
    ys = np.linspace(0.0, 10.0, 21)
    left = [[[0.0, 0.0], [5.0, 0.0], [5.0, 10.0], [0.0, 10.0]]]
    right = [[[5.0, 0.0], [10.0, 0.0], [10.0, 10.0], [5.0, 10.0]]]
    progs = {"R01": raster(ys, x0=0.0, x1=5.0), "R02": raster(ys, x0=5.0, x1=10.0), "whole": raster(ys)}
    v = _verify(progs, {"R01": left, "R02": right})
    assert v.order == ("R01", "R02")
    assert v.passed and v.whole is not None and v.whole.passed
    assert v.regions["R01"].alone.uncut_fraction == 0.0
    assert v.whole.figures.scallop_max_mm == pytest.approx(cusp(0.5), abs=1e-12)


def test_a_process_pool_gives_the_same_figures_as_inline():
    ys = np.linspace(0.0, 10.0, 15)
    progs = {"R01": raster(ys, x0=0.0, x1=5.0), "R02": raster(ys, x0=5.0, x1=10.0)}
    regions = {
        "R01": [[[0.0, 0.0], [5.0, 0.0], [5.0, 10.0], [0.0, 10.0]]],
        "R02": [[[5.0, 0.0], [10.0, 0.0], [10.0, 10.0], [5.0, 10.0]]],
    }
    inline = _verify(progs, regions)
    with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as ex:
        pooled = _verify(progs, regions, executor=ex)
    a, b = inline.to_json(), pooled.to_json()
    a.pop("timings_s"), b.pop("timings_s")
    assert a == b
    assert np.array_equal(inline.residual_mm, pooled.residual_mm, equal_nan=True)


def test_the_cell_is_chosen_from_the_scallop_and_the_smallest_ball():
    v = verify_programs(
        plane(), {"R01": raster(np.linspace(0.0, 10.0, 21))}, {"R01": SQUARE}, stock_mm=0.3, scallop_mm=0.05
    )
    assert v.cell_mm == pytest.approx(0.05)  # ⌀2 at 0.05 mm: step-over 0.62 mm / 12, rounded down


def test_a_sloped_plane_and_a_program_zero():
    """z = 0.1 x + 2 and a program written with its zero at (1, 2, 3): the same finish."""
    ys = np.linspace(0.0, 10.0, 21)
    lines = [
        "%",
        "(tool T3 BM2: ball end mill D2 mm)",
        "G17 G21 G90 G94 G40 G49 G80",
        "G54",
        "T3 M6",
        "G43 H3 G0 Z10",
        "S20000 M3",
        "G0 X-1 Y-2",
        "G0 X-1 Y-2 Z-0.5",
        f"G1 Z{-1 + R * (np.sqrt(1.01) - 1):.6f} F300",
    ]
    for k, y in enumerate(ys):
        a, b = (0.0, 10.0) if k % 2 == 0 else (10.0, 0.0)
        for x in np.linspace(a, b, 11):  # the ball centre follows the plane offset along its normal
            z = 0.1 * x + 2 + R * (np.sqrt(1 + 0.01) - 1)
            lines.append(f"G1 X{x - 1:.6f} Y{y - 2:.6f} Z{z - 3:.6f} F600")
    lines += ["G0 Z10", "M30", "%"]
    v = verify_programs(
        plane(0.1, 0.0, 2.0),
        {"R01": "\n".join(lines)},
        {"R01": SQUARE},
        stock_mm=0.3,
        scallop_mm=0.05,
        cell_mm=0.05,
        program_zero_mm=(1.0, 2.0, 3.0),
    )
    assert v.segmented.figures.max_gouge_mm < 1e-6
    # passes up the slope: the cylinder around them, tilted by a, leaves the flat cusp / cos a
    inner = v.residual_mm[:, int(2 / 0.05) : int(8 / 0.05)]
    assert inner.max() == pytest.approx(cusp(0.5) * np.sqrt(1.01), abs=2e-6)  # 1e-6 mm G-code, float32 map
    assert inner[int(round(0.25 / 0.05))].min() == pytest.approx(cusp(0.5) * np.sqrt(1.01), abs=2e-6)


def test_an_unknown_program_in_the_order_is_an_input_error():
    with pytest.raises(InputError, match="order names R09"):
        _verify({"R01": raster([0.0, 5.0, 10.0])}, order=["R09"])


# -- OUTDIR and the command line ----------------------------------------------------------------------


def _outdir(tmp_path, program: str, *, surface=True):
    out = tmp_path / "out"
    (out / "toolpaths").mkdir(parents=True)
    (out / "toolpaths" / "R01.nc").write_text(program)
    cam = {
        "tool_type": "ball",
        "tool_diameter_mm": 2.0,
        "tool_number": 3.0,
        "scallop_height_mm": 0.05,
        "depth_of_cut_mm": 0.3,
    }
    man = {
        "format": "freeseg-manifest",
        "version": 1,
        "regions": [{"id": "R01", "outline_uv": SQUARE, "cam": cam, "gcode": "toolpaths/R01.nc"}],
        "comparison": {"segmented": {"order": ["R01"]}},
    }
    (out / "manifest.json").write_text(json.dumps(man))
    if surface:
        plane().save(out / "surface.npz")
    return out


def test_verify_outdir_and_the_cli_exit_codes(tmp_path, capsys):
    good = _outdir(tmp_path / "a", raster(np.linspace(0.0, 10.0, 21)))
    v = verify_outdir(good)
    assert v.passed and v.cell_mm == pytest.approx(0.05)
    png = render_residual(v, tmp_path / "map.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["verify", str(good), "--png", str(tmp_path / "m2.png")]) == 0
    assert capsys.readouterr().out.startswith("verify: PASS")
    bad = _outdir(tmp_path / "b", raster(np.linspace(0.0, 10.0, 9)))
    assert main(["verify", str(bad), "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["passed"] is False
    nosurf = _outdir(tmp_path / "c", raster([0.0, 10.0]), surface=False)
    assert main(["verify", str(nosurf)]) == 2
    assert "no surface.npz" in capsys.readouterr().err
    assert main(["verify", str(tmp_path / "missing")]) == 2
    g20 = _outdir(tmp_path / "d", raster([0.0, 10.0], head="G20"))
    assert main(["verify", str(g20)]) == 2
    err = capsys.readouterr().err
    assert "R01.nc: line 6: G20" in err and err.startswith("freeseg: error:")


def test_surface_save_load_round_trip_and_bad_files(tmp_path):
    rng = np.random.default_rng(0)
    k = np.r_[[0.0] * 4, np.sort(rng.uniform(0, 10, 3)), [10.0] * 4]
    s = BSplineSurface.from_heights(k, k, 3, 3, rng.normal(size=(7, 7)))
    path = s.save(tmp_path / "surface.npz")
    t = BSplineSurface.load(path)
    assert np.array_equal(t.poles, s.poles) and np.array_equal(t.knots_u, s.knots_u)
    assert (t.degree_u, t.degree_v) == (3, 3)
    u = rng.uniform(0, 10, 50)
    assert np.array_equal(t.evaluate(u, u[::-1]), s.evaluate(u, u[::-1]))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="junk.npz: not a surface"):
        BSplineSurface.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(InputError, match="not a freeseg surface"):
        BSplineSurface.load(tmp_path / "other.npz")
    with pytest.raises(InputError, match="no such surface file"):
        BSplineSurface.load(tmp_path / "none.npz")


def test_targets_are_keyword_options():
    t = Targets(gouge_mm=0.01)
    assert t.to_json()["gouge_mm"] == 0.01


def test_region_masks_close_their_polygons_and_keep_holes():
    from freeseg_cad.verify.masks import edge_band, part_mask, region_masks
    from freeseg_cad.verify.zmap import Grid

    g = Grid.covering((0.0, 10.0, 0.0, 10.0), 0.5)  # 21 x 21 nodes
    ring = [[0, 0], [10, 0], [10, 10], [0, 10]]
    hole = [[2.25, 2.25], [7.75, 2.25], [7.75, 7.75], [2.25, 7.75]]  # holds 11 x 11 nodes (2.5 .. 7.5)
    m = region_masks(g, {"A": [ring, hole], "B": [hole]})
    assert m["A"].n_nodes == 21 * 21 - 11 * 11  # every node on the outer edges belongs to the part
    assert m["B"].n_nodes == 11 * 11
    part = part_mask(g, m)
    assert part.all()
    band = edge_band(g, part, 0.5)  # the two outermost rings of nodes
    assert band.sum() == 21 * 21 - 17 * 17


def test_failures_become_notices_per_region():
    v = _verify({"R01": raster(np.linspace(0.0, 10.0, 11))})
    codes = [(n.code, n.region) for n in v.warnings()]
    assert ("verify_failed", "R01") in codes


def test_a_writer_can_verify_before_its_manifest_exists(tmp_path):
    from freeseg_cad.verify import outdir_inputs

    out = _outdir(tmp_path, raster(np.linspace(0.0, 10.0, 21)), surface=False)
    man = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").unlink()
    v = verify_programs(**outdir_inputs(out, manifest=man, surface=plane()), cell_mm=0.05)
    assert v.passed


def test_program_sources_are_named_inside_the_outdir(tmp_path):
    out = _outdir(tmp_path, raster(np.linspace(0.0, 10.0, 21)))
    assert verify_outdir(out).to_json()["programs"]["R01"]["source"] == "toolpaths/R01.nc"


def test_a_cell_too_fine_for_memory_is_refused():
    with pytest.raises(InputError, match="use a larger --cell-mm"):
        _verify({"R01": raster([0.0, 10.0])}, cell_mm=0.0005)


def test_the_order_falls_back_when_the_plan_is_the_whole_raster():
    from freeseg_cad.verify.outdir import _order

    progs = {"R01": 1, "R02": 2, "R03": 3, "whole": 4}
    man = {
        "comparison": {"segmented": {"order": ["whole"]}, "segmented_by_region": {"order": ["R02", "R01"]}}
    }
    assert _order(man, progs) == ["R02", "R01", "R03"]  # a region program the order lacks still runs, last
    assert _order({"comparison": None}, progs) == ["R01", "R02", "R03"]
