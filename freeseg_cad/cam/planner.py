"""Per-region finishing plans, the baselines and their comparison: :func:`plan_cam`.

The stages, each a function of the previous results:

1. the request checked (:func:`_request`), the analysis grid sampled (:func:`_grid`), the regions'
   shapes found (:func:`~freeseg_cad.cam.shapes.region_shapes`), the datum fixed (:func:`make_datum`);
2. per region the tool, direction and spacing from estimates (:mod:`freeseg_cad.cam.choice`), the
   rest areas of a ball that does not fit everywhere (:mod:`freeseg_cad.cam.rest`) and the
   setup-sheet figures (reach, wall steepness);
3. with tool paths: one surface mesh, then one job per program (regions and baselines) submitted to
   the executor (:mod:`freeseg_cad.cam.jobs`), gathered in a fixed order;
4. the programs' order, transfers and totals, the baselines and the comparison
   (:mod:`freeseg_cad.cam.compare`), the notices.

Results are frozen dataclasses (:mod:`freeseg_cad.cam.results`); :class:`CamPlan` gives the
manifest's dicts, the G-code texts and the setup-sheet rows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..notices import Notice
from ..surface import BSplineSurface
from .analysis import Analysis, stepover_map
from .choice import Choice, best_per_tool, min_stepover, region_angles, trade_tool_changes
from .compare import machining_order, summarise
from .context import (
    TOL,
    WORK_ZEROS,
    Context,
    GridIn,
    Tolerances,
    build_context,
    cells_xy,
    check_request,
    contour_length,
    make_datum,
)
from .formulas import RegionLike, feed_mm_min, gouge_free_tools, spindle_rpm
from .jobs import PathJob, PathResult
from .library import Machine, Tool, ToolLibrary
from .mesh import build_surface_mesh
from .plan import CamPlan, RegionPlan
from .programs import big_tool_jobs, constant_scallop_job, region_job, run_jobs, whole_job
from .rest import covered_by_neighbours, rest_figures, rest_maps, rest_notice, zone_cells
from .results import Comparison, Machining, RegionCam, RestFigures
from .shapes import InRegion, InShape

__all__ = [
    "RegionLike",
    "RegionPlan",
    "CamPlan",
    "plan_cam",
    "surface_raster",
    "make_datum",
    "WORK_ZEROS",
    "Tolerances",
    "TOL",
]


# -- choosing --------------------------------------------------------------------------------------


def _fit_radius(an: Analysis, sel: np.ndarray, rho_points: float | None) -> float | None:
    """The tightest concave radius an area's ball must fit: its points' and its grid cells' (the
    cells see the surface between the points, e.g. where a region's edge runs into a tighter spot)."""
    kmax = float(an.k1[sel].max(initial=0.0))
    radii = [r for r in (rho_points, 1.0 / kmax if kmax > 1e-9 else None) if r is not None]
    return min(radii) if radii else None


def _reaching(cands: Sequence[Tool], an: Analysis, sel: np.ndarray, shape) -> Sequence[Tool]:
    """The balls whose contact reaches across the region (the smallest of ``cands`` when none does).

    On a wall of slope ``alpha`` a ball touches the surface ``R sin(alpha)`` from its centre. The
    contact contours move the centre out by that much where the surface falls out of the region, but
    where the region is narrower than that offset (its width: the diameter of its largest inscribed
    circle) the centre then stands over the neighbour, where the drop-cutter lifts the ball on the
    neighbour's surface, and a strip of the region keeps its material. Such a ball is not offered.
    """
    import shapely

    if shape is None or len(cands) < 2 or not sel.any() or shapely.area(shape) <= 0.0:
        return cands  # (a region the shapes missed: its cells stand in for it elsewhere)

    width = 2.0 * float(shapely.length(shapely.maximum_inscribed_circle(shape, 0.01)))
    sin_a = float(np.sin(np.arctan(np.hypot(an.fx[sel], an.fy[sel]).max())))
    fit = [t for t in cands if t.radius_mm * sin_a <= width]
    return fit or list(cands[:1])


def whole_tool_of(ctx: Context) -> Tool:
    """The largest ball that fits the whole part (its regions' radii and its grid); the smallest if none."""
    radii = [r.min_radius_of_curvature_mm for r in ctx.regions if r.min_radius_of_curvature_mm is not None]
    rho = _fit_radius(ctx.an, ctx.an.inside, min(radii) if radii else None)
    return (gouge_free_tools(ctx.lib, rho) or ctx.lib.tools[:1])[-1]


