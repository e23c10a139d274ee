"""One finishing program as an independent job: picklable inputs, a module-level function.

:func:`run_path_job` is what the planner submits to a :class:`concurrent.futures.Executor` (inline,
a local process pool, a Dask cluster): a :class:`PathJob` holds only arrays and small frozen
dataclasses (the mesh's arrays, the tool, the machine, a picklable membership test, the raster's
pass offsets, the contour polylines), and the job builds its own drop cutters. The result
depends on nothing else, so an inline run and a process pool give the same programs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .clearance import Clearance
from .dropcutter import BallDropper
from .gcode import Program
from .library import Machine, Tool
from .mesh import SurfaceMesh
from .raster import Segments, passes_at
from .results import ToolpathFigures
from .toolpath import build_program, drop_segments, order_segments

__all__ = ["PathJob", "PathResult", "run_path_job"]


@dataclass(frozen=True)
class PathJob:
    """Everything one program needs.

    Attributes
    ----------
    name : str
        Program name ("R01", "whole", ...).
    tool : Tool
    machine : Machine
    mesh : SurfaceMesh
        The whole surface's mesh (the ball cannot gouge a neighbour).
    inside : callable
        ``(n, 2) -> (n,) bool`` of the area (picklable for a process pool).
    angle_deg : float
        Raster direction.
    offsets_mm : (k,) float
        The passes' offsets across the direction (rotated ``c``).
    along_mm : (a0, a1)
        Extent along the passes.
    contours : tuple of (m, 2) float
        Contour polylines (xy) cut with the tool centre on them.
    edge_contours : tuple of (m, 2) float
        Contact contours (their centres may lie beyond the area's boundary, so that the ball's
        contact point reaches it where the surface rises into the area): cut without the
        membership test.
    spots : tuple of (x, y)
        Rest spots: a fed plunge to the drop height there (the ball's best position in a spot it
        cannot finish; a raster pass need not come near it).
    domain : (x0, x1, y0, y1)
    spindle_rpm, feed_mm_min : float
    safe_z_mm, stock_mm, max_slope : float
        The job's safe height, the finishing stock and the surface's steepest slope (rapids).
    tol_mm, gouge_mm : float
        Tool-path tolerance on the material and on the gouge side.
    comment : str
    """

    name: str
    tool: Tool
    machine: Machine
    mesh: SurfaceMesh
    inside: object
    angle_deg: float
    offsets_mm: np.ndarray
    along_mm: tuple[float, float]
    contours: tuple
    domain: tuple[float, float, float, float]
    spindle_rpm: float
    feed_mm_min: float
    safe_z_mm: float
    stock_mm: float
    max_slope: float
    tol_mm: float
    gouge_mm: float
    comment: str = ""
    spots: tuple = ()
    edge_contours: tuple = ()


@dataclass(frozen=True)
class PathResult:
    """A job's program and figures (``drops``: drop-cutter calls, for the benchmarks)."""

    program: Program
    figures: ToolpathFigures
    drops: int


def _raster(job: PathJob) -> Segments:
    offs = np.asarray(job.offsets_mm, float)
    spacing = float(np.diff(offs).max()) if len(offs) > 1 else 0.0
    sample = min(0.25, spacing / 2) if spacing > 0 else 0.25
    seg = passes_at(
        job.inside, offs, angle_deg=job.angle_deg, along=job.along_mm, domain=job.domain, sample_mm=sample
    )
    if len(seg) == 0 and len(offs) > 1:  # a sliver between two passes: one through its middle
        seg = passes_at(
            job.inside,
            0.5 * (offs[:-1] + offs[1:]),
            angle_deg=job.angle_deg,
            along=job.along_mm,
            domain=job.domain,
            sample_mm=sample,
        )
    return seg


