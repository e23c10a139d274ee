"""Per-region finishing parameters, the tool choice, and the whole-surface comparison.

The formulas live in :mod:`freeseg_cad.cam.formulas`.

The tool of each region minimises the estimated finishing time among its gouge-free balls
(estimate: the region's raster clipped on a label grid, 3D length at the feed plus links and
retracts by the same rules as the real paths); the tool-change time is then traded off by
merging rarely used tools. The real paths follow (:mod:`freeseg_cad.cam.toolpath`); if the
segmented plan comes out slower than the whole surface, the regions fall back to the whole-surface
tool where that is faster.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..constants import KINDS
from ..errors import CamError, InputError
from ..surface import BSplineSurface
from .compare import compare_plans, whole_instead
from .formulas import (
    RegionLike,
    cross_curvature,
    feed_mm_min,
    gouge_free_tools,
    spindle_rpm,
    stepover_mm,
    whole_surface_tool,
)
from .gcode import Program, write_gcode
from .library import Machine, Tool, ToolLibrary, load_machine, load_tools
from .toolpath import (
    DropCutter,
    build_program,
    build_surface_mesh,
    drop_segments,
    order_segments,
    raster_segments,
    rotate,
)

__all__ = ["RegionLike", "RegionPlan", "CamPlan", "plan_cam", "raster_program", "surface_raster"]


# -- results ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RegionPlan:
    """The finishing plan of one region (or of the whole surface, ``id == "whole"``).

    Attributes
    ----------
    id, kind : str
    tool : Tool
    cam : dict
        DESIGN.md's keys (``tool_type``, ``tool_diameter_mm``, ``spindle_rpm``, ``feed_mm_min``,
        ``stepover_mm``, ``scallop_height_mm``, ``depth_of_cut_mm``) and ``tool_id``,
        ``tool_number``, ``flutes``, ``feed_per_tooth_mm``, ``cutting_speed_m_min``,
        ``raster_angle_deg``, ``choice``; every value a float or a str.
    toolpath : dict or None
        ``length_mm``, ``time_s`` (motion, without tool changes: what a re-parse of the G-code
        gives), ``cutting_mm``, ``linking_mm``, ``link_feed_mm``, ``plunge_mm``, ``rapid_mm``, their
        times, ``retracts``, ``stay_down_links``, ``retract_links``, ``points``.
    estimate_s : float
        The planner's estimate of the motion time (the basis of the tool choice).
    program : Program or None
    """

    id: str
    kind: str
    tool: Tool
    cam: dict
    toolpath: dict | None
    estimate_s: float
    program: Program | None = None


@dataclass(frozen=True)
class CamPlan:
    """Per-region plans, the whole-surface baseline and their comparison.

    Attributes
    ----------
    regions : tuple of RegionPlan
        In the order of the ``regions`` given.
    whole : RegionPlan
        One tool over the whole surface.
    comparison : dict or None
        DESIGN.md's ``comparison`` (None without tool paths): ``whole`` {tool_diameter_mm,
        length_mm, time_s, ...}, ``segmented`` {length_mm, time_s, ...}, ``path_reduction``,
        ``time_reduction`` = 1 - segmented / whole. Times include the tool changes (one for the
        whole surface, one per distinct tool when segmented) and the rapid transfers between
        region programs (regions grouped by tool, largest first).
    library : ToolLibrary
    machine : Machine
    scallop_mm : float
    info : dict
        Mesh size, drop counts, timings of the stages (s).
    """

    regions: tuple[RegionPlan, ...]
    whole: RegionPlan
    comparison: dict | None
    library: ToolLibrary
    machine: Machine
    scallop_mm: float
    info: dict

    def region(self, region_id: str) -> RegionPlan:
        for r in self.regions:
            if r.id == region_id:
                return r
        raise KeyError(region_id)

    def write_gcode(self, folder: str | Path) -> list[Path]:
        """Write ``Rxx.nc`` per region and ``whole.nc`` into ``folder`` (created if missing).

        Returns
        -------
        list of Path
            The region files in region order, then ``whole.nc``.

        Raises
        ------
        CamError
            The plan was made with ``toolpaths=False``.
        """
        if self.whole.program is None:
            raise CamError("this plan has no tool paths: plan with toolpaths=True to write G-code")
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        out = []
        for r in (*self.regions, self.whole):
            c = r.cam
            head = (
                f"region {r.id} ({r.kind}); scallop {c['scallop_height_mm']:g} mm, step-over "
                f"{c['stepover_mm']:.4f} mm, raster {c['raster_angle_deg']:g} deg, "
                f"depth {c['depth_of_cut_mm']:g} mm\n"
                f"library {self.library.name}, machine {self.machine.name}"
            )
            out.append(write_gcode(r.program, folder / f"{r.id}.nc", header=head))
        return out


# -- planning --------------------------------------------------------------------------------------


@dataclass
class _Analysis:
    xs: np.ndarray
    ys: np.ndarray
    px: float
    py: float
    labels: np.ndarray  # (nx, ny) int
    z: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    fxx: np.ndarray
    fxy: np.ndarray
    fyy: np.ndarray
    domain: tuple[float, float, float, float]

    @property
    def k1(self) -> np.ndarray:
        """Largest principal curvature (positive concave) of the graph at the grid points, 1/mm."""
        fx, fy = self.fx, self.fy
        E, F, G = 1 + fx * fx, fx * fy, 1 + fy * fy
        w = np.sqrt(1 + fx * fx + fy * fy)
        L, M, N = self.fxx / w, self.fxy / w, self.fyy / w
        det = E * G - F * F
        K = (L * N - M * M) / det
        H = (E * N + G * L - 2 * F * M) / (2 * det)
        return H + np.sqrt(np.maximum(H * H - K, 0.0))

    def lookup(self, xy: np.ndarray) -> np.ndarray:
        x0, _, y0, _ = self.domain
        i = np.clip(((xy[:, 0] - x0) / self.px).astype(np.int64), 0, len(self.xs) - 1)
        j = np.clip(((xy[:, 1] - y0) / self.py).astype(np.int64), 0, len(self.ys) - 1)
        return self.labels[i, j]

    def height(self, xy: np.ndarray) -> np.ndarray:
        x0, _, y0, _ = self.domain
        i = np.clip(((xy[:, 0] - x0) / self.px).astype(np.int64), 0, len(self.xs) - 1)
        j = np.clip(((xy[:, 1] - y0) / self.py).astype(np.int64), 0, len(self.ys) - 1)
        return self.z[i, j]


def _analysis(surface: BSplineSurface, locate, n_regions: int, pitch: float) -> _Analysis:
    x0, x1, y0, y1 = surface.domain
    nx = max(4, int(math.ceil((x1 - x0) / pitch)))
    ny = max(4, int(math.ceil((y1 - y0) / pitch)))
    px, py = (x1 - x0) / nx, (y1 - y0) / ny
    xs = x0 + (np.arange(nx) + 0.5) * px
    ys = y0 + (np.arange(ny) + 0.5) * py
    d = surface.grid_derivatives(xs, ys, 2)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    labels = _call_locate(locate, np.column_stack([X.ravel(), Y.ravel()]), n_regions).reshape(nx, ny)
    return _Analysis(
        xs,
        ys,
        px,
        py,
        labels,
        d["S"][..., 2],
        d["Su"][..., 2],
        d["Sv"][..., 2],
        d["Suu"][..., 2],
        d["Suv"][..., 2],
        d["Svv"][..., 2],
        (x0, x1, y0, y1),
    )


def _call_locate(locate, xy: np.ndarray, n_regions: int) -> np.ndarray:
    out = np.asarray(locate(xy))
    if out.shape != (len(xy),) or not np.issubdtype(out.dtype, np.integer):
        raise ValueError(f"locate must return ({len(xy)},) integers, got {out.shape} {out.dtype}")
    if len(out) and (out.min() < 0 or out.max() >= n_regions):
        raise ValueError(f"locate returned region indices outside 0..{n_regions - 1}")
    return out


@dataclass(frozen=True)
class _Choice:
    tool: Tool
    angle_deg: float
    stepover_mm: float
    estimate_s: float


def _region_angles(X: np.ndarray, Y: np.ndarray) -> list[float]:
    angles = [0.0, 90.0]
    if len(X) >= 3:
        cov = np.cov(np.vstack([X, Y]))
        w, v = np.linalg.eigh(cov)
        major = v[:, int(np.argmax(w))]
        a = math.degrees(math.atan2(major[1], major[0])) % 180.0
        a = round(a, 1)
        if min(abs(a - 0), abs(a - 90), abs(a - 180)) > 5.0 and w.max() > 1.2 * w.min():
            angles.append(a)
    return angles


def _extent(X: np.ndarray, Y: np.ndarray, angle: float, grow: float) -> tuple[float, float, float, float]:
    ac = rotate(np.column_stack([X, Y]), angle)
    return (ac[:, 0].min() - grow, ac[:, 0].max() + grow, ac[:, 1].min() - grow, ac[:, 1].max() + grow)


def _estimate_time(
    an: _Analysis,
    inside,
    sel: np.ndarray,
    *,
    angle: float,
    spacing: float,
    feed: float,
    machine: Machine,
    ft_factor: float,
) -> float:
    """Estimated motion time (s) of one region's raster: 3D pass length at the feed, links and retracts."""
    X, Y = np.meshgrid(an.xs, an.ys, indexing="ij")
    grow = 0.71 * max(an.px, an.py)
    ext = _extent(X[sel], Y[sel], angle, grow)
    seg = raster_segments(
        inside,
        angle_deg=angle,
        spacing_mm=spacing,
        extent=ext,
        domain=an.domain,
        sample_mm=max(an.px, an.py),
        bisect=3,
    )
    if len(seg) == 0:
        return 0.0
    cut = float(seg.lengths_mm.sum()) * ft_factor / feed * 60.0
    order, rev = order_segments(seg.p0, seg.p1)
    a = np.where(rev[:, None], seg.p1[order], seg.p0[order])
    b = np.where(rev[:, None], seg.p0[order], seg.p1[order])
    ends, starts = b[:-1], a[1:]
    gap = np.linalg.norm(starts - ends, axis=1)
    ze, zs = an.height(ends), an.height(starts)
    fpl = feed * machine.plunge_feed_fraction
    zr = np.maximum(ze, zs) + machine.clearance_mm
    t_ret = (
        (zr - ze) + gap + (zr - zs - machine.plunge_mm)
    ) / machine.rapid_mm_min * 60.0 + machine.plunge_mm / fpl * 60.0
    t_down = np.hypot(gap, zs - ze) * ft_factor / feed * 60.0
    ok = np.asarray(inside(0.5 * (ends + starts)), bool)
    links = np.where(ok, np.minimum(t_down, t_ret), t_ret).sum()
    approach = (
        2.0 * (machine.clearance_mm + machine.plunge_mm) / machine.rapid_mm_min * 60.0
        + machine.plunge_mm / fpl * 60.0
    )
    return float(cut + links + approach)