def _choose(ctx: Context, whole: Tool) -> tuple[list[Choice], list[dict]]:
    """Per region the chosen tool, direction and spacing, and its options per tool (for trades)."""
    chosen, options = [], []
    for k, r in enumerate(ctx.regions):
        sel = ctx.cells(k)
        if not sel.any():  # too small for the grid: the whole-surface tool and spacing
            options.append({})
            chosen.append(Choice(whole, 0.0, float("nan"), 0.0))
            continue
        cands = (
            gouge_free_tools(ctx.lib, _fit_radius(ctx.an, sel, r.min_radius_of_curvature_mm))
            or ctx.lib.tools[:1]
        )
        if ctx.choice == "fastest":  # "largest" is the paper's rule: the largest gouge-free ball
            cands = _reaching(cands, ctx.an, sel, ctx.shapes[k])
        best = best_per_tool(
            ctx.an,
            GridIn(ctx.an, k),
            sel,
            cands,
            region_angles(*cells_xy(ctx.an, sel)),
            ctx.st,
            contour_mm=contour_length(ctx.shapes[k]),
        )
        options.append(best)
        if ctx.choice == "largest":
            chosen.append(best[cands[-1].id])
        else:
            chosen.append(best.fastest())
    if ctx.choice == "fastest":
        chosen = trade_tool_changes(chosen, options, ctx.mach.tool_change_s)
    return chosen, options


def _reach(an: Analysis, sel: np.ndarray, radius_mm: float, stock_mm: float) -> dict:
    """Z span, steepest wall, flute length and stick-out a region needs (setup sheet)."""
    from scipy import ndimage

    if not sel.any():
        return {
            "z_span_mm": 0.0,
            "max_wall_angle_deg": 0.0,
            "min_flute_length_mm": 0.0,
            "min_stickout_mm": 0.0,
        }
    it = max(1, int(math.ceil(radius_mm / min(an.px, an.py))))
    near = ndimage.binary_dilation(sel, iterations=it) & an.inside
    span = float(an.z[near].max() + stock_mm - an.z[sel].min())
    alpha = float(np.arctan(np.hypot(an.fx[sel], an.fy[sel]).max()))
    flute = radius_mm * (1.0 - math.cos(alpha)) + stock_mm
    return {
        "z_span_mm": round(span, 4),
        "max_wall_angle_deg": round(math.degrees(alpha), 2),
        "min_flute_length_mm": round(flute, 4),
        "min_stickout_mm": round(span, 4),
    }


def _region_cam(
    ctx: Context, tool: Tool, *, stepover: float, angle: float, label: str, rest: RestFigures, reach: dict
) -> RegionCam:
    n = spindle_rpm(tool, ctx.mach)
    f = feed_mm_min(tool, n, ctx.mach)
    return RegionCam(
        tool_type="ball",
        tool_diameter_mm=float(tool.diameter_mm),
        spindle_rpm=float(n),
        feed_mm_min=float(f),
        stepover_mm=float(round(stepover, 6)),
        scallop_height_mm=float(ctx.h),
        depth_of_cut_mm=float(min(ctx.lib.depth_of_cut_mm, tool.max_depth_of_cut_mm)),
        rest_area_mm2=float(round(rest.area_mm2, 6)),
        rest_max_height_mm=float(round(rest.max_height_mm, 6)),
        rest_ball_radius_mm=rest.ball_radius_mm,
        tool_id=tool.id,
        tool_number=int(tool.number),
        flutes=int(tool.flutes),
        feed_per_tooth_mm=float(round(f / (tool.flutes * n), 6)),
        cutting_speed_m_min=float(round(math.pi * tool.diameter_mm * n / 1000.0, 3)),
        raster_angle_deg=float(angle),
        choice=label,
        plunge_feed_mm_min=float(round(round(f, 1) * ctx.mach.plunge_feed_fraction, 1)),
        tolerance_mm=float(ctx.tol_mm()),
        stock_to_leave_mm=0.0,
        **reach,
    )