def _contour_runs(job: PathJob, dropper: BallDropper, step: float) -> list[np.ndarray]:
    """Dropped contour polylines, cut where a sample falls outside the area (the edge contours whole)."""
    out = []
    for pl in job.edge_contours:
        pl = np.asarray(pl, float)
        if len(pl) >= 2:
            parts = drop_segments(
                dropper, pl[:-1], pl[1:], step_mm=step, tol_mm=job.tol_mm, gouge_mm=job.gouge_mm
            )
            out.append(np.concatenate([parts[0]] + [p[1:] for p in parts[1:]]))
    for pl in job.contours:
        pl = np.asarray(pl, float)
        parts = drop_segments(
            dropper, pl[:-1], pl[1:], step_mm=step, tol_mm=job.tol_mm, gouge_mm=job.gouge_mm
        )
        pts = np.concatenate([parts[0]] + [p[1:] for p in parts[1:]]) if parts else np.zeros((0, 3))
        ok = np.asarray(job.inside(np.round(pts[:, :2], 4)), bool) if len(pts) else np.zeros(0, bool)
        cuts = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
        for a, b in zip(cuts[::2], cuts[1::2], strict=True):
            if b - a >= 2:
                out.append(pts[a:b])
    return out


def _figures(prog: Program, info: dict, seg: Segments, contour_mm: float) -> ToolpathFigures:
    st = prog.stats()
    return ToolpathFigures(
        length_mm=st.length_mm,
        time_s=st.time_s,
        time_s_feed_only=st.time_s_feed_only,
        cutting_mm=st.cutting_mm,
        linking_mm=st.linking_mm,
        link_feed_mm=st.link_feed_mm,
        plunge_mm=st.plunge_mm,
        rapid_mm=st.rapid_mm,
        cutting_s=st.cutting_s,
        link_feed_s=st.link_feed_s,
        plunge_s=st.plunge_s,
        rapid_s=st.rapid_s,
        retracts=st.retracts,
        stay_down_links=int(info["stay_down_links"]),
        retract_links=int(info["retract_links"]),
        points=int(len(prog.xyz)),
        passes=int(len(seg)),
        spacing_mm=float(seg.spacing_mm),
        contour_mm=float(contour_mm),
    )


def run_path_job(job: PathJob) -> PathResult:
    """Compute one finishing program: passes, contours, drops, order, links, safe motion."""
    tool, m = job.tool, job.machine
    dropper = BallDropper(job.mesh, tool.radius_mm)
    step = min(1.0, tool.radius_mm)
    seg = _raster(job)
    pieces = drop_segments(dropper, seg.p0, seg.p1, step_mm=step, tol_mm=job.tol_mm, gouge_mm=job.gouge_mm)
    contours = _contour_runs(job, dropper, step)
    contour_mm = float(sum(np.linalg.norm(np.diff(c[:, :2], axis=0), axis=1).sum() for c in contours))
    pieces += contours
    if job.spots:
        xy = np.asarray(job.spots, float).reshape(-1, 2)
        xy = xy[np.asarray(job.inside(np.round(xy, 4)), bool)]
        pieces += [np.array([[x, y, z]]) for (x, y), z in zip(xy, dropper.drop(xy), strict=True)]
    if pieces:
        a = np.array([p[0, :2] for p in pieces])
        b = np.array([p[-1, :2] for p in pieces])
        order, rev = order_segments(a, b)
        pieces = [pieces[i][::-1] if r else pieces[i] for i, r in zip(order, rev, strict=True)]
    clear = Clearance(
        job.mesh,
        tool.radius_mm,
        stock_mm=job.stock_mm,
        traverse_mm=m.clearance_mm,
        approach_mm=max(m.plunge_mm, 1e-3),
        max_slope=job.max_slope,
    )
    prog, info = build_program(
        job.name,
        pieces,
        dropper=dropper,
        clearance=clear,
        inside=job.inside,
        tool=tool,
        spindle_rpm=job.spindle_rpm,
        feed_mm_min=job.feed_mm_min,
        machine=m,
        safe_z_mm=job.safe_z_mm,
        step_mm=step,
        tol_mm=job.tol_mm,
        gouge_mm=job.gouge_mm,
        comment=job.comment,
    )
    return PathResult(prog, _figures(prog, info, seg, contour_mm), dropper.drops + clear.drops)
