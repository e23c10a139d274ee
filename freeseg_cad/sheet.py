"""The setup sheet: ``setup_sheet.csv``, one row per region, derived from the manifest.

Columns are documented in docs/format.md ("setup_sheet.csv"). Times are in minutes; integers stay
integers; an empty cell means "none" (a region that curves nowhere concavely has no minimum concave
radius).
"""

from __future__ import annotations

import csv
from pathlib import Path

from .manifest import Manifest

__all__ = ["SETUP_COLUMNS", "sheet_rows", "write_setup_sheet"]

SETUP_COLUMNS = (
    "region", "kind", "area_mm2", "points", "purity", "min_radius_of_curvature_mm", "tool_id", "tool_type",
    "tool_diameter_mm", "flutes", "spindle_rpm", "feed_mm_min", "stepover_mm", "scallop_height_mm",
    "depth_of_cut_mm", "raster_angle_deg", "path_length_mm", "time_min", "step_file", "gcode_file",
)


def _cell(v, digits: int = 4):
    if isinstance(v, bool) or v is None:
        return ""
    if isinstance(v, float):
        return int(v) if v.is_integer() and abs(v) < 1e15 else round(v, digits)
    return v


def sheet_rows(manifest: Manifest) -> list[dict]:
    """The sheet's rows, in region order."""
    rows = []
    for r in manifest.regions:
        cam = r.cam or {}
        tp = r.toolpath or {}
        row = {
            "region": r.id, "kind": r.kind, "area_mm2": round(r.area_mm2, 3), "points": r.points,
            "purity": round(r.purity, 4),
            "min_radius_of_curvature_mm": _cell(r.min_radius_of_curvature_mm),
            "path_length_mm": round(tp["length_mm"], 1) if tp else "",
            "time_min": round(tp["time_s"] / 60.0, 3) if tp else "",
            "step_file": r.step, "gcode_file": r.gcode or "",
        }
        for k in SETUP_COLUMNS:
            if k not in row:
                row[k] = _cell(cam.get(k))
        rows.append(row)
    return rows


def write_setup_sheet(path: str | Path, manifest: Manifest) -> None:
    """Write ``setup_sheet.csv`` (see :data:`SETUP_COLUMNS`)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(SETUP_COLUMNS))
        w.writeheader()
        for row in sheet_rows(manifest):
            w.writerow(row)