def _respace(ctx: Context, cells: np.ndarray, c: Choice, zone: np.ndarray) -> Choice:
    """The spacing over an area's cells outside a rest zone (the ball barely fits around a spot it
    cannot reach; tightening the whole area's spacing for those cells would not finish them)."""
    sel = cells & ~zone
    if not sel.any():
        return c
    d_map = stepover_map(
        ctx.an,
        sel,
        c.tool.radius_mm,
        ctx.st.scallop_mm,
        c.angle_deg,
        slope_correction=ctx.st.slope_correction,
        curvature_correction=ctx.st.curvature_correction,
    )
    d = min_stepover(d_map, ctx.an.k1[sel], c.tool.radius_mm, ctx.st.safety)
    return Choice(c.tool, c.angle_deg, d, c.estimate_s) if math.isfinite(d) and d > c.stepover_mm else c


def _rests(ctx: Context, chosen: list[Choice]) -> tuple[list[RestFigures], list[Notice]]:
    """Rest figures and notices per region; ``chosen`` is respaced in place where a region has rest.
    A tight spot on a region's edge that a neighbour's smaller ball finishes is no rest."""
    rests, notes = [], []
    covered = covered_by_neighbours(ctx.an, [c.tool.radius_mm for c in chosen])
    for k, (r, c) in enumerate(zip(ctx.regions, chosen, strict=True)):
        sel = ctx.cells(k)
        maps = rest_maps(
            ctx.surface,
            ctx.an,
            sel,
            InRegion(ctx.locate, k),
            c.tool.radius_mm,
            threshold_mm=ctx.h,
            covered=covered[k],
        )
        rest = rest_figures(maps, ctx.an, sel, c.tool, ctx.lib)
        rests.append(rest)
        if rest.area_mm2 > 0:
            notes.append(rest_notice(r.id, rest, c.tool, ctx.lib))
            chosen[k] = _respace(ctx, sel, c, zone_cells(maps, ctx.an))
    return rests, notes


# -- comparison ------------------------------------------------------------------------------------


def _summary(names, results: Sequence[PathResult], mach: Machine, seq=None):
    progs = [r.program for r in results]
    figs = [r.figures for r in results]
    return summarise(names, progs, figs, list(range(len(results))) if seq is None else seq, mach)


def _baselines(
    ctx: Context, whole: Tool, whole_sum, cs: PathResult | None, big: list[PathResult], rp
) -> tuple:
    from .results import Baseline

    out = [
        Baseline(
            "single_raster",
            whole.id,
            float(whole.diameter_mm),
            whole_sum,
            "one raster over the whole part, one step-over (the tightest spot's)",
        )
    ]
    if cs is not None:
        out.append(
            Baseline(
                "constant_scallop",
                whole.id,
                float(whole.diameter_mm),
                _summary(["constant_scallop"], [cs], ctx.mach),
                "the same ball, pass spacing adapted pass by pass so the scallop holds everywhere",
            )
        )
    if big:
        names = [f"big_tool_plus_rest_{i + 1}" for i in range(len(big))]
        area = float(rp.rest_cells.sum() * ctx.an.cell_mm2)
        out.append(
            Baseline(
                "big_tool_plus_rest",
                rp.big.id,
                float(rp.big.diameter_mm),
                _summary(names, big, ctx.mach),
                "the fastest ball over the whole part where it "
                "finishes well, rest finishing of the other spots with the largest ball that fits",
                rest_tool=None if rp.rest is None else rp.rest.id,
                rest_area_mm2=area,
            )
        )
    return tuple(out)


def _compare(
    ctx: Context,
    region_res: list[PathResult],
    whole: Tool,
    whole_res: PathResult,
    baselines: tuple,
    *,
    one_raster_if_slower: bool,
) -> Comparison:
    ids = [r.id for r in ctx.regions]
    seq = machining_order([r.program for r in region_res])
    seg = _summary(ids, region_res, ctx.mach, seq)
    whole_sum = baselines[0].summary
    c = Comparison(whole.id, float(whole.diameter_mm), whole_sum, seg, baselines)
    if one_raster_if_slower and seg.time_s > whole_sum.time_s:
        extra = seg.time_s - whole_sum.time_s
        note = (
            f"segmenting would take {extra:.1f} s ({extra / whole_sum.time_s:.1%}) longer than one raster "
            f"with {whole.id}: the plan is the whole-surface raster (whole.nc)"
        )
        c = Comparison(whole.id, float(whole.diameter_mm), whole_sum, whole_sum, baselines, note, seg)
    return c