def _min_stepover(d: np.ndarray, k1: np.ndarray, radius_mm: float, safety: float) -> float:
    """The smallest step-over over the points where the ball is gouge-free (``R <= safety / k1``).

    Elsewhere (a concave spot tighter than the ball, which the region's min radius missed, or any
    spot for a tool planned over a whole surface it does not fit) the ball cannot finish the
    surface anyway, the drop cutter keeps it out, and the spacing there would crowd towards 0.
    """
    d = np.asarray(d, float)
    ok = np.isfinite(d) & (k1 * radius_mm <= safety * (1 + 1e-9))
    if not ok.any():
        raise CamError("the ball fits nowhere on this area (every concave section is tighter than it)")
    return float(d[ok].min())


def _cam_dict(
    tool: Tool,
    machine: Machine,
    library: ToolLibrary,
    *,
    stepover: float,
    scallop: float,
    angle: float,
    choice: str,
) -> dict:
    n = spindle_rpm(tool, machine)
    f = feed_mm_min(tool, n, machine)
    return {
        "tool_type": "ball",
        "tool_diameter_mm": float(tool.diameter_mm),
        "spindle_rpm": float(n),
        "feed_mm_min": float(f),
        "stepover_mm": float(round(stepover, 6)),
        "scallop_height_mm": float(scallop),
        "depth_of_cut_mm": float(min(library.depth_of_cut_mm, tool.max_depth_of_cut_mm)),
        "tool_id": tool.id,
        "tool_number": float(tool.number),
        "flutes": float(tool.flutes),
        "feed_per_tooth_mm": float(round(f / (tool.flutes * n), 6)),
        "cutting_speed_m_min": float(round(math.pi * tool.diameter_mm * n / 1000.0, 3)),
        "raster_angle_deg": float(angle),
        "choice": choice,
    }


