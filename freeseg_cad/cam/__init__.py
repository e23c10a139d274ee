"""CAM planning and finishing tool paths (the paper's section 6, issue 5).

numpy/scipy/trimesh/opencamlib only: nothing here imports OpenCascade.

>>> from freeseg_cad.cam import load_tools, load_machine, plan_cam      # doctest: +SKIP
>>> plan = plan_cam(surface, regions, locate, tools=load_tools("default"),
...                 machine=load_machine("default"), scallop_mm=0.05)  # doctest: +SKIP
>>> plan.regions[0].cam["tool_diameter_mm"], plan.comparison["time_reduction"]  # doctest: +SKIP
>>> plan.write_gcode(outdir / "toolpaths")                             # doctest: +SKIP
"""

from __future__ import annotations

from .formulas import (
    RegionLike,
    cross_curvature,
    feed_mm_min,
    gouge_free_tools,
    scallop_height_mm,
    spindle_rpm,
    stepover_mm,
    surface_stepover_mm,
    whole_surface_tool,
)
from .gcode import GcodeStats, MotionStats, Program, parse_gcode, write_gcode
from .library import PRESETS, Machine, Tool, ToolLibrary, load_machine, load_tools
from .planner import CamPlan, RegionPlan, plan_cam, raster_program, surface_raster

__all__ = [
    "CamPlan",
    "GcodeStats",
    "Machine",
    "MotionStats",
    "PRESETS",
    "Program",
    "RegionLike",
    "RegionPlan",
    "Tool",
    "ToolLibrary",
    "cross_curvature",
    "feed_mm_min",
    "gouge_free_tools",
    "load_machine",
    "load_tools",
    "parse_gcode",
    "plan_cam",
    "raster_program",
    "scallop_height_mm",
    "spindle_rpm",
    "stepover_mm",
    "surface_raster",
    "surface_stepover_mm",
    "whole_surface_tool",
    "write_gcode",
]
