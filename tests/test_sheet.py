"""setup_sheet.csv: one row per region from the typed manifest, its columns kept and the CAM plan's added
when present, times in minutes, integers as integers, "none" as an empty cell."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from report_outdir import exported_run

from freeseg_cad.manifest import Manifest, read_manifest
from freeseg_cad.sheet import EXTRA_COLUMNS, SETUP_COLUMNS, sheet_columns, write_setup_sheet


@pytest.fixture(scope="module")
def run():
    return exported_run()


def _read(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        return list(r.fieldnames or []), list(r)


def _sheet(m: dict, tmp_path: Path, name="s.csv") -> tuple[list[str], list[dict]]:
    path = tmp_path / name
    write_setup_sheet(path, Manifest.from_json(m))
    return _read(path)


def test_written_sheet_is_the_manifests(run, tmp_path):
    """The writer's sheet is derived from the manifest alone: the same bytes from manifest.json."""
    out, _, m = run
    head, rows = _read(out / "setup_sheet.csv")
    assert head[: len(SETUP_COLUMNS)] == list(SETUP_COLUMNS)  # the old columns, in their order
    assert set(head[len(SETUP_COLUMNS) :]) <= set(EXTRA_COLUMNS)
    assert [r["region"] for r in rows] == [r["id"] for r in m["regions"]]
    write_setup_sheet(tmp_path / "again.csv", read_manifest(out))
    assert (tmp_path / "again.csv").read_bytes() == (out / "setup_sheet.csv").read_bytes()


def test_times_in_minutes_integers_as_integers(run):
    out, _, m = run
    head, rows = _read(out / "setup_sheet.csv")
    assert not any(h.endswith("_s") for h in head)  # one time unit
    for r, reg in zip(rows, m["regions"], strict=True):
        assert float(r["time_min"]) == pytest.approx(reg["toolpath"]["time_s"] / 60.0, abs=5e-4)
        assert r["points"] == str(reg["points"])
        for k in ("flutes", "tool_number", "spindle_rpm", "tool_diameter_mm"):
            v = reg["cam"].get(k)
            if isinstance(v, (int, float)) and float(v).is_integer():
                assert r[k] == str(int(v)), (k, r[k])  # 10.0 is written 10
    assert float(rows[0]["job_time_min"]) == pytest.approx(
        m["comparison"]["segmented"]["time_s"] / 60, abs=5e-4
    )


def test_program_order_and_tool_changes(run):
    out, _, m = run
    _, rows = _read(out / "setup_sheet.csv")
    comp = m["comparison"]
    # the region programs (the plan recommended may be the single raster: its order is ["whole"])
    by_region = comp.get("segmented_by_region", comp["segmented"])
    order = by_region["order"]
    assert sorted(order) == sorted(r["id"] for r in m["regions"])
    assert sorted(int(r["order"]) for r in rows) == list(range(1, len(rows) + 1))
    assert [r["region"] for r in sorted(rows, key=lambda r: int(r["order"]))] == order
    changes = sum(int(r["tool_change"]) for r in rows)
    assert changes == by_region["tool_changes"]  # the plan's count, row by row
    first = next(r for r in rows if r["order"] == "1")
    assert first["tool_change"] == "1"
    assert {r["job_tool_changes"] for r in rows} == {str(m["machining"]["tool_changes"])}


def test_no_concave_radius_is_an_empty_cell(run, tmp_path):
    _, _, m = run
    m = json.loads(json.dumps(m))
    planar = 1.0 / m["classification"]["planar_curvature_per_mm"]
    m["regions"][0]["min_radius_of_curvature_mm"] = None
    m["regions"][1]["min_radius_of_curvature_mm"] = 5.3 * planar
    m["regions"][2]["min_radius_of_curvature_mm"] = 2.5
    _, rows = _sheet(m, tmp_path)
    assert [r["min_radius_of_curvature_mm"] for r in rows[:3]] == ["", "", "2.5"]