def _fallback(
    ctx: Context, chosen, options, results, labels, whole: Tool, whole_spacing, mesh, executor, say
):
    """Regions whose own tool came out slower than the whole-surface tool switch to it (real paths)."""
    idx = [k for k, c in enumerate(chosen) if c.tool.id != whole.id and whole.id in options[k]]
    alt = run_jobs(
        executor, [region_job(ctx, k, options[k][whole.id], whole_spacing, mesh) for k in idx], say
    )
    for k, res in zip(idx, alt, strict=True):
        if res.figures.time_s < results[k].figures.time_s:
            chosen[k], results[k], labels[k] = options[k][whole.id], res, "whole-tool fallback"


def _faster_notices(c: Comparison) -> list[Notice]:
    """A ``baseline_faster`` notice for each baseline that finishes the part sooner than the plan
    recommended (the region programs, or the single raster where they lost to it)."""
    recommended = c.segmented.time_s
    what = "the region programs" if c.segmented_by_region is None else "the single raster recommended"
    out = []
    for b in c.baselines:
        t = b.summary.time_s
        if (b.name == "single_raster" and c.segmented_by_region is not None) or not (0.0 < t < recommended):
            continue
        out.append(
            Notice(
                "baseline_faster",
                f"the {b.name} baseline ({b.tool}"
                + (f" + {b.rest_tool}" if b.rest_tool else "")
                + f") finishes the part in {t / 60:.1f} min, {1.0 - t / recommended:.1%} less than "
                f"{what} ({recommended / 60:.1f} min; comparison.baselines): consider machining it that way",
            )
        )
    return out


# -- the plan --------------------------------------------------------------------------------------


def _region_plans(ctx: Context, chosen, labels, rests, results=None, spacings=None) -> tuple[RegionPlan, ...]:
    plans = []
    for k, (r, c) in enumerate(zip(ctx.regions, chosen, strict=True)):
        res = None if results is None else results[k]
        d = spacings[k] if spacings is not None else c.stepover_mm
        cam = _region_cam(
            ctx,
            c.tool,
            stepover=d,
            angle=c.angle_deg,
            label=labels[k],
            rest=rests[k],
            reach=_reach(ctx.an, ctx.cells(k), c.tool.radius_mm, ctx.stock),
        )
        plans.append(
            RegionPlan(
                r.id,
                r.kind,
                c.tool,
                cam,
                None if res is None else res.figures,
                c.estimate_s,
                None if res is None else res.program,
                rests[k],
            )
        )
    return tuple(plans)


def _machining(ctx: Context, mesh_tol: float, comp: Comparison | None) -> Machining:
    order = comp.segmented.order if comp is not None else ()
    return Machining(
        ctx.datum,
        ctx.mach.name,
        ctx.lib.name,
        ctx.lib.material,
        ctx.h,
        ctx.tol_mm(),
        mesh_tol,
        TOL.gouge_mm,
        tuple(order),
        {r.id: f"{r.id}.nc" for r in ctx.regions} if comp is not None else {},
        None if comp is None else comp.segmented.time_s,
        None if comp is None else comp.segmented.tool_changes,
    )


def _spacing(job: PathJob) -> float:
    o = np.asarray(job.offsets_mm)
    return float(np.diff(o).max()) if len(o) > 1 else float("nan")