def raster_program(
    name: str,
    tool: Tool,
    machine: Machine,
    *,
    dropper: DropCutter,
    inside: Callable[[np.ndarray], np.ndarray],
    extent: tuple[float, float, float, float],
    domain: tuple[float, float, float, float],
    spacing_mm: float,
    angle_deg: float,
    tol_mm: float,
) -> tuple[Program, dict]:
    """The finishing raster of one area as a linked program.

    Parameters
    ----------
    name : str
    tool : Tool
    machine : Machine
    dropper : DropCutter
        The tool's drop cutter on the whole surface's mesh.
    inside : callable
        ``(n, 2) -> (n,) bool`` of the area.
    extent : (a0, a1, c0, c1)
        The area's extent along and across the passes, mm.
    domain : (x0, x1, y0, y1)
    spacing_mm : float
        Largest pass spacing (the step-over).
    angle_deg : float
    tol_mm : float
        Tool-path tolerance (sampling and simplification), mm.

    Returns
    -------
    program : Program
    toolpath : dict
        :meth:`MotionStats.as_dict` plus ``stay_down_links``, ``retract_links``, ``points`` and
        ``spacing_mm`` (the pass spacing made even across the area).
    """
    n = spindle_rpm(tool, machine)
    f = feed_mm_min(tool, n, machine)
    seg = raster_segments(
        inside,
        angle_deg=angle_deg,
        spacing_mm=spacing_mm,
        extent=extent,
        domain=domain,
        sample_mm=min(0.25, spacing_mm / 2),
    )
    order, rev = order_segments(seg.p0, seg.p1)
    a = np.where(rev[:, None], seg.p1[order], seg.p0[order])
    b = np.where(rev[:, None], seg.p0[order], seg.p1[order])
    step = min(1.0, tool.radius_mm)
    polys = drop_segments(dropper, a, b, step_mm=step, tol_mm=tol_mm)
    prog, info = build_program(
        name,
        polys,
        dropper=dropper,
        inside=inside,
        tool=tool,
        spindle_rpm=n,
        feed_mm_min=f,
        machine=machine,
        step_mm=step,
        tol_mm=tol_mm,
        comment=f"{name}: {tool.id} D{tool.diameter_mm:g}, raster {angle_deg:g} deg, "
        f"spacing {seg.spacing_mm:.4f} mm",
    )
    tp = prog.stats().as_dict()
    tp.update(info)
    tp["points"] = int(len(prog.xyz))
    tp["spacing_mm"] = float(seg.spacing_mm)
    return prog, tp


