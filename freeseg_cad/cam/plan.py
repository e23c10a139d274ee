"""The CAM plan's result: per-region plans, the comparison, the datum, G-code texts, setup rows."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import CamError
from ..notices import Notice
from .gcode import Datum, Program, format_gcode
from .library import Machine, Tool, ToolLibrary
from .results import Comparison, Machining, RegionCam, RestFigures, ToolpathFigures

__all__ = ["RegionPlan", "CamPlan"]


@dataclass(frozen=True)
class RegionPlan:
    """The finishing plan of one region (or a baseline's program).

    Attributes
    ----------
    id, kind : str
    tool : Tool
    params : RegionCam
    figures : ToolpathFigures or None
    estimate_s : float
        The planner's estimate of the motion time (the basis of the tool choice).
    program : Program or None
    rest : RestFigures
    """

    id: str
    kind: str
    tool: Tool
    params: RegionCam
    figures: ToolpathFigures | None
    estimate_s: float
    program: Program | None = None
    rest: RestFigures = RestFigures()

    @property
    def cam(self) -> dict:
        """The manifest's ``cam`` dict (``params.to_json()``)."""
        return self.params.to_json()

    @property
    def toolpath(self) -> dict | None:
        """The manifest's ``toolpath`` dict, or None without tool paths."""
        return None if self.figures is None else self.figures.to_json()


@dataclass(frozen=True)
class CamPlan:
    """Per-region plans, the baselines and their comparison.

    Attributes
    ----------
    regions : tuple of RegionPlan
        In the order of the ``regions`` given (:meth:`region` finds one by id).
    whole : RegionPlan
        The single raster over the whole part (``whole.nc``).
    compared : Comparison or None
        None without tool paths.
    library : ToolLibrary
    machine : Machine
    scallop_mm : float
    machining : Machining
        Datum, program order, totals.
    notices : tuple of Notice
        The manifest's ``warnings`` from the CAM stage (rest areas, a baseline faster than
        segmenting).
    baseline_programs : dict
        ``{file name: (Program, header)}`` of the other baselines' programs.
    info : dict
        Mesh size, drop counts, timings of the stages (s).
    """

    regions: tuple[RegionPlan, ...]
    whole: RegionPlan
    compared: Comparison | None
    library: ToolLibrary
    machine: Machine
    scallop_mm: float
    machining: Machining
    notices: tuple[Notice, ...] = ()
    baseline_programs: dict | None = None
    info: dict | None = None

    @property
    def comparison(self) -> dict | None:
        """The manifest's ``comparison`` dict, or None without tool paths."""
        return None if self.compared is None else self.compared.to_json()

    @property
    def datum(self) -> Datum:
        return self.machining.datum

    @property
    def offset_mm(self) -> tuple[float, float, float]:
        """Program zero in cloud coordinates: subtract it from cloud coordinates (STEP too)."""
        return self.machining.datum.program_zero_mm

    def region(self, region_id: str) -> RegionPlan:
        for r in self.regions:
            if r.id == region_id:
                return r
        raise KeyError(region_id)

    @property
    def region_order(self) -> tuple[str, ...]:
        """The region programs in the order they run: ``machining.order``, or where the plan
        recommended is the single raster (``order == ("whole",)``) the order of the region programs
        it was compared with."""
        if "whole" not in self.machining.order:
            return tuple(self.machining.order)
        by_region = None if self.compared is None else self.compared.segmented_by_region
        return tuple(by_region.order) if by_region is not None else ()

    def gcode_texts(self, *, baselines: bool = True) -> dict[str, str]:
        """``{file name: G-code text}``: ``R01.nc``... and ``whole.nc``, and with ``baselines`` the
        other baselines' programs under ``baselines/``.

        Raises
        ------
        CamError
            The plan was made with ``toolpaths=False``.
        """
        if self.whole.program is None:
            raise CamError("this plan has no tool paths: plan with toolpaths=True to write G-code")
        order = {rid: i + 1 for i, rid in enumerate(self.region_order)}
        out = {}
        for r in (*self.regions, self.whole):
            c = r.params
            pos = f", program {order[r.id]} of {len(order)}" if r.id in order else ""
            head = (
                f"region {r.id} ({r.kind}){pos}; scallop {c.scallop_height_mm:g} mm, step-over "
                f"{c.stepover_mm:.4f} mm, raster {c.raster_angle_deg:g} deg, stock removed "
                f"{c.depth_of_cut_mm:g} mm\nlibrary {self.library.name}, machine {self.machine.name}"
            )
            out[f"{r.id}.nc"] = format_gcode(r.program, datum=self.datum, header=head)
        if baselines:
            for name, (prog, head) in (self.baseline_programs or {}).items():
                out[f"baselines/{name}"] = format_gcode(prog, datum=self.datum, header=head)
        return out

    def write_gcode(self, folder: str | Path, *, baselines: bool = False) -> list[Path]:
        """Write :meth:`gcode_texts` into ``folder`` (created if missing); the files in that order."""
        folder = Path(folder)
        paths = []
        for name, text in self.gcode_texts(baselines=baselines).items():
            p = folder / name
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text, encoding="ascii")
            paths.append(p)
        return paths

    def job_sheet(self) -> dict:
        """The setup sheet's job data: program order, total time, tool changes, work offset, program
        zero, safe height, machine, library and material (the manifest's ``machining``)."""
        return self.machining.to_json()

    def setup_rows(self) -> list[dict]:
        """Per region the setup sheet's CAM data (T number, tool, feeds, tolerance, stock, reach,
        position in the order), region order."""
        order = {rid: i + 1 for i, rid in enumerate(self.region_order)}
        rows = []
        for r in self.regions:
            c = r.params
            rows.append(
                {
                    "region": r.id,
                    "order": order.get(r.id),
                    "tool_number": c.tool_number,
                    "tool_id": c.tool_id,
                    "tool_diameter_mm": c.tool_diameter_mm,
                    "spindle_rpm": c.spindle_rpm,
                    "feed_mm_min": c.feed_mm_min,
                    "plunge_feed_mm_min": c.plunge_feed_mm_min,
                    "stepover_mm": c.stepover_mm,
                    "scallop_height_mm": c.scallop_height_mm,
                    "tolerance_mm": c.tolerance_mm,
                    "depth_of_cut_mm": c.depth_of_cut_mm,
                    "stock_to_leave_mm": c.stock_to_leave_mm,
                    "min_flute_length_mm": c.min_flute_length_mm,
                    "min_stickout_mm": c.min_stickout_mm,
                    "z_span_mm": c.z_span_mm,
                    "max_wall_angle_deg": c.max_wall_angle_deg,
                    "rest_area_mm2": c.rest_area_mm2,
                    "time_s": None if r.figures is None else r.figures.time_s,
                    "gcode_file": f"toolpaths/{r.id}.nc" if r.program is not None else "",
                }
            )
        return rows