def _with_paths(
    ctx: Context,
    chosen,
    options,
    rests,
    whole_c: Choice,
    *,
    executor,
    baselines: bool,
    never_slower: bool,
    say,
) -> tuple:
    """Mesh, jobs, comparison: (region plans, whole plan, comparison, baseline programs, info)."""
    span = max(ctx.an.domain[1] - ctx.an.domain[0], ctx.an.domain[3] - ctx.an.domain[2])
    mesh = build_surface_mesh(
        ctx.surface, tol_mm=max(TOL.mesh * ctx.h, 1e-4), max_edge_mm=min(2.0, span / 10)
    )
    if ctx.outline is not None:
        mesh = mesh.within(ctx.part)
    say(
        f"cam: mesh {mesh.n_triangles} triangles, chord error {mesh.tol_mm * 1e3:.1f} µm, lifted "
        f"{mesh.lift_mm * 1e3:.1f} µm"
    )
    wjob = whole_job(ctx, whole_c, mesh)
    jobs = [region_job(ctx, k, c, _spacing(wjob), mesh, rests[k].spots) for k, c in enumerate(chosen)] + [
        wjob
    ]
    extra, rp = [], None
    if baselines:
        big_jobs, rp = big_tool_jobs(ctx, mesh)
        extra = [constant_scallop_job(ctx, whole_c, mesh), *big_jobs]
    res = run_jobs(executor, jobs + extra, say)
    n = len(ctx.regions)
    region_res, whole_res, cs, big = res[:n], res[n], (res[n + 1] if extra else None), res[n + 2 :]
    labels = [ctx.choice] * n
    whole_sum = _summary(["whole"], [whole_res], ctx.mach)
    base = _baselines(ctx, whole_c.tool, whole_sum, cs, big, rp)
    comp = _compare(ctx, region_res, whole_c.tool, whole_res, base, one_raster_if_slower=False)
    if ctx.choice == "fastest" and never_slower and comp.segmented.time_s > comp.whole.time_s:
        say("cam: segmented plan slower than the whole surface: trying the whole-surface tool per region")
        _fallback(ctx, chosen, options, region_res, labels, whole_c.tool, _spacing(wjob), mesh, executor, say)
    comp = _compare(
        ctx,
        region_res,
        whole_c.tool,
        whole_res,
        base,
        one_raster_if_slower=ctx.choice == "fastest" and never_slower,
    )
    spacings = [
        r.figures.spacing_mm if r.figures.passes > 1 else c.stepover_mm
        for r, c in zip(region_res, chosen, strict=True)
    ]
    plans = _region_plans(ctx, chosen, labels, rests, region_res, spacings)
    progs = {}
    for j, r in zip(extra, res[n + 1 :], strict=True):
        progs[f"{j.name}.nc"] = (
            r.program,
            f"baseline {j.name}; library {ctx.lib.name}, machine {ctx.mach.name}",
        )
    info = {
        "mesh_triangles": mesh.n_triangles,
        "mesh_chord_error_mm": mesh.tol_mm,
        "mesh_lift_mm": mesh.lift_mm,
        "drops": {j.name: r.drops for j, r in zip(jobs + extra, res, strict=True)},
    }
    return plans, whole_res, comp, progs, info