def surface_raster(
    surface: BSplineSurface,
    tool: Tool,
    machine: Machine,
    *,
    scallop_mm: float = 0.05,
    angle_deg: float = 0.0,
    mesh=None,
    threads: int = 2,
    slope_correction: bool = True,
    analysis_pitch_mm: float | None = None,
    safety_factor: float = 0.9,
) -> tuple[Program, dict]:
    """One tool's raster over the whole surface (the baseline of :func:`plan_cam`, for any tool).

    The step-over is the smallest over the surface's analysis grid, as for the whole-surface
    baseline, among the points where the ball is gouge-free (``R <= safety_factor / k1``); the
    tool need not be gouge-free everywhere (the drop cutter keeps it above the surface and leaves
    material where it does not fit).

    Returns
    -------
    program : Program
    toolpath : dict
        As :func:`raster_program`, plus ``stepover_mm`` (planned) and ``mesh_triangles``.
    """
    x0, x1, y0, y1 = surface.domain
    span = max(x1 - x0, y1 - y0)
    pitch = analysis_pitch_mm or float(np.clip(span / 250.0, 0.05, 0.5))
    an = _analysis(surface, lambda xy: np.zeros(len(xy), np.int64), 1, pitch)
    kappa, cosa = cross_curvature(an.fx, an.fy, an.fxx, an.fxy, an.fyy, angle_deg)
    if not slope_correction:
        cosa = np.ones_like(cosa)
    d = _min_stepover(
        stepover_mm(tool.radius_mm, scallop_mm, kappa, cosa), an.k1, tool.radius_mm, safety_factor
    )
    if mesh is None:
        mesh = build_surface_mesh(
            surface, tol_mm=max(0.1 * scallop_mm, 1e-4), max_edge_mm=min(2.0, span / 10)
        )
    dc = DropCutter(mesh, tool.radius_mm, threads=threads)
    ext = _extent(np.array([x0, x1, x0, x1]), np.array([y0, y0, y1, y1]), angle_deg, 0.0)
    prog, tp = raster_program(
        "whole",
        tool,
        machine,
        dropper=dc,
        inside=lambda xy: np.ones(len(xy), bool),
        extent=ext,
        domain=an.domain,
        spacing_mm=d,
        angle_deg=angle_deg,
        tol_mm=max(0.1 * scallop_mm, 1e-4),
    )
    tp["stepover_mm"] = d
    tp["mesh_triangles"] = mesh.n_triangles
    tp["drops"] = dc.drops
    return prog, tp


