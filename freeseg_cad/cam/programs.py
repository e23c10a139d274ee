"""The planner's path jobs: one per region program and per baseline program, and running them.

Each builder turns a choice (tool, direction, spacing) into a :class:`~freeseg_cad.cam.jobs.PathJob`
(pass offsets across the area's exact extent, contour pieces of its boundary, its membership test);
:func:`run_jobs` submits them all to the executor and gathers them in the given order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .choice import Choice
from .context import TOL, Context, GridIn, cells_xy
from .formulas import feed_mm_min, spindle_rpm
from .jobs import PathJob, PathResult, run_path_job
from .library import Tool
from .shapes import InAll, InRegion, InShape, contour_polylines, dense_rings, extent_of

__all__ = ["even_offsets", "region_job", "whole_job", "constant_scallop_job", "big_tool_jobs", "run_jobs"]

# -- path jobs -------------------------------------------------------------------------------------


def even_offsets(c0: float, c1: float, spacing: float) -> np.ndarray:
    """``c0 .. c1`` in equal steps of at most ``spacing``, the ends included."""
    if c1 <= c0:
        return np.array([c0])
    k = max(1, int(math.ceil((c1 - c0) / spacing - 1e-9)))
    return c0 + (c1 - c0) / k * np.arange(k + 1)


def _job(
    ctx: Context,
    name: str,
    tool: Tool,
    *,
    shape,
    inside,
    angle: float,
    offsets: np.ndarray,
    mesh,
    contours: bool = True,
    comment: str = "",
    spots: tuple = (),
) -> PathJob:
    """A path job over ``shape`` (xy) with passes at ``offsets`` and, optionally, contour passes
    (just inside the shape, and contact contours where the surface rises into it)."""
    a0, a1, _, _ = extent_of(shape, angle)
    n = spindle_rpm(tool, ctx.mach)
    pl = tuple(contour_polylines(shape, angle_deg=angle, pass_offsets=offsets)) if contours else ()
    gaps = np.diff(np.asarray(offsets, float))
    spacing = float(gaps.max()) if len(gaps) else tool.radius_mm
    ec = tuple(_contact_contours(ctx, shape, tool.radius_mm, spacing)) if contours else ()
    return PathJob(
        name=name,
        tool=tool,
        machine=ctx.mach,
        mesh=mesh,
        inside=inside,
        angle_deg=float(angle),
        offsets_mm=np.asarray(offsets, float),
        along_mm=(a0 - 1.0, a1 + 1.0),
        contours=pl,
        domain=ctx.an.domain,
        spindle_rpm=n,
        feed_mm_min=feed_mm_min(tool, n, ctx.mach),
        safe_z_mm=ctx.datum.safe_z_mm,
        stock_mm=ctx.stock,
        max_slope=ctx.an.max_slope,
        tol_mm=ctx.tol_mm(),
        gouge_mm=TOL.gouge_mm,
        comment=comment or f"{name}: {tool.id} D{tool.diameter_mm:g}, raster {angle:g} deg",
        spots=tuple(spots),
        edge_contours=ec,
    )


def _outward(shape, pts: np.ndarray) -> np.ndarray:
    """Unit normals of a closed densified ring pointing out of ``shape``, (m, 2)."""
    import shapely

    d = np.diff(pts, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    seg_n = np.column_stack([d[:, 1], -d[:, 0]])  # per segment; a vertex takes its two segments' mean
    prev = np.concatenate([seg_n[-1:], seg_n])  # the ring is closed: the last segment precedes the first
    nxt = np.concatenate([seg_n, seg_n[:1]])
    n = prev + nxt
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    probe = pts + 1e-3 * n
    return np.where(shapely.intersects_xy(shape, probe[:, 0], probe[:, 1])[:, None], -n, n)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the runs of True in a boolean array."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2], strict=True))


def _contact_contours(ctx: Context, shape, radius_mm: float, spacing_mm: float) -> list[np.ndarray]:
    """Contours whose ball touches the region's boundary where the surface rises into the region.

    With its centre on the boundary a ball on a slope touches the surface ``R sin(alpha)`` uphill
    (``R grad f / sqrt(1 + |grad f|^2)`` from its centre): where that is inside the region, the strip
    between the boundary and the contact line is reached neither by this region's passes (they end
    with the centre on the boundary) nor by the downhill neighbour's ball. These contours move the
    centre out by ``delta = R (grad f . n_in) / sqrt(1 + |grad f|^2)`` (into the neighbour, or
    beyond the part's open edge), then inward in even steps: the contact lines of the passes (at
    ``delta``) and of the contours are at most a step ``2 sqrt(h (2R - h)) / sqrt(1 + |grad f|^2)``
    apart across the slope, and the first is within half a step of the boundary; where ``delta`` is
    under half a step the passes' own ball leaves less than the scallop and no contour runs. Over
    a hole the centre moves out as over the part's outer edge, by less than ``R``: the ball still
    rests on the rim (and the mesh's triangles across it), never in the hole.
    """
    x0, x1, y0, y1 = ctx.an.domain
    out = []
    for ring in dense_rings(shape, step_mm=0.25):
        n = _outward(shape, ring)
        q = np.column_stack([np.clip(ring[:, 0], x0, x1), np.clip(ring[:, 1], y0, y1)])
        d = ctx.surface.derivatives(q[:, 0], q[:, 1], 1)
        g = np.column_stack([d["Su"][:, 2], d["Sv"][:, 2]])
        slope = np.sqrt(1.0 + (g * g).sum(axis=1))
        delta = radius_mm * np.maximum(-(g * n).sum(axis=1), 0.0) / slope
        if delta.max(initial=0.0) <= 0.0:
            continue
        # the passes' contact line is at delta, the boundary at 0: contact lines no farther apart
        # than a step across the slope, the first within half a step of the boundary (one-sided)
        h = ctx.st.scallop_mm
        step = np.minimum(spacing_mm, 2.0 * np.sqrt(h * (2 * radius_mm - h)) / slope)
        span = delta - 0.5 * step
        need = np.where(span > 0.0, np.ceil(np.maximum(span, 0.0) / step), 0.0).astype(np.int64)
        gap = np.where(need > 0, span / np.maximum(need, 1), 0.0)
        # the centre moves against the contact's own offset (downhill), ``off`` of it across the
        # boundary and the matching part along it: on a curved boundary (a hole's rim) a move along
        # the normal alone slides the contact along the rim and leaves a sliver where the rim turns
        # away from the slope; the part along is capped at the contact offset's own (and is none
        # at the samples next to a run, where no contour is needed)
        v = -radius_mm * g / slope[:, None]
        along = v - (v * n).sum(axis=1, keepdims=True) * n
        ratio = np.where(need > 0, 1.0 / np.maximum(delta, 1e-12), 0.0)
        for k in range(int(need.max(initial=0))):
            off = (need - k) * gap  # this ring's offset at each point (where it is needed)
            live = need > k
            for a, b in _runs(live):
                # a piece per ring count, each run one ring sample on at its own offset (past
                # a corner, into the next count's stretch): no jump of the offset inside a piece
                cuts = a + 1 + np.flatnonzero(np.diff(need[a:b]) != 0)
                for p0, p1 in zip(np.r_[a, cuts], np.r_[cuts, b], strict=True):
                    lo, hi = max(p0 - 1, 0), min(p1 + 1, len(ring))
                    o = np.full(hi - lo, off[p0])
                    o[p0 - lo : p0 - lo + (p1 - p0)] = off[p0:p1]
                    o[-1] = off[p1 - 1] if hi > p1 else o[-1]
                    if hi - lo >= 2:
                        f = np.minimum(o * ratio[lo:hi], 1.0)[:, None]
                        move = o[:, None] * n[lo:hi] + f * along[lo:hi]
                        out.append(np.round(ring[lo:hi] + move, 4))
    return out


def _shape_or_cells(ctx: Context, k: int):
    """Region k's shape; where it came out empty (a region the shapes missed), its grid cells."""
    shape = ctx.shapes[k]
    if shape is not None and not shape.is_empty:
        return shape
    import shapely

    X, Y = cells_xy(ctx.an, ctx.cells(k))
    hx, hy = 0.5 * ctx.an.px, 0.5 * ctx.an.py
    return shapely.union_all([shapely.box(x - hx, y - hy, x + hx, y + hy) for x, y in zip(X, Y, strict=True)])


def region_job(ctx: Context, k: int, c: Choice, whole_spacing: float, mesh, spots: tuple = ()) -> PathJob:
    shape = _shape_or_cells(ctx, k)
    _, _, c0, c1 = extent_of(shape, c.angle_deg)
    s = c.stepover_mm if math.isfinite(c.stepover_mm) else whole_spacing
    return _job(
        ctx,
        ctx.regions[k].id,
        c.tool,
        shape=shape,
        inside=InRegion(ctx.locate, k),
        angle=c.angle_deg,
        offsets=even_offsets(c0, c1, s),
        mesh=mesh,
        spots=spots,
    )


def whole_job(ctx: Context, c: Choice, mesh, name: str = "whole") -> PathJob:
    _, _, c0, c1 = extent_of(ctx.part, c.angle_deg)
    return _job(
        ctx,
        name,
        c.tool,
        shape=ctx.part,
        inside=InShape(ctx.an.domain, ctx.outline),
        angle=c.angle_deg,
        offsets=even_offsets(c0, c1, c.stepover_mm),
        mesh=mesh,
    )


def run_jobs(executor, jobs: Sequence[PathJob], say) -> list[PathResult]:
    """Submit every job, then gather in the given order (the same results inline or in a pool)."""
    futures = [executor.submit(run_path_job, j) for j in jobs]
    out = []
    for j, f in zip(jobs, futures, strict=True):
        out.append(f.result())
        fig = out[-1].figures
        say(f"cam: {j.name} tool path {fig.length_mm:.0f} mm, {fig.time_s:.1f} s")
    return out


# -- baselines -------------------------------------------------------------------------------------


def constant_scallop_job(ctx: Context, whole: Choice, mesh) -> PathJob:
    """The whole-surface ball with the spacing adapted pass by pass (the direction with fewer passes)."""
    from .analysis import stepover_map
    from .baselines import adaptive_offsets

    part, R = ctx.an.inside, whole.tool.radius_mm
    fits = (ctx.an.k1 * R <= ctx.st.safety)[part]
    best = None
    for ang in (0.0, 90.0):
        d = stepover_map(
            ctx.an,
            part,
            R,
            ctx.st.scallop_mm,
            ang,
            slope_correction=ctx.st.slope_correction,
            curvature_correction=ctx.st.curvature_correction,
        )
        a0, a1, c0, c1 = extent_of(ctx.part, ang)
        offs = adaptive_offsets(ctx.an, part, np.where(fits, d, np.nan), ang, (c0, c1), cap_mm=R)
        if best is None or len(offs) * (a1 - a0) < best[0]:
            best = (len(offs) * (a1 - a0), ang, offs)
    _, ang, offs = best
    return _job(
        ctx,
        "constant_scallop",
        whole.tool,
        shape=ctx.part,
        inside=InShape(ctx.an.domain, ctx.outline),
        angle=ang,
        offsets=offs,
        mesh=mesh,
        comment=f"constant_scallop: {whole.tool.id} D{whole.tool.diameter_mm:g}, raster {ang:g} deg, "
        f"{len(offs)} passes at adaptive spacing {np.diff(offs).min():.4f}-{np.diff(offs).max():.4f} mm"
        if len(offs) > 1
        else "constant_scallop",
    )


def big_tool_jobs(ctx: Context, mesh) -> tuple[list[PathJob], object]:
    """The big ball's raster over the part and the rest ball's raster over what it leaves."""
    import shapely

    from .baselines import CellMask, plan_big_tool_plus_rest

    rp = plan_big_tool_plus_rest(ctx.an, ctx.an.inside, GridIn(ctx.an, None), ctx.lib, ctx.st)
    _, _, c0, c1 = extent_of(ctx.part, rp.big_angle_deg)
    inside = InShape(ctx.an.domain, ctx.outline)
    jobs = [
        _job(
            ctx,
            "big_tool_plus_rest_1",
            rp.big,
            shape=ctx.part,
            inside=inside,
            angle=rp.big_angle_deg,
            offsets=even_offsets(c0, c1, rp.big_stepover_mm),
            mesh=mesh,
        )
    ]
    if rp.rest is not None and rp.rest_cells.any():
        an = ctx.an
        mask = CellMask(an.xs[0] - 0.5 * an.px, an.ys[0] - 0.5 * an.py, an.px, an.py, rp.rest_cells)
        X, Y = cells_xy(an, rp.rest_cells)
        box = shapely.box(X.min() - an.px, Y.min() - an.py, X.max() + an.px, Y.max() + an.py)
        _, _, r0, r1 = extent_of(box, rp.rest_angle_deg)
        jobs.append(
            _job(
                ctx,
                "big_tool_plus_rest_2",
                rp.rest,
                shape=box,
                inside=InAll((inside, mask)),
                angle=rp.rest_angle_deg,
                offsets=even_offsets(r0, r1, rp.rest_stepover_mm),
                mesh=mesh,
                contours=False,
            )
        )
    return jobs, rp
