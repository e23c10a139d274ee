"""The setup sheet: ``setup_sheet.csv``, one row per region, derived from the typed manifest.

A plain CSV (one header row, one row per region in the manifest's order) that a machinist prints
and a script reads with :class:`csv.DictReader`. :data:`SETUP_COLUMNS` are always there, in that
order; :data:`EXTRA_COLUMNS` follow, each only when the manifest holds its data (the CAM plan's
T numbers, plunge feeds and tolerances, the program order, the simulated verification, the job's
datum and material). docs/report.md describes every column.

Conventions: times in minutes (``time_min``); integers written as integers (``points``,
``flutes``, ``tool_number``, a spindle speed of 24000.0 as ``24000``); an empty cell means "none"
(no concave radius: the region curves nowhere concavely, or less than a plane by the planar
tolerance; no rest area) or "not known". Values that belong to the whole job (work offset,
program zero, material, total time, tool changes) repeat on every row, so that each row stands on
its own.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from .manifest import Manifest, RegionRecord

__all__ = [
    "SETUP_COLUMNS",
    "EXTRA_COLUMNS",
    "PURITY_FLAG",
    "sheet_columns",
    "sheet_rows",
    "write_setup_sheet",
]

SETUP_COLUMNS = (
    "region",
    "kind",
    "area_mm2",
    "points",
    "purity",
    "min_radius_of_curvature_mm",
    "tool_id",
    "tool_type",
    "tool_diameter_mm",
    "flutes",
    "spindle_rpm",
    "feed_mm_min",
    "stepover_mm",
    "scallop_height_mm",
    "depth_of_cut_mm",
    "raster_angle_deg",
    "path_length_mm",
    "time_min",
    "step_file",
    "gcode_file",
)
#: Columns added after :data:`SETUP_COLUMNS` when the manifest has their data, in this order.
EXTRA_COLUMNS = (
    "order",
    "tool_number",
    "tool_change",
    "plunge_feed_mm_min",
    "tolerance_mm",
    "stock_to_leave_mm",
    "min_flute_length_mm",
    "min_stickout_mm",
    "rest_area_mm2",
    "rest_max_height_mm",
    "rest_ball_radius_mm",
    "verified",
    "scallop_p99_mm",
    "boundary_dxf",
    "area_xy_mm2",
    "work_offset",
    "program_zero_mm",
    "material",
    "job_time_min",
    "job_tool_changes",
    "notes",
)
#: Regions whose purity is below this get a note.
PURITY_FLAG = 0.8
#: Per-region CAM keys copied as they are (when a region has them).
_CAM_EXTRAS = (
    "tool_number",
    "plunge_feed_mm_min",
    "tolerance_mm",
    "stock_to_leave_mm",
    "min_flute_length_mm",
    "min_stickout_mm",
    "rest_area_mm2",
    "rest_max_height_mm",
    "rest_ball_radius_mm",
)


def _cell(v, digits: int = 4):
    """A CSV value: None, NaN and bools empty; floats rounded to ``digits`` decimals, written as
    integers where that leaves an integer (``10.0`` -> ``10``)."""
    if isinstance(v, bool) or v is None:
        return ""
    if isinstance(v, float):
        if not math.isfinite(v):
            return ""
        v = round(v, digits)
        return int(v) if v.is_integer() and abs(v) < 1e15 else v
    return v


def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _tool_changes(man: Manifest, order: list[str]) -> dict[str, int]:
    """1 for a program that starts with a tool change (another tool than the program before it, the
    first program's load included), 0 otherwise, by region id."""
    tools = {r.id: (r.cam or {}).get("tool_id") for r in man.regions}
    out, prev = {}, object()
    for rid in order:
        out[rid] = int(tools.get(rid) != prev)
        prev = tools.get(rid)
    return out


def _job(man: Manifest) -> dict:
    """The job's values repeated on every row (only those the manifest has)."""
    m = man.machining or {}
    out = {"work_offset": m.get("work_offset"), "material": m.get("material")}
    zero = m.get("program_zero_mm")
    if isinstance(zero, list) and len(zero) == 3 and all(_num(x) for x in zero):
        out["program_zero_mm"] = " ".join(f"{float(x):g}" for x in zero)
    total = (
        m.get("total_time_s") if _num(m.get("total_time_s")) else _get(man.comparison, "segmented", "time_s")
    )
    if _num(total):
        out["job_time_min"] = _cell(total / 60.0, 3)
    changes = (
        m.get("tool_changes")
        if _num(m.get("tool_changes"))
        else _get(man.comparison, "segmented", "tool_changes")
    )
    if _num(changes):
        out["job_tool_changes"] = int(changes)
    return {k: v for k, v in out.items() if v is not None}


def _notes(man: Manifest, r: RegionRecord, verified: dict | None) -> str:
    """Short flags for the machinist: low purity, rest area, a failed simulation, other warnings."""
    out = []
    if r.purity < PURITY_FLAG:
        out.append(f"purity {r.purity:.0%} < {PURITY_FLAG:.0%}")
    area = (r.cam or {}).get("rest_area_mm2")
    if _num(area) and area > 0:
        rb = (r.cam or {}).get("rest_ball_radius_mm")
        out.append(
            f"rest {area:.3g} mm2" + (f" (ball R{rb:g} reaches)" if _num(rb) else " (no ball reaches)")
        )
    if isinstance(verified, dict) and verified.get("passed") is False:
        out.append("simulation FAIL")
    covered = ("purity", "rest", "verif")
    codes = [w.code for w in man.warnings if w.region == r.id and not any(c in w.code for c in covered)]
    return "; ".join(out + sorted(set(codes), key=codes.index))


def _planar_radius(man: Manifest) -> float | None:
    k = man.classification.get("planar_curvature_per_mm")
    return 1.0 / k if _num(k) and k > 0 else None


def _row(man: Manifest, r: RegionRecord, order: list[str], changes: dict, job: dict) -> dict:
    cam, tp = r.cam or {}, r.toolpath or {}
    rmin, planar = r.min_radius_of_curvature_mm, _planar_radius(man)
    none = rmin is None or (planar is not None and rmin > planar)
    ver = _get(man.verification, "regions", r.id)
    row = {
        "region": r.id,
        "kind": r.kind,
        "area_mm2": _cell(r.area_mm2, 3),
        "points": r.points,
        "purity": _cell(r.purity, 4),
        "min_radius_of_curvature_mm": "" if none else _cell(rmin),
        "path_length_mm": _cell(tp["length_mm"], 1) if _num(tp.get("length_mm")) else "",
        "time_min": _cell(tp["time_s"] / 60.0, 3) if _num(tp.get("time_s")) else "",
        "step_file": r.step,
        "gcode_file": r.gcode or "",
        "order": order.index(r.id) + 1 if r.id in order else "",
        "tool_change": changes.get(r.id, ""),
        "boundary_dxf": r.extra.get("boundary_dxf") or "",
        "area_xy_mm2": _cell(r.extra.get("area_xy_mm2"), 3),
        **job,
    }
    if isinstance(ver, dict):
        row["verified"] = {True: "pass", False: "FAIL"}.get(ver.get("passed"), "")
        row["scallop_p99_mm"] = _cell(ver.get("scallop_p99_mm"))
    for k in (*SETUP_COLUMNS, *_CAM_EXTRAS):
        if k not in row:
            row[k] = _cell(cam.get(k))
    row["notes"] = _notes(man, r, ver)
    return row


def sheet_rows(manifest: Manifest) -> list[dict]:
    """The sheet's rows, in region order: every column of :func:`sheet_columns` (and possibly more)."""
    order = manifest.region_order()
    changes = _tool_changes(manifest, order)
    job = _job(manifest)
    return [_row(manifest, r, order, changes, job) for r in manifest.regions]


def sheet_columns(manifest: Manifest, rows: list[dict] | None = None) -> tuple[str, ...]:
    """:data:`SETUP_COLUMNS`, then the :data:`EXTRA_COLUMNS` that hold a value in some row."""
    rows = sheet_rows(manifest) if rows is None else rows
    extra = tuple(k for k in EXTRA_COLUMNS if any(row.get(k) not in ("", None) for row in rows))
    return SETUP_COLUMNS + extra


def write_setup_sheet(path: str | Path, manifest: Manifest) -> None:
    """Write ``setup_sheet.csv`` (columns: :func:`sheet_columns`)."""
    rows = sheet_rows(manifest)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(sheet_columns(manifest, rows)), extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow(row)