def plan_cam(
    surface: BSplineSurface,
    regions: Sequence[RegionLike],
    locate: Callable[[np.ndarray], np.ndarray],
    *,
    tools: ToolLibrary | str | Path | None = None,
    machine: Machine | str | Path | None = None,
    scallop_mm: float = 0.05,
    toolpaths: bool = True,
    progress: Callable[[str], None] | None = None,
    choice: str = "fastest",
    never_slower: bool = True,
    threads: int = 2,
    analysis_pitch_mm: float | None = None,
    slope_correction: bool = True,
    curvature_correction: bool = True,
) -> CamPlan:
    """Plan the finishing of every region and of the whole surface.

    Parameters
    ----------
    surface : BSplineSurface
        Graph ``z = f(x, y)``, ``u = x``, ``v = y``, mm.
    regions : sequence of RegionLike
        ``id``, ``kind``, ``area_mm2``, ``min_radius_of_curvature_mm`` (None: nowhere concave).
    locate : callable
        ``(n, 2) xy -> (n,) int``: the index into ``regions`` of the region holding each point
        (the regions tile the domain).
    tools, machine : library/profile, a TOML path, a preset name or None (default preset)
    scallop_mm : float
        Scallop height, mm.
    toolpaths : bool
        Compute the tool paths (opencamlib), the ``toolpath`` entries and the comparison.
    progress : callable(str), optional
    choice : {"fastest", "largest"}
        Per region, the gouge-free ball of least estimated time, or the largest gouge-free ball
        (the paper's rule).
    never_slower : bool
        With ``choice="fastest"``: if the segmented plan is slower than the whole surface, regions
        fall back to the whole-surface tool where that is faster (their real paths compared); if
        it still is (the same tool everywhere, so only the per-region links and retracts differ),
        the plan recommended is the whole-surface raster: ``comparison["segmented"]`` is then
        the whole raster's figures (``"plan": "whole-surface raster"``, reductions 0), the
        per-region sum stays under ``comparison["segmented_by_region"]`` with a ``note``.
    threads : int
        opencamlib threads.
    analysis_pitch_mm : float, optional
        Grid of the per-point curvature and slope analysis (default ``span / 250``, 0.05-0.5 mm).
    slope_correction : bool
        Shrink the xy pass spacing by the cosine of the slope across the passes (the scallop is
        then held on steep walls too). False: curvature correction only, as CAM systems that
        apply the scallop step-over in the drive plane do (for comparison, docs/cam.md).
    curvature_correction : bool
        Use the two-circle geometry with the curvature across the passes. False: the plane
        formula ``2 sqrt(h (2R - h))`` (with both corrections off: a drive-plane raster's
        step-over, for comparison).

    Returns
    -------
    CamPlan

    Raises
    ------
    InputError
        Bad scallop height, bad regions.
    CamError
        A region no tool can finish without gouging.
    """
    import time

    say = progress or (lambda s: None)
    t_start = time.perf_counter()
    lib = tools if isinstance(tools, ToolLibrary) else load_tools(tools)
    mach = machine if isinstance(machine, Machine) else load_machine(machine)
    if choice not in ("fastest", "largest"):
        raise InputError(f"choice {choice!r}: give 'fastest' or 'largest'")
    if not (isinstance(scallop_mm, (int, float)) and math.isfinite(scallop_mm) and scallop_mm > 0):
        raise InputError(f"scallop height {scallop_mm!r} mm: give a positive number such as 0.05")
    rmin_tool = lib.tools[0].radius_mm
    if scallop_mm >= rmin_tool:
        raise InputError(
            f"scallop height {scallop_mm:g} mm is not below the smallest ball radius {rmin_tool:g} mm "
            f"({lib.tools[0].id}): give a smaller --scallop-mm"
        )
    regions = list(regions)
    if not regions:
        raise InputError("no regions to plan")
    ids = [r.id for r in regions]
    if len(set(ids)) != len(ids):
        raise InputError(f"region ids repeat: {ids}")
    for r in regions:
        if r.kind not in KINDS:
            raise InputError(f"region {r.id}: kind {r.kind!r} is not one of {', '.join(KINDS)}")
    h = float(scallop_mm)
    x0, x1, y0, y1 = surface.domain
    span = max(x1 - x0, y1 - y0)
    pitch = analysis_pitch_mm or float(np.clip(span / 250.0, 0.05, 0.5))
    an = _analysis(surface, locate, len(regions), pitch)
    for _ in range(2):
        counts = np.bincount(an.labels.ravel(), minlength=len(regions))
        if counts.min() > 0:
            break
        pitch /= 2
        an = _analysis(surface, locate, len(regions), pitch)
    counts = np.bincount(an.labels.ravel(), minlength=len(regions))
    X, Y = np.meshgrid(an.xs, an.ys, indexing="ij")
    say(f"cam: analysis grid {an.labels.shape[0]} x {an.labels.shape[1]} at {pitch:.3f} mm")

    for r in regions:
        if not gouge_free_tools(lib, r.min_radius_of_curvature_mm):
            f = lib.gouge_safety_factor
            raise CamError(
                f"region {r.id}: min concave radius {r.min_radius_of_curvature_mm:.4g} mm allows a ball "
                f"radius of at most {f * r.min_radius_of_curvature_mm:.4g} mm (safety factor {f:g}); "
                f"the smallest tool of {lib.path} is {lib.tools[0].id} (D{lib.tools[0].diameter_mm:g}): "
                "add a smaller ball"
            )
    whole_tool = whole_surface_tool(lib, regions)
    safety = lib.gouge_safety_factor
    feeds = {t.id: feed_mm_min(t, spindle_rpm(t, mach), mach) for t in lib.tools}

    def plan_area(
        sel: np.ndarray, inside, cands: Sequence[Tool], angles: Sequence[float]
    ) -> dict[str, _Choice]:
        """Best (angle, step-over, estimate) per candidate tool over the points ``sel``."""
        best: dict[str, _Choice] = {}
        derivs = (an.fx[sel], an.fy[sel], an.fxx[sel], an.fxy[sel], an.fyy[sel])
        k1 = an.k1[sel]
        for ang in angles:
            kappa, cosa = cross_curvature(*derivs, ang)
            if not slope_correction:
                cosa = np.ones_like(cosa)
            if not curvature_correction:
                kappa = np.zeros_like(kappa)
            t = math.radians(ang)
            ft = derivs[0] * math.cos(t) + derivs[1] * math.sin(t)
            ft_factor = float(np.mean(np.sqrt(1 + ft * ft)))
            for tool in cands:
                d = _min_stepover(stepover_mm(tool.radius_mm, h, kappa, cosa), k1, tool.radius_mm, safety)
                est = _estimate_time(
                    an,
                    inside,
                    sel,
                    angle=ang,
                    spacing=d,
                    feed=feeds[tool.id],
                    machine=mach,
                    ft_factor=ft_factor,
                )
                c = _Choice(tool, ang, d, est)
                if tool.id not in best or est < best[tool.id].estimate_s:
                    best[tool.id] = c
        return best

    # -- per region: candidates and estimates
    per_region: list[dict[str, _Choice]] = []
    chosen: list[_Choice] = []
    for i, r in enumerate(regions):
        cands = gouge_free_tools(lib, r.min_radius_of_curvature_mm)
        sel = an.labels == i
        if counts[i] == 0:
            # too small for the analysis grid: the whole-surface tool and the surface's step-over
            per_region.append({})
            chosen.append(_Choice(whole_tool, 0.0, float("nan"), 0.0))
            continue
        inside = (lambda k: lambda xy: an.lookup(xy) == k)(i)
        best = plan_area(sel, inside, cands, _region_angles(X[sel], Y[sel]))
        per_region.append(best)
        if choice == "largest":
            chosen.append(best[cands[-1].id])
        else:
            chosen.append(min(best.values(), key=lambda c: (c.estimate_s, -c.tool.diameter_mm)))
    # -- trade tool changes: drop a tool whose regions lose less than a tool change elsewhere
    if choice == "fastest" and mach.tool_change_s > 0:
        changed = True
        while changed:
            changed = False
            used = {c.tool.id for c in chosen}
            for tid in sorted(used, key=lambda t: sum(c.estimate_s for c in chosen if c.tool.id == t)):
                others = used - {tid}
                if not others:
                    break
                idx = [k for k, c in enumerate(chosen) if c.tool.id == tid and per_region[k]]
                alt = {}
                for k in idx:
                    opts = [per_region[k][o] for o in others if o in per_region[k]]
                    if not opts:
                        break
                    alt[k] = min(opts, key=lambda c: c.estimate_s)
                else:
                    extra = sum(alt[k].estimate_s - chosen[k].estimate_s for k in idx)
                    if extra < mach.tool_change_s:
                        for k in idx:
                            chosen[k] = alt[k]
                        changed = True
                        break
    # -- whole surface
    all_sel = np.ones_like(an.labels, bool)
    whole_best = plan_area(all_sel, lambda xy: np.ones(len(xy), bool), [whole_tool], [0.0, 90.0])[
        whole_tool.id
    ]
    t_plan = time.perf_counter() - t_start
    for r, c in zip(regions, chosen, strict=True):
        say(
            f"cam: {r.id} {r.kind}: {c.tool.id} (D{c.tool.diameter_mm:g}) raster {c.angle_deg:g} deg, "
            f"step-over {c.stepover_mm:.3f} mm, estimate {c.estimate_s:.1f} s"
        )
    say(
        f"cam: whole surface {whole_tool.id} (D{whole_tool.diameter_mm:g}), "
        f"estimate {whole_best.estimate_s:.1f} s"
    )

    def region_plan(k: int, r, c: _Choice, program=None, tp=None, label="") -> RegionPlan:
        d = c.stepover_mm if math.isfinite(c.stepover_mm) else whole_best.stepover_mm
        cam = _cam_dict(
            c.tool,
            mach,
            lib,
            stepover=d if tp is None else tp.get("spacing_mm", d),
            scallop=h,
            angle=c.angle_deg,
            choice=label or choice,
        )
        return RegionPlan(
            r.id if r is not None else "whole",
            r.kind if r is not None else "whole",
            c.tool,
            cam,
            tp,
            c.estimate_s,
            program,
        )

    if not toolpaths:
        plans = tuple(region_plan(k, r, c) for k, (r, c) in enumerate(zip(regions, chosen, strict=True)))
        whole = region_plan(-1, None, whole_best, label="whole")
        return CamPlan(plans, whole, None, lib, mach, h, {"plan_s": t_plan})

    # -- tool paths
    t0 = time.perf_counter()
    mesh = build_surface_mesh(surface, tol_mm=max(0.1 * h, 1e-4), max_edge_mm=min(2.0, span / 10))
    say(f"cam: mesh {mesh.n_triangles} triangles, chord error {mesh.tol_mm * 1e3:.1f} µm")
    droppers: dict[str, DropCutter] = {}

    def dropper(tool: Tool) -> DropCutter:
        if tool.id not in droppers:
            droppers[tool.id] = DropCutter(mesh, tool.radius_mm, threads=threads)
        return droppers[tool.id]

    grow = 0.71 * max(an.px, an.py)
    tol_path = max(0.1 * h, 1e-4)

    def real(name: str, c: _Choice, sel: np.ndarray | None, inside) -> tuple[Program, dict]:
        if sel is None or not sel.any():
            ext = _extent(np.array([x0, x1, x0, x1]), np.array([y0, y0, y1, y1]), c.angle_deg, 0.0)
        else:
            ext = _extent(X[sel], Y[sel], c.angle_deg, grow)
        spacing = c.stepover_mm if math.isfinite(c.stepover_mm) else whole_best.stepover_mm
        return raster_program(
            name,
            c.tool,
            mach,
            dropper=dropper(c.tool),
            inside=inside,
            extent=ext,
            domain=an.domain,
            spacing_mm=spacing,
            angle_deg=c.angle_deg,
            tol_mm=tol_path,
        )

    def locate_in(k: int):
        return lambda xy: _call_locate(locate, np.asarray(xy, float).reshape(-1, 2), len(regions)) == k

    results: list[tuple[Program, dict]] = []
    for k, (r, c) in enumerate(zip(regions, chosen, strict=True)):
        results.append(real(r.id, c, an.labels == k, locate_in(k)))
        say(f"cam: {r.id} tool path {results[-1][1]['length_mm']:.0f} mm, {results[-1][1]['time_s']:.1f} s")
    whole_prog, whole_tp = real(
        "whole", whole_best, None, lambda xy: np.ones(len(np.asarray(xy).reshape(-1, 2)), bool)
    )
    say(f"cam: whole tool path {whole_tp['length_mm']:.0f} mm, {whole_tp['time_s']:.1f} s")
    labels = [choice] * len(regions)

    comparison = compare_plans(regions, chosen, results, whole_best, whole_tp, mach)
    if (
        choice == "fastest"
        and never_slower
        and comparison["segmented"]["time_s"] > comparison["whole"]["time_s"]
    ):
        say("cam: segmented plan slower than the whole surface: trying the whole-surface tool per region")
        for k, (r, c) in enumerate(zip(regions, chosen, strict=True)):
            if c.tool.id == whole_tool.id or not per_region[k]:
                continue
            alt = per_region[k][whole_tool.id]
            res = real(r.id, alt, an.labels == k, locate_in(k))
            if res[1]["time_s"] < results[k][1]["time_s"]:
                chosen[k], results[k], labels[k] = alt, res, "whole-tool fallback"
        comparison = compare_plans(regions, chosen, results, whole_best, whole_tp, mach)
        if comparison["segmented"]["time_s"] > comparison["whole"]["time_s"]:
            comparison = whole_instead(comparison)
            say(f"cam: {comparison['note']}")
    plans = []
    for k, (r, c) in enumerate(zip(regions, chosen, strict=True)):
        prog, tp = results[k]
        plans.append(region_plan(k, r, c, prog, dict(tp), label=labels[k]))
    whole = region_plan(-1, None, whole_best, whole_prog, dict(whole_tp), label="whole")
    info = {
        "plan_s": t_plan,
        "toolpath_s": time.perf_counter() - t0,
        "mesh_triangles": mesh.n_triangles,
        "mesh_chord_error_mm": mesh.tol_mm,
        "drops": {tid: d.drops for tid, d in droppers.items()},
        "tiles": {tid: d.n_tiles for tid, d in droppers.items()},
        "mesh": mesh,
    }
    return CamPlan(tuple(plans), whole, comparison, lib, mach, h, info)
