"""CAM planning and finishing tool paths (the paper's section 6; issues 5, 11 and 13).

numpy/scipy/shapely/opencamlib only: nothing here imports OpenCascade.

>>> from freeseg_cad.cam import load_tools, load_machine, plan_cam      # doctest: +SKIP
>>> plan = plan_cam(surface, regions, locate, tools=load_tools("default"),
...                 machine=load_machine("default"), scallop_mm=0.05)  # doctest: +SKIP
>>> plan.region("R01").cam["tool_diameter_mm"], plan.comparison["time_reduction_vs"]  # doctest: +SKIP
>>> plan.gcode_texts()["R01.nc"]                                       # doctest: +SKIP
"""

from __future__ import annotations

from .formulas import (
    SCALLOP_RANGE_MM,
    RegionLike,
    check_scallop_mm,
    cross_curvature,
    feed_mm_min,
    gouge_free_tools,
    scallop_height_mm,
    spindle_rpm,
    stepover_mm,
    surface_stepover_mm,
    whole_surface_tool,
)
from .gcode import SAFE_START, Datum, GcodeStats, MotionStats, Program, format_gcode, parse_gcode, write_gcode
from .library import PRESETS, Machine, Tool, ToolLibrary, load_machine, load_tools
from .planner import TOL, WORK_ZEROS, CamPlan, RegionPlan, Tolerances, make_datum, plan_cam, surface_raster
from .results import (
    BASELINE_NAMES,
    Baseline,
    Comparison,
    Machining,
    ProgramSummary,
    RegionCam,
    RestFigures,
    ToolpathFigures,
)
from .timing import Kinematics, move_times, trapezoid_time_s

__all__ = [
    "BASELINE_NAMES",
    "Baseline",
    "CamPlan",
    "Comparison",
    "Datum",
    "GcodeStats",
    "Kinematics",
    "Machine",
    "Machining",
    "MotionStats",
    "PRESETS",
    "Program",
    "ProgramSummary",
    "RegionCam",
    "RegionLike",
    "RegionPlan",
    "RestFigures",
    "SAFE_START",
    "SCALLOP_RANGE_MM",
    "TOL",
    "Tolerances",
    "Tool",
    "ToolLibrary",
    "ToolpathFigures",
    "WORK_ZEROS",
    "check_scallop_mm",
    "cross_curvature",
    "feed_mm_min",
    "format_gcode",
    "gouge_free_tools",
    "load_machine",
    "load_tools",
    "make_datum",
    "move_times",
    "parse_gcode",
    "plan_cam",
    "scallop_height_mm",
    "spindle_rpm",
    "stepover_mm",
    "surface_raster",
    "surface_stepover_mm",
    "trapezoid_time_s",
    "whole_surface_tool",
    "write_gcode",
]