def test_cam_plan_columns_when_present(run, tmp_path):
    """T number, plunge feed, tolerance, stock to leave, flute length, rest areas, the verification
    and the job's datum and material, when the CAM plan and the simulation provide them."""
    _, _, m = run
    bare = json.loads(json.dumps(m))  # without the CAM plan's extras (the cam branch provides them)
    bare["machining"] = None
    for r in bare["regions"]:
        for k in (
            "tool_number",
            "plunge_feed_mm_min",
            "tolerance_mm",
            "stock_to_leave_mm",
            "min_flute_length_mm",
            "min_stickout_mm",
            "rest_area_mm2",
            "rest_max_height_mm",
            "rest_ball_radius_mm",
        ):
            r["cam"].pop(k, None)
    plain, _ = _sheet(bare, tmp_path, "plain.csv")
    assert not {"plunge_feed_mm_min", "verified", "work_offset", "material"} & set(plain)
    m = json.loads(json.dumps(m))
    ids = [r["id"] for r in m["regions"]]
    for k, r in enumerate(m["regions"]):
        r["cam"].update(
            tool_number=7 + k % 2,
            plunge_feed_mm_min=600.0,
            tolerance_mm=0.002,
            stock_to_leave_mm=0.0,
            min_flute_length_mm=6.5,
            min_stickout_mm=12.0,
            rest_area_mm2=0.0,
            rest_max_height_mm=0.0,
            rest_ball_radius_mm=None,
        )
    m["regions"][1]["cam"].update(rest_area_mm2=2.25, rest_max_height_mm=0.04, rest_ball_radius_mm=0.5)
    for r in m["regions"]:
        r["purity"] = 0.95
    m["regions"][0]["purity"] = 0.61
    m["verification"] = {
        "passed": False,
        "regions": {rid: {"passed": rid != ids[-1], "scallop_p99_mm": 0.046} for rid in ids},
    }
    m["machining"] = {
        "work_offset": "G54",
        "program_zero_mm": [0.0, 0.0, 3.5],
        "material": "6061-T6",
        "total_time_s": 600.0,
        "tool_changes": 2,
        "order": ids,
    }
    m["warnings"] = [
        {"code": "fit_above_noise", "message": "m", "region": ids[2]},
        {"code": "low_purity", "message": "m", "region": ids[0]},
    ]
    head, rows = _sheet(m, tmp_path)
    assert head[len(SETUP_COLUMNS) :] == [c for c in EXTRA_COLUMNS if c in head]  # in the documented order
    for c in (
        "order",
        "tool_number",
        "tool_change",
        "plunge_feed_mm_min",
        "tolerance_mm",
        "stock_to_leave_mm",
        "min_flute_length_mm",
        "rest_area_mm2",
        "verified",
        "scallop_p99_mm",
        "work_offset",
        "program_zero_mm",
        "material",
        "job_time_min",
        "job_tool_changes",
        "notes",
    ):
        assert c in head, c
    assert [r["tool_number"] for r in rows[:2]] == ["7", "8"] and rows[0]["stock_to_leave_mm"] == "0"
    assert rows[0]["plunge_feed_mm_min"] == "600" and rows[0]["tolerance_mm"] == "0.002"
    assert [r["order"] for r in rows] == [str(i + 1) for i in range(len(rows))]
    assert {r["work_offset"] for r in rows} == {"G54"} and rows[0]["program_zero_mm"] == "0 0 3.5"
    assert rows[0]["job_time_min"] == "10" and rows[0]["job_tool_changes"] == "2"
    assert [r["verified"] for r in rows] == ["pass"] * (len(rows) - 1) + ["FAIL"]
    assert rows[0]["notes"] == "purity 61% < 80%"  # the warning's code is covered by the flag
    assert rows[1]["notes"] == "rest 2.25 mm2 (ball R0.5 reaches)"
    assert rows[2]["notes"] == "fit_above_noise" and "simulation FAIL" in rows[-1]["notes"]
    assert rows[0]["rest_ball_radius_mm"] == ""  # None: no ball needed
    assert sheet_columns(Manifest.from_json(m)) == tuple(head)
