"""The CAM plan's results as frozen dataclasses; ``to_json()`` gives the manifest's dicts.

- :class:`RegionCam`: a region's finishing parameters, the manifest's ``regions[].cam`` (the required
  keys first, then the rest areas, then the extras: docs/format.md); also the STEP attributes (``None``
  values are JSON ``null``, and the text ``"None"`` in STEP).
- :class:`ToolpathFigures`: a program's lengths and times, ``regions[].toolpath``.
- :class:`ProgramSummary`, :class:`Baseline`, :class:`Comparison`: ``comparison`` with its
  ``whole`` (the single raster), ``segmented``, reductions, ``baselines`` and ``time_reduction_vs``.
- :class:`Machining`: the job's datum and totals, the manifest's ``machining`` and the setup
  sheet's header data.

Integers stay integers (``tool_number``, ``flutes``, counts); every length is mm, every time s.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from .gcode import Datum

__all__ = [
    "RegionCam",
    "ToolpathFigures",
    "ProgramSummary",
    "Baseline",
    "Comparison",
    "Machining",
    "RestFigures",
    "BASELINE_NAMES",
]

#: The baselines of ``comparison.baselines``, in this order.
BASELINE_NAMES = ("single_raster", "constant_scallop", "big_tool_plus_rest")


@dataclass(frozen=True)
class RestFigures:
    """Material a region's ball cannot reach (zeros and None where it reaches everywhere).

    Attributes
    ----------
    area_mm2 : float
        Area (in xy) where the finish may exceed the target scallop: the spots where the ball's
        closing of the surface leaves more than the target, grown by the ball radius (the raster's
        spacing is not tightened for the cells around them that the ball barely fits).
    max_height_mm : float
        The most material left there (the ball's closing of the surface on a fine grid: an upper
        bound within about the spot's rim slope times that grid of the exact closing).
    ball_radius_mm : float or None
        The largest ball of the library that reaches it (gouge-free at its tightest concave
        radius), None if none does.
    min_radius_mm : float or None
        The tightest concave radius in the rest area.
    spots : tuple of (x, y)
        Per rest spot, where the ball's tip best lowers it (the region's program plunges there).
    """

    area_mm2: float = 0.0
    max_height_mm: float = 0.0
    ball_radius_mm: float | None = None
    min_radius_mm: float | None = None
    spots: tuple = ()


@dataclass(frozen=True)
class RegionCam:
    """A region's finishing parameters (``regions[].cam`` in the manifest).

    ``depth_of_cut_mm`` is the stock the finishing pass removes (the allowance left by roughing);
    ``stock_to_leave_mm`` is what stays after it (0: finished to size).
    """

    tool_type: str
    tool_diameter_mm: float
    spindle_rpm: float
    feed_mm_min: float
    stepover_mm: float
    scallop_height_mm: float
    depth_of_cut_mm: float
    rest_area_mm2: float
    rest_max_height_mm: float
    rest_ball_radius_mm: float | None
    tool_id: str
    tool_number: int
    flutes: int
    feed_per_tooth_mm: float
    cutting_speed_m_min: float
    raster_angle_deg: float
    choice: str
    plunge_feed_mm_min: float
    tolerance_mm: float
    stock_to_leave_mm: float
    z_span_mm: float
    max_wall_angle_deg: float
    min_flute_length_mm: float
    min_stickout_mm: float

    def to_json(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class ToolpathFigures:
    """One program's figures (``regions[].toolpath``): lengths mm, times s (motion, no tool change).

    ``time_s`` is with acceleration and corner speeds (what a re-parse of the G-code gives),
    ``time_s_feed_only`` every move at its programmed rate.
    """

    length_mm: float
    time_s: float
    time_s_feed_only: float
    cutting_mm: float
    linking_mm: float
    link_feed_mm: float
    plunge_mm: float
    rapid_mm: float
    cutting_s: float
    link_feed_s: float
    plunge_s: float
    rapid_s: float
    retracts: int
    stay_down_links: int
    retract_links: int
    points: int
    passes: int
    spacing_mm: float
    contour_mm: float

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ProgramSummary:
    """Programs run one after another: totals with transfers and tool changes."""

    length_mm: float
    time_s: float
    time_s_feed_only: float
    motion_time_s: float
    cutting_mm: float
    transfer_mm: float
    transfer_s: float
    tool_changes: int
    order: tuple[str, ...]

    def to_json(self) -> dict:
        d = asdict(self)
        d["order"] = list(self.order)
        return d


@dataclass(frozen=True)
class Baseline:
    """One way to finish the whole part that segmenting is compared against.

    Attributes
    ----------
    name : str
        One of :data:`BASELINE_NAMES`.
    tool : str
        The main tool's id.
    tool_diameter_mm : float
    summary : ProgramSummary
        Its programs run one after another (``order`` names the programs).
    description : str
    rest_tool : str or None
        ``big_tool_plus_rest``: the rest-finishing tool's id.
    rest_area_mm2 : float
        Area the main tool leaves to the rest programs (or leaves unreached).
    """

    name: str
    tool: str
    tool_diameter_mm: float
    summary: ProgramSummary
    description: str = ""
    rest_tool: str | None = None
    rest_area_mm2: float = 0.0

    def to_json(self) -> dict:
        s = self.summary
        return {
            "name": self.name,
            "tool": self.tool,
            "tool_diameter_mm": self.tool_diameter_mm,
            "length_mm": s.length_mm,
            "time_s": s.time_s,
            "time_s_feed_only": s.time_s_feed_only,
            "motion_time_s": s.motion_time_s,
            "tool_changes": s.tool_changes,
            "programs": list(s.order),
            "rest_tool": self.rest_tool,
            "rest_area_mm2": self.rest_area_mm2,
            "description": self.description,
        }


@dataclass(frozen=True)
class Comparison:
    """The manifest's ``comparison``: the region programs against the baselines.

    ``whole`` is the ``single_raster`` baseline (the manifest key ``comparison.whole``, docs/format.md);
    the reductions are ``1 - segmented / baseline`` of the totals (motion, transfers, tool changes).
    """

    whole_tool_id: str
    whole_tool_diameter_mm: float
    whole: ProgramSummary
    segmented: ProgramSummary
    baselines: tuple[Baseline, ...] = ()
    note: str = ""
    segmented_by_region: ProgramSummary | None = None

    @property
    def path_reduction(self) -> float:
        w = self.whole.length_mm
        return float(1.0 - self.segmented.length_mm / w) if w > 0 else 0.0

    @property
    def time_reduction(self) -> float:
        w = self.whole.time_s
        return float(1.0 - self.segmented.time_s / w) if w > 0 else 0.0

    @property
    def time_reduction_vs(self) -> dict:
        return {
            b.name: (float(1.0 - self.segmented.time_s / b.summary.time_s) if b.summary.time_s > 0 else 0.0)
            for b in self.baselines
        }

    def to_json(self) -> dict:
        whole = {
            "tool_diameter_mm": self.whole_tool_diameter_mm,
            "tool_id": self.whole_tool_id,
            **self.whole.to_json(),
        }
        out = {
            "whole": whole,
            "segmented": self.segmented.to_json(),
            "path_reduction": self.path_reduction,
            "time_reduction": self.time_reduction,
            "baselines": [b.to_json() for b in self.baselines],
            "time_reduction_vs": self.time_reduction_vs,
        }
        if self.segmented_by_region is not None:
            out["segmented"]["plan"] = "whole-surface raster"
            out["segmented_by_region"] = self.segmented_by_region.to_json()
        if self.note:
            out["note"] = self.note
        return out


@dataclass(frozen=True)
class Machining:
    """The job: datum, machine and library, program order and totals (``machining`` in the manifest).

    Attributes
    ----------
    datum : Datum
    machine, library, material : str
    scallop_mm : float
    tolerance_mm, mesh_tolerance_mm : float
        Tool-path tolerance (material side) and the surface mesh's chord tolerance.
    gouge_tolerance_mm : float
        How far a programmed move may dip below the dropped surface.
    order : tuple of str
        The region programs in machining order (empty without tool paths).
    programs : dict
        ``{region id: G-code file name}`` (with tool paths).
    total_time_s : float or None
    tool_changes : int or None
    """

    datum: Datum
    machine: str
    library: str
    material: str
    scallop_mm: float
    tolerance_mm: float
    mesh_tolerance_mm: float
    gouge_tolerance_mm: float
    order: tuple[str, ...] = ()
    programs: dict = field(default_factory=dict)
    total_time_s: float | None = None
    tool_changes: int | None = None

    def to_json(self) -> dict:
        return {
            **self.datum.to_json(),
            "machine": self.machine,
            "library": self.library,
            "material": self.material,
            "scallop_mm": self.scallop_mm,
            "tolerance_mm": self.tolerance_mm,
            "mesh_tolerance_mm": self.mesh_tolerance_mm,
            "gouge_tolerance_mm": self.gouge_tolerance_mm,
            "order": list(self.order),
            "programs": dict(self.programs),
            "total_time_s": self.total_time_s,
            "tool_changes": self.tool_changes,
        }
