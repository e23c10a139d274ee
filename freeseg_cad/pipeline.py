"""The whole job: cloud -> fit -> curvature -> kinds -> regions -> CAM plan, as one result."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cloud import PointCloud, read_cloud
from .constants import KINDS
from .curvature import Curvature, classify, planar_curvature, surface_curvature
from .errors import InputError
from .fit import FitOptions, FitResult, fit_surface
from .progress import null_progress

__all__ = ["SegmentationResult", "segment", "analyse"]


@dataclass(frozen=True)
class SegmentationResult:
    """Everything one run computed.

    Attributes
    ----------
    cloud : PointCloud
    fit : FitResult
    curvature : Curvature
        At every input point (on the fitted surface at its (u, v)).
    kinds : (n,) int8
        0 convex (incl. planar), 1 concave, 2 saddle (:data:`freeseg_cad.constants.KINDS`).
    planar_k : float
        The planar curvature used, 1/mm.
    segmentation : freeseg_cad.regions.Segmentation or None
        None when only the analysis ran (:func:`analyse`).
    cam : freeseg_cad.cam.CamPlan or None
    options : dict
    timings_s : dict
        Seconds per stage.
    """

    cloud: PointCloud
    fit: FitResult
    curvature: Curvature
    kinds: np.ndarray
    planar_k: float
    segmentation: object | None = None
    cam: object | None = None
    options: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)

    @property
    def surface(self):
        """The fitted :class:`~freeseg_cad.surface.BSplineSurface`."""
        return self.fit.surface

    @property
    def regions(self) -> tuple:
        """The regions (each with ``.id``, ``.kind``, ``.face`` a trimmed ``cadquery.Face``, ...)."""
        return () if self.segmentation is None else self.segmentation.regions

    @property
    def kind_names(self) -> np.ndarray:
        return np.asarray(KINDS, dtype=object)[self.kinds]

    def export(self, outdir: str | Path, *, force: bool = False, solid: bool = False, report: bool = True,
               progress=None) -> Path:
        """Write the OUTDIR of DESIGN.md (atomically; see :func:`freeseg_cad.export.write_outdir`)."""
        from .export import write_outdir

        return write_outdir(self, outdir, force=force, solid=solid, report=report, progress=progress)


def _as_cloud(cloud) -> PointCloud:
    if isinstance(cloud, PointCloud):
        return cloud
    if isinstance(cloud, (str, Path)):
        return read_cloud(cloud)
    return PointCloud.from_array(cloud)


def analyse(cloud, *, smoothing: float | None = None, progress=None) -> SegmentationResult:
    """Read (if a path), fit, and classify: the first half of :func:`segment`.

    Parameters
    ----------
    cloud : PointCloud, path or (n, 3) array
    smoothing : float, optional
        Fixed relative smoothing (see :class:`~freeseg_cad.fit.FitOptions`); default GCV.
    """
    progress = progress or null_progress
    t = {}
    t0 = time.perf_counter()
    c = _as_cloud(cloud)
    t["read"] = time.perf_counter() - t0
    progress(f"read {c.n} points")
    t0 = time.perf_counter()
    fit = fit_surface(c.points, FitOptions(smoothing=smoothing))
    t["fit"] = time.perf_counter() - t0
    progress(f"fitted a {fit.surface.n_poles[0]} x {fit.surface.n_poles[1]}-pole B-spline "
             f"(max deviation {fit.max_deviation_mm * 1e3:.1f} µm, rms {fit.rms_deviation_mm * 1e3:.2f} µm)")
    t0 = time.perf_counter()
    curv = _curvature_at_points(fit)
    u0, u1, v0, v1 = fit.surface.domain
    pk = planar_curvature(float(np.hypot(u1 - u0, v1 - v0)))
    kinds = classify(curv, planar_k=pk)
    t["curvature"] = time.perf_counter() - t0
    progress("curvature and kinds: " + ", ".join(f"{np.mean(kinds == i):.0%} {k}" for i, k in enumerate(KINDS)))
    return SegmentationResult(c, fit, curv, kinds, pk, options={"smoothing": smoothing}, timings_s=t)


def _curvature_at_points(fit: FitResult) -> Curvature:
    """Curvature at each point (:func:`freeseg_cad.curvature.sample_curvature`: separable on a grid,
    on the fit's uniform knots otherwise)."""
    from .curvature import sample_curvature

    return sample_curvature(fit)


def _stage_reporter(progress):
    """Adapt ``progress(message)`` to the stages' ``progress(stage, fraction)``: one line a stage."""
    seen = set()

    def report(stage: str, fraction: float | None = None) -> None:
        if stage not in seen:
            seen.add(stage)
            progress(stage)

    return report


def segment(
    cloud,
    *,
    clusters: str | int = "auto",
    boundary: str = "refined",
    scallop_mm: float = 0.05,
    tools=None,
    machine=None,
    toolpaths: bool = True,
    smoothing: float | None = None,
    seed: int = 0,
    progress=None,
) -> SegmentationResult:
    """Segment a measured free-form surface into machining regions (the paper's method).

    Parameters
    ----------
    cloud : PointCloud, path or (n, 3) array
        x, y, z in mm.
    clusters : "auto" or int
        Fuzzy c-means clusters per kind (auto: chosen by the validity index).
    boundary : "refined" or "paper"
        Region boundaries: the paper's plain Voronoi cells of the cluster centres, or the refined
        mode that follows the kind boundaries (default).
    scallop_mm : float
        Scallop height of the finishing passes, mm.
    tools, machine : path, preset name or loaded library, optional
        Tool library and machine profile (TOML); default: carbide ball mills in 6061.
    toolpaths : bool
        Compute finishing tool paths and the whole-vs-segmented comparison.
    seed : int
        Seed of the clustering (results are deterministic for a seed).

    Returns
    -------
    SegmentationResult
    """
    progress = progress or null_progress
    if boundary not in ("refined", "paper"):
        raise InputError(f"--boundary {boundary!r}: choose 'refined' or 'paper'")
    if clusters != "auto":
        try:
            clusters = int(clusters)
        except (TypeError, ValueError):
            raise InputError(f"--clusters {clusters!r}: give 'auto' or a whole number >= 1") from None
        if clusters < 1 or clusters > 200:
            raise InputError(f"--clusters {clusters}: give 'auto' or 1 to 200")
    if not (np.isfinite(scallop_mm) and 0.0005 <= scallop_mm <= 5.0):
        raise InputError(f"--scallop-mm {scallop_mm}: give a scallop height from 0.0005 to 5 mm")
    t_read = time.perf_counter()
    cloud = _as_cloud(cloud)  # a bad cloud is reported before anything else is loaded
    t_read = time.perf_counter() - t_read
    from .cam import load_machine, load_tools

    tool_lib = load_tools(tools) if not hasattr(tools, "tools") else tools
    mach = load_machine(machine) if not hasattr(machine, "max_spindle_rpm") else machine
    res = analyse(cloud, smoothing=smoothing, progress=progress)
    t = dict(res.timings_s)
    t["read"] = t_read
    t0 = time.perf_counter()
    from .cam import plan_cam
    from .regions import segment_surface
    from .workers import Forked, can_fork

    def plan_for(regions, locate, say):
        return plan_cam(res.fit.surface, regions, locate, tools=tool_lib, machine=mach,
                        scallop_mm=scallop_mm, toolpaths=toolpaths, progress=say)

    cam_job = None

    def start_cam(summaries, locate) -> None:
        # the CAM plan needs no faces: a forked child plans (and makes the tool paths) while this
        # process trims; its progress lines are replayed here in order afterwards
        nonlocal cam_job
        if not can_fork():
            return

        def child():
            said: list[str] = []
            t1 = time.perf_counter()
            plan = plan_for(summaries, locate, said.append)
            return plan, said, time.perf_counter() - t1

        cam_job = Forked(child, what="the CAM planner")
        cam_job.start()

    try:
        seg = segment_surface(
            res.fit.surface, res.fit.uv, res.kinds, res.curvature.k1,
            clusters=clusters, boundary=boundary, seed=seed, progress=_stage_reporter(progress),
            before_trim=start_cam,
        )
        t["segment"] = time.perf_counter() - t0
        progress(f"{len(seg.regions)} regions ({boundary} boundaries)")
        t0 = time.perf_counter()
        if cam_job is not None:
            plan, said, t_plan = cam_job.result()
            for line in said:
                progress(line)
            # the stage's own time, and what was left of it once the trimming was done
            t["cam"] = time.perf_counter() - t0
            t["cam_in_parallel"] = t_plan
        else:
            plan = plan_for(seg.regions, seg.locate, progress)
            t["cam"] = time.perf_counter() - t0
    finally:
        if cam_job is not None:
            cam_job.kill()
    opts = {"clusters": clusters, "boundary": boundary, "scallop_mm": scallop_mm, "toolpaths": toolpaths,
            "smoothing": smoothing, "seed": seed,
            "tools": str(getattr(tool_lib, "source", tools)), "machine": str(getattr(mach, "source", machine))}
    return SegmentationResult(res.cloud, res.fit, res.curvature, res.kinds, res.planar_k, seg, plan, opts, t)