def plan_cam(
    surface: BSplineSurface,
    regions: Sequence[RegionLike],
    locate: Callable[[np.ndarray], np.ndarray],
    *,
    tools: ToolLibrary | str | Path | None = None,
    machine: Machine | str | Path | None = None,
    scallop_mm: float = 0.05,
    toolpaths: bool = True,
    outline=None,
    work_zero: str = "cloud",
    work_offset: str = "G54",
    executor=None,
    progress: Callable[[str], None] | None = None,
    choice: str = "fastest",
    never_slower: bool = True,
    baselines: bool = True,
    analysis_pitch_mm: float | None = None,
    slope_correction: bool = True,
    curvature_correction: bool = True,
) -> CamPlan:
    """Plan the finishing of every region, the baselines, and their comparison.

    Parameters
    ----------
    surface : BSplineSurface
        Graph ``z = f(x, y)``, ``u = x``, ``v = y``, mm.
    regions : sequence of RegionLike
        ``id``, ``kind``, ``area_mm2``, ``min_radius_of_curvature_mm`` (None: nowhere concave); an
        optional ``polygon`` (shapely, xy) is used as the region's shape.
    locate : callable
        ``(n, 2) xy -> (n,) int``: the index into ``regions`` of the region holding each point, -1
        outside the part (a :class:`~freeseg_cad.locate.Locator`, which pickles to worker processes).
    tools, machine : library/profile, a TOML path, a preset name or None (default preset)
    scallop_mm : float
        Target scallop height, mm (:func:`~freeseg_cad.cam.formulas.check_scallop_mm`).
    toolpaths : bool
        Compute the tool paths, the ``toolpath`` entries, baselines and comparison. The path jobs
        drop the ball with :class:`~freeseg_cad.cam.dropcutter.BallDropper` (numpy, the same
        contacts as opencamlib's drop cutter, which the tests use as the reference).
    outline : shapely Polygon, optional
        The part's outline in xy (holes allowed); None: the surface's domain box. Paths stay inside
        it and the tool centre reaches it.
    work_zero : {"cloud", "top-centre", "corner"}
        Program zero (:func:`make_datum`); program coordinates = cloud - ``plan.offset_mm``.
    work_offset : str
        ``"G54"`` ... ``"G59"``.
    executor : concurrent.futures.Executor, optional
        Runs the path jobs (default: :class:`~freeseg_cad.executor.InlineExecutor`).
    progress : callable(str), optional
    choice : {"fastest", "largest"}
        Per region the gouge-free ball of least estimated time, or the largest gouge-free ball
        (the paper's rule). A region no ball fits gets the smallest ball and rest areas.
    never_slower : bool
        With ``fastest``: if the region programs come out slower than the single raster, regions
        fall back to the whole-surface tool where that is faster; if still slower, the plan
        recommended is the single raster (``comparison["segmented"]["plan"]``, with the region
        programs' sum under ``segmented_by_region`` and a ``note``).
    baselines : bool
        Also compute the ``constant_scallop`` and ``big_tool_plus_rest`` baselines' paths.
    analysis_pitch_mm : float, optional
        Grid of the analysis (default ``span / 250``, 0.05-0.5 mm).
    slope_correction, curvature_correction : bool
        Step-over corrections (docs/cam.md); both off: the plane formula.

    Returns
    -------
    CamPlan

    Raises
    ------
    InputError
        Bad scallop height, work zero or offset, bad regions.
    ValueError
        ``locate`` returns something other than (n,) region indices.
    """
    say = progress or (lambda s: None)
    t_start = time.perf_counter()
    lib, mach, h, regions = check_request(tools, machine, scallop_mm, choice, regions, work_zero, work_offset)
    ctx = build_context(
        surface,
        regions,
        locate,
        lib,
        mach,
        h,
        outline=outline,
        work_zero=work_zero,
        work_offset=work_offset,
        choice=choice,
        pitch=analysis_pitch_mm,
        slope_correction=slope_correction,
        curvature_correction=curvature_correction,
    )
    say(
        f"cam: analysis grid {ctx.an.labels.shape[0]} x {ctx.an.labels.shape[1]}, safe height "
        f"Z{ctx.datum.safe_z_mm:.3f} (cloud)"
    )
    whole_tool = whole_tool_of(ctx)
    chosen, options = _choose(ctx, whole_tool)
    whole_c = _whole_choice(ctx, whole_tool, outline)
    rests, notes = _rests(ctx, chosen)
    for r, c in zip(regions, chosen, strict=True):
        say(
            f"cam: {r.id} {r.kind}: {c.tool.id} raster {c.angle_deg:g} deg, "
            f"step-over {c.stepover_mm:.3f} mm, estimate {c.estimate_s:.1f} s"
        )
    info = {"plan_s": time.perf_counter() - t_start}
    whole_cam = _region_cam(
        ctx,
        whole_tool,
        stepover=whole_c.stepover_mm,
        angle=whole_c.angle_deg,
        label="whole",
        rest=RestFigures(),
        reach=_reach(ctx.an, ctx.an.inside, whole_tool.radius_mm, ctx.stock),
    )
    if not toolpaths:
        plans = _region_plans(ctx, chosen, [choice] * len(regions), rests)
        whole = RegionPlan("whole", "whole", whole_tool, whole_cam, None, whole_c.estimate_s)
        return CamPlan(
            plans, whole, None, lib, mach, h, _machining(ctx, TOL.mesh * h, None), tuple(notes), {}, info
        )
    return _plan_with_paths(
        ctx,
        (chosen, options, rests, whole_c, whole_tool, whole_cam),
        notes,
        info,
        executor=executor,
        baselines=baselines,
        never_slower=never_slower,
        say=say,
    )


def _whole_choice(ctx: Context, whole_tool: Tool, outline):
    """The single raster's choice: the whole-surface tool's best angle and step-over, tightened
    around the spots its ball cannot reach."""
    whole_c = best_per_tool(
        ctx.an,
        GridIn(ctx.an, None),
        ctx.an.inside,
        [whole_tool],
        [0.0, 90.0],
        ctx.st,
        contour_mm=contour_length(ctx.part),
    )[whole_tool.id]
    maps = rest_maps(
        ctx.surface,
        ctx.an,
        ctx.an.inside,
        InShape(ctx.an.domain, outline),
        whole_tool.radius_mm,
        threshold_mm=ctx.h,
    )
    if maps:  # the single raster is not tightened around spots its ball cannot reach either
        whole_c = _respace(ctx, ctx.an.inside, whole_c, zone_cells(maps, ctx.an))
    return whole_c


