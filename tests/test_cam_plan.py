"""The plan as data (issues 11 and 13): typed results whose to_json() gives the manifest's dicts (ints
as ints), plans found by region id, the setup-sheet data (reach and wall steepness against an
analytic surface), G-code as texts, and the same programs inline and on a forkserver process pool."""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import multiprocessing as mp

import numpy as np
import pytest
from cam_helpers import Region, site_regions, small_plan, surface_from, surface_of

from freeseg_cad.cam import RegionCam, ToolpathFigures, plan_cam
from freeseg_cad.locate import Locator
from freeseg_cad.workpieces import workpiece


@pytest.fixture(scope="module")
def small():
    return small_plan()


def test_results_are_typed_and_serialise_to_the_manifest_dicts(small):
    *_, plan = small
    for r in plan.regions:
        assert isinstance(r.params, RegionCam) and isinstance(r.figures, ToolpathFigures)
        assert r.cam == r.params.to_json() and r.toolpath == r.figures.to_json()
        assert type(r.cam["tool_number"]) is int and type(r.cam["flutes"]) is int
        assert type(r.toolpath["retracts"]) is int and type(r.toolpath["points"]) is int
        assert plan.region(r.id) is r
    doc = {
        "comparison": plan.comparison,
        "machining": plan.machining.to_json(),
        "regions": [{"cam": r.cam, "toolpath": r.toolpath} for r in plan.regions],
        "warnings": [n.to_json() for n in plan.notices],
    }
    back = json.loads(json.dumps(doc, allow_nan=False))
    assert back["comparison"]["segmented"]["order"] == list(plan.machining.order)
    assert (
        back["machining"]["program_zero_mm"] == [0.0, 0.0, 0.0] and back["machining"]["work_offset"] == "G54"
    )
    with pytest.raises(KeyError):
        plan.region("R99")


def test_gcode_texts_name_every_program_and_write_gcode_writes_them(small, tmp_path):
    *_, plan = small
    texts = plan.gcode_texts()
    assert list(texts)[: len(plan.regions) + 1] == [f"{r.id}.nc" for r in plan.regions] + ["whole.nc"]
    assert {"baselines/constant_scallop.nc", "baselines/big_tool_plus_rest_1.nc"} <= set(texts)
    paths = plan.write_gcode(tmp_path)
    assert [p.name for p in paths] == [f"{r.id}.nc" for r in plan.regions] + ["whole.nc"]
    assert paths[0].read_text() == texts["R01.nc"]
    order = plan.region_order  # machining.order, or the region programs' where the single raster wins
    assert sorted(order) == sorted(r.id for r in plan.regions)
    assert f"program {order.index('R01') + 1} of {len(order)}" in texts["R01.nc"]


def test_setup_sheet_rows_and_job_data(small):
    *_, plan = small
    rows = plan.setup_rows()
    assert [r["region"] for r in rows] == [r.id for r in plan.regions]
    assert sorted(r["order"] for r in rows) == list(range(1, len(rows) + 1))
    for row, r in zip(rows, plan.regions, strict=True):
        assert row["tool_number"] == r.tool.number and row["tool_id"] == r.tool.id
        assert row["plunge_feed_mm_min"] == pytest.approx(
            round(r.cam["feed_mm_min"] * plan.machine.plunge_feed_fraction, 1)
        )
        assert row["depth_of_cut_mm"] == 0.3 and row["stock_to_leave_mm"] == 0.0
        assert row["tolerance_mm"] > 0 and row["min_stickout_mm"] >= row["z_span_mm"] > 0
        assert row["time_s"] == r.toolpath["time_s"]
    job = plan.job_sheet()
    assert job["order"] == list(plan.comparison["segmented"]["order"])
    assert job["total_time_s"] == plan.comparison["segmented"]["time_s"]
    assert job["tool_changes"] == plan.comparison["segmented"]["tool_changes"]
    assert (job["machine"], job["library"], job["material"]) == ("default", "default", "6061-T6")


def test_reach_and_wall_steepness_on_an_inclined_plane():
    """z = 0.5 x on 20 x 20 mm: wall angle atan(0.5); a region's z span is the stock over the highest
    point within the ball's radius around it minus its lowest point; the flute covers the contact
    height R (1 - cos) plus the stock."""
    surf = surface_from(lambda x, y: 0.5 * x, 20.0, 1.0)
    locate = Locator(np.array([[5.0, 10.0], [15.0, 10.0]]), np.array([0, 1]))
    regions = [Region("R01", "convex", 200.0, None), Region("R02", "convex", 200.0, None)]
    plan = plan_cam(surf, regions, locate, scallop_mm=0.05, toolpaths=False)
    for r in plan.regions:
        c, R = r.cam, r.tool.radius_mm
        alpha = math.atan(0.5)
        assert c["max_wall_angle_deg"] == pytest.approx(math.degrees(alpha), abs=0.01)
        assert c["min_flute_length_mm"] == pytest.approx(R * (1 - math.cos(alpha)) + 0.3, abs=1e-3)
        x0, x1 = (0.0, 10.0) if r.id == "R01" else (10.0, 20.0)
        span = 0.5 * min(x1 + R, 20.0) + 0.3 - 0.5 * x0
        assert c["z_span_mm"] == pytest.approx(span, abs=0.5 * 0.08 + 0.5 * 0.08)


def _tiny():
    wp = workpiece("peaks", 12.0)
    surf = surface_of(wp, 0.25)
    regions, locate = site_regions(wp, np.array([[3.0, 3.0], [9.0, 4.0], [6.0, 9.0]]), n=120)
    return surf, regions, locate


def test_inline_and_a_forkserver_pool_give_the_same_gcode():
    surf, regions, locate = _tiny()
    kw = dict(tools="default", machine="default", scallop_mm=0.2)
    inline = plan_cam(surf, regions, locate, **kw).gcode_texts()
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("forkserver")) as ex:
        pooled = plan_cam(surf, regions, locate, executor=ex, **kw)
    assert pooled.gcode_texts() == inline
    assert len(inline) >= 6