def _plan_with_paths(ctx: Context, chosen_all, notes, info, *, executor, baselines, never_slower, say):
    """The tool paths of a plan (:func:`plan_cam` with ``toolpaths``): the region programs, the
    baselines, their comparison."""
    from ..executor import InlineExecutor

    chosen, options, rests, whole_c, whole_tool, whole_cam = chosen_all
    t0 = time.perf_counter()
    plans, whole_res, comp, progs, more = _with_paths(
        ctx,
        chosen,
        options,
        rests,
        whole_c,
        executor=executor or InlineExecutor(),
        baselines=baselines,
        never_slower=never_slower,
        say=say,
    )
    info.update(more, toolpath_s=time.perf_counter() - t0)
    whole_cam = _region_cam(
        ctx,
        whole_tool,
        stepover=whole_res.figures.spacing_mm,
        angle=whole_c.angle_deg,
        label="whole",
        rest=RestFigures(),
        reach=whole_cam_reach(whole_cam),
    )
    whole = RegionPlan(
        "whole", "whole", whole_tool, whole_cam, whole_res.figures, whole_c.estimate_s, whole_res.program
    )
    notes += _faster_notices(comp)
    h = ctx.h
    return CamPlan(
        plans,
        whole,
        comp,
        ctx.lib,
        ctx.mach,
        h,
        _machining(ctx, TOL.mesh * h, comp),
        tuple(notes),
        progs,
        info,
    )


def whole_cam_reach(cam: RegionCam) -> dict:
    """The reach figures of a :class:`RegionCam` (to rebuild it with another spacing)."""
    return {
        k: getattr(cam, k)
        for k in ("z_span_mm", "max_wall_angle_deg", "min_flute_length_mm", "min_stickout_mm")
    }


def surface_raster(
    surface: BSplineSurface,
    tool: Tool | str,
    *,
    tools: ToolLibrary | str | Path | None = None,
    machine: Machine | str | Path | None = None,
    scallop_mm: float = 0.05,
    angle_deg: float = 0.0,
    mesh=None,
) -> PathResult:
    """One ball's raster over the whole surface (a single-raster baseline for any tool, e.g. for the
    benchmarks): the step-over the ball needs at its tightest fitting spot, contours on the edges.

    Parameters
    ----------
    surface : BSplineSurface
    tool : Tool or str
        A tool, or the id of one of ``tools``.
    tools, machine : as :func:`plan_cam`
    scallop_mm, angle_deg : float
    mesh : SurfaceMesh, optional
        Reused when given (it depends on the surface and the scallop only).

    Returns
    -------
    PathResult
        ``program``, ``figures`` (``spacing_mm`` is the step-over), ``drops``.
    """
    from ..executor import InlineExecutor
    from .analysis import stepover_map

    lib, mach, h, regions = check_request(tools, machine, scallop_mm, "fastest", [_Whole()], "cloud", "G54")
    tool = lib.by_id(tool) if isinstance(tool, str) else tool
    ctx = build_context(
        surface,
        regions,
        lambda xy: np.zeros(len(xy), np.int64),
        lib,
        mach,
        h,
        outline=None,
        work_zero="cloud",
        work_offset="G54",
        choice="fastest",
        pitch=None,
        slope_correction=True,
        curvature_correction=True,
    )
    d = stepover_map(ctx.an, ctx.an.inside, tool.radius_mm, ctx.st.scallop_mm, angle_deg)
    s = min_stepover(d, ctx.an.k1[ctx.an.inside], tool.radius_mm, ctx.st.safety)
    if mesh is None:
        span = max(ctx.an.domain[1] - ctx.an.domain[0], ctx.an.domain[3] - ctx.an.domain[2])
        mesh = build_surface_mesh(surface, tol_mm=max(TOL.mesh * h, 1e-4), max_edge_mm=min(2.0, span / 10))
    job = whole_job(ctx, Choice(tool, angle_deg, s if math.isfinite(s) else tool.radius_mm, 0.0), mesh)
    return run_jobs(InlineExecutor(), [job], lambda _: None)[0]


class _Whole:
    id, kind, area_mm2, min_radius_of_curvature_mm = "whole", "convex", 0.0, None
