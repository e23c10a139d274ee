"""The whole job, as a straight line of stages with typed results.

::

    read(path)                 -> PointCloud
    fit(cloud)                 -> FitResult       surface, uv, report
    classify(fit)              -> Kinds           K, H, k1, k2, kind per point
    partition(fit, kinds)      -> Segmentation    uv polygons per region (no OpenCascade)
    plan(fit, segmentation)    -> CamPlan         tools, feeds, step-overs, paths, comparison
    build_faces(fit, seg)      -> TrimmedFaces    trimmed faces (OpenCascade), independent of plan
    write(result, OUTDIR)                         manifest, STEP, points.csv, sheet, report (atomic)

Each stage takes the previous results and options and returns a frozen dataclass; none calls back
into another. :func:`segment` runs them in order with one executor (:mod:`freeseg_cad.executor`):
when it is a pool, the STEP translation of the faces (which needs only the partition) is started
in a worker as soon as the partition exists, beside the CAM planning, and picked up by
:meth:`SegmentationResult.export`; inline, it runs when the files are written. Both give the same
files.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cloud import PointCloud, read_cloud
from .constants import KINDS
from .curvature import Curvature, planar_curvature
from .curvature import classify as classify_curvature
from .errors import InputError
from .fit import FitOptions, FitResult, fit_surface
from .progress import null_progress

__all__ = [
    "part_outline",
    "Kinds",
    "SegmentationResult",
    "read",
    "fit",
    "classify",
    "partition",
    "plan",
    "build_faces",
    "segment",
    "analyse",
]


@dataclass(frozen=True)
class Kinds:
    """The classification stage's result.

    Attributes
    ----------
    curvature : Curvature
        At every input point, on the fitted surface at its (u, v).
    kinds : (n,) int8
        0 convex (incl. planar), 1 concave, 2 saddle (:data:`freeseg_cad.constants.KINDS`).
    planar_k : float
        The planar curvature used, 1/mm.
    """

    curvature: Curvature
    kinds: np.ndarray
    planar_k: float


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
        None when only the analysis ran (:func:`analyse`). Its faces are built on first use of
        :attr:`regions`.
    cam : freeseg_cad.cam.CamPlan or None
    options : dict
    timings_s : dict
        Seconds per stage.
    notices : tuple of freeseg_cad.notices.Notice
        The warnings of every stage (the manifest's ``warnings``).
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
    notices: tuple = ()
    pending: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def surface(self):
        """The fitted :class:`~freeseg_cad.surface.BSplineSurface`."""
        return self.fit.surface

    @property
    def regions(self) -> tuple:
        """The regions (each with ``.id``, ``.kind``, ``.face`` a trimmed ``cadquery.Face``, ...);
        their faces are built on first use."""
        seg = self.faced_segmentation()
        return () if seg is None else seg.regions

    def faced_segmentation(self):
        """The segmentation with its trimmed faces (built once, here, on first use)."""
        seg = self.segmentation
        if seg is None or seg.has_faces:
            return seg
        cache = self.pending.get("faced")
        if cache is None:
            cache = seg.with_faces(build_faces(self.fit, seg))
            self.pending["faced"] = cache
        return cache

    @property
    def kind_names(self) -> np.ndarray:
        return np.asarray(KINDS, dtype=object)[self.kinds]

    def export(
        self,
        outdir: str | Path,
        *,
        force: bool = False,
        solid: bool = False,
        report: bool = True,
        progress=None,
        executor=None,
        verify: bool = True,
    ) -> Path:
        """Write the OUTDIR of docs/format.md (atomically; see :func:`freeseg_cad.export.write_outdir`)."""
        from .export import write_outdir

        return write_outdir(
            self,
            outdir,
            force=force,
            solid=solid,
            report=report,
            progress=progress,
            executor=executor,
            verify=verify,
        )


# -- the stages -----------------------------------------------------------------------------------


def read(source) -> PointCloud:
    """A :class:`PointCloud` from a path, an (n, 3) array or a PointCloud (returned as it is)."""
    if isinstance(source, PointCloud):
        return source
    if isinstance(source, (str, Path)):
        return read_cloud(source)
    return PointCloud.from_array(source)


def fit(cloud: PointCloud, *, smoothing: float | None = None, progress=None) -> FitResult:
    """The fitted B-spline surface of a cloud (:func:`freeseg_cad.fit.fit_surface`)."""
    return fit_surface(cloud.points, FitOptions(smoothing=smoothing))


def part_outline(cloud: PointCloud, *, mode: str = "data"):
    """The part's xy outline (:func:`freeseg_cad.outline.find_outline`), or None for ``mode="box"``
    (the regions then tile the samples' bounding box, as before outlines existed)."""
    if mode not in ("data", "box"):
        raise InputError(f"--outline {mode!r}: choose 'data' (the measured part's outline) or 'box'")
    if mode == "box":
        return None
    from .outline import find_outline

    return find_outline(cloud.points[:, :2])


def classify(fit_result: FitResult) -> Kinds:
    """Curvature at every point and the paper's kinds, with the part's planar tolerance."""
    curv = _curvature_at_points(fit_result)
    u0, u1, v0, v1 = fit_result.surface.domain
    pk = planar_curvature(float(np.hypot(u1 - u0, v1 - v0)))
    return Kinds(curv, classify_curvature(curv, planar_k=pk), pk)


def partition(
    fit_result: FitResult,
    kinds: Kinds,
    *,
    clusters="auto",
    boundary: str = "refined",
    seed: int = 0,
    outline=None,
    progress=None,
):
    """The regions in uv (:func:`freeseg_cad.regions.partition_surface`): no faces, no OpenCascade."""
    from .regions import partition_surface

    return partition_surface(
        fit_result.surface,
        fit_result.uv,
        kinds.kinds,
        kinds.curvature.k1,
        clusters=clusters,
        boundary=boundary,
        seed=seed,
        outline=outline,
        progress=_stage_reporter(progress),
    )


def plan(
    fit_result: FitResult,
    segmentation,
    *,
    tools=None,
    machine=None,
    scallop_mm: float = 0.05,
    toolpaths: bool = True,
    work_zero: str = "cloud",
    work_offset: str = "G54",
    executor=None,
    progress=None,
):
    """The CAM plan of the regions (:func:`freeseg_cad.cam.plan_cam`): it needs the partition only.

    The tool paths stay inside the partition's outline (the domain box without one); ``work_zero``
    and ``work_offset`` set the programs' datum (:func:`freeseg_cad.cam.make_datum`)."""
    from .cam import plan_cam

    ol = getattr(segmentation, "outline", None)
    return plan_cam(
        fit_result.surface,
        segmentation.regions,
        segmentation.locator,
        tools=tools,
        machine=machine,
        scallop_mm=scallop_mm,
        toolpaths=toolpaths,
        outline=None if ol is None else ol.polygon,
        work_zero=work_zero,
        work_offset=work_offset,
        executor=executor,
        progress=progress,
    )


def build_faces(fit_result: FitResult, segmentation):
    """The trimmed faces of the regions (:func:`freeseg_cad.regions.build_faces`, OpenCascade)."""
    from .regions import build_faces as faces_of

    return faces_of(fit_result.surface, segmentation)


def _curvature_at_points(fit_result: FitResult) -> Curvature:
    """Curvature at each point (:func:`freeseg_cad.curvature.sample_curvature`: separable on a grid,
    on the fit's uniform knots otherwise)."""
    from .curvature import sample_curvature

    return sample_curvature(fit_result)


def _stage_reporter(progress):
    """Adapt ``progress(message)`` to one line per stage."""
    progress = progress or null_progress
    seen = set()

    def report(stage: str, fraction: float | None = None) -> None:
        if stage not in seen:
            seen.add(stage)
            progress(stage)

    return report


# -- the whole job --------------------------------------------------------------------------------


def analyse(cloud, *, smoothing: float | None = None, progress=None) -> SegmentationResult:
    """Read (if a path), fit, and classify: the first stages of :func:`segment`.

    Parameters
    ----------
    cloud : PointCloud, path or (n, 3) array
    smoothing : float, optional
        Fixed relative smoothing (see :class:`~freeseg_cad.fit.FitOptions`); default GCV.
    """
    progress = progress or null_progress
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    c = read(cloud)
    t["read"] = time.perf_counter() - t0
    progress(f"read {c.n} points")
    t0 = time.perf_counter()
    f = fit(c, smoothing=smoothing)
    t["fit"] = time.perf_counter() - t0
    progress(
        f"fitted a {f.surface.n_poles[0]} x {f.surface.n_poles[1]}-pole B-spline "
        f"(max deviation {f.max_deviation_mm * 1e3:.1f} µm, rms {f.rms_deviation_mm * 1e3:.2f} µm)"
    )
    t0 = time.perf_counter()
    k = classify(f)
    t["curvature"] = time.perf_counter() - t0
    progress(
        "curvature and kinds: " + ", ".join(f"{np.mean(k.kinds == i):.0%} {n}" for i, n in enumerate(KINDS))
    )
    return SegmentationResult(
        c, f, k.curvature, k.kinds, k.planar_k, options={"smoothing": smoothing}, timings_s=t
    )


def _check_options(boundary, clusters, scallop_mm, work_zero="cloud", work_offset="G54"):
    from .cam import WORK_ZEROS

    if work_zero not in WORK_ZEROS:
        raise InputError(f"--work-zero {work_zero!r}: choose one of {', '.join(WORK_ZEROS)}")
    if work_offset not in tuple(f"G{n}" for n in range(54, 60)):
        raise InputError(f"--work-offset {work_offset!r}: choose one of G54 to G59")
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
    return clusters


def _timed_outline(cloud: PointCloud, mode: str):
    """(outline, seconds) of :func:`part_outline` (a job: it may run in a worker). In a pool's
    worker it then starts readying OpenCascade's STEP writer in the background
    (:mod:`freeseg_cad.occ.warm`): the same worker, idle by then, takes the STEP job after the
    segmentation."""
    import multiprocessing

    t0 = time.perf_counter()
    ol = part_outline(cloud, mode=mode)
    seconds = time.perf_counter() - t0
    if multiprocessing.parent_process() is not None:
        from .occ.warm import warm_in_background

        warm_in_background()
    return ol, seconds


def _outline_beside_fit(ex, cloud: PointCloud, mode: str, smoothing, progress):
    """(outline, its seconds, analysis): the outline (from the samples' xy alone) on ``ex`` while
    this process fits the surface. When both fail on the same bad cloud, the outline's error is
    the one raised, as when it ran first (inline it still does)."""
    from .executor import gather, submit_detached

    if mode != "data":  # "box" needs no outline job (and a bad mode is refused before any work)
        return part_outline(cloud, mode=mode), 0.0, analyse(cloud, smoothing=smoothing, progress=progress)
    job = submit_detached(ex, _timed_outline, cloud, mode)  # the pool's server may still be importing
    try:
        res = analyse(cloud, smoothing=smoothing, progress=progress)
    except Exception:
        gather([job], "the part's outline")  # its error first, if it has one
        raise
    ol, seconds = gather([job], "the part's outline")[0]
    return ol, seconds, res


def _early_step(ex, surface, seg, *, solid: bool, work_zero: str) -> dict:
    """On a pool, the faces' STEP translation started beside the CAM plan (in the cloud's frame
    only: another program zero is known after the plan)."""
    from .executor import InlineExecutor

    if isinstance(ex, InlineExecutor) or work_zero != "cloud":
        return {}
    from .export import submit_step_texts

    return {"step": (solid, submit_step_texts(ex, surface, seg, solid=solid))}


def _notices(ol, fit_result, seg, cam, *, allowance_mm: float) -> tuple:
    """The manifest's warnings of the stages, in stage order: outline, fit, segmentation, CAM."""
    from .fit import fit_notices
    from .region_checks import segmentation_notices

    return (
        tuple(ol.notices if ol is not None else ())
        + tuple(fit_notices(fit_result, allowance_mm=allowance_mm))
        + tuple(segmentation_notices(seg))
        + tuple(getattr(cam, "notices", ()))
    )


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
    executor=None,
    solid: bool = False,
    outline: str = "data",
    work_zero: str = "cloud",
    work_offset: str = "G54",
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
    executor : concurrent.futures.Executor, optional
        Where independent jobs run (:func:`freeseg_cad.executor.open_executor`); default inline.
    solid : bool
        With a pool executor, the STEP job started early includes the workpiece block (as
        ``export(solid=True)`` will ask).
    outline : "data" or "box"
        The regions tile the measured part's outline found from the samples (default), or the
        samples' bounding box.

    Returns
    -------
    SegmentationResult
    """
    from .cam import load_machine, load_tools
    from .executor import InlineExecutor

    progress = progress or null_progress
    clusters = _check_options(boundary, clusters, scallop_mm, work_zero, work_offset)
    t_read = time.perf_counter()
    cloud = read(cloud)  # a bad cloud is reported before anything else is loaded
    t_read = time.perf_counter() - t_read
    tool_lib = load_tools(tools) if not hasattr(tools, "tools") else tools
    mach = load_machine(machine) if not hasattr(machine, "max_spindle_rpm") else machine
    ex = executor or InlineExecutor()
    ol, t_outline, res = _outline_beside_fit(ex, cloud, outline, smoothing, progress)
    if ol is not None:
        progress(f"outline: {ol.area_xy_mm2:.0f} mm² in plan, {len(ol.holes)} holes")
    t = dict(res.timings_s, read=t_read, outline=t_outline)
    t0 = time.perf_counter()
    seg = partition(
        res.fit,
        Kinds(res.curvature, res.kinds, res.planar_k),
        clusters=clusters,
        boundary=boundary,
        seed=seed,
        outline=ol,
        progress=progress,
    )
    t["segment"] = time.perf_counter() - t0
    progress(f"{len(seg.regions)} regions ({boundary} boundaries)")
    pending = _early_step(ex, res.fit.surface, seg, solid=solid, work_zero=work_zero)
    t0 = time.perf_counter()
    cam = plan(
        res.fit,
        seg,
        tools=tool_lib,
        machine=mach,
        scallop_mm=scallop_mm,
        toolpaths=toolpaths,
        work_zero=work_zero,
        work_offset=work_offset,
        executor=ex,
        progress=progress,
    )
    t["cam"] = time.perf_counter() - t0
    opts = {
        "clusters": clusters,
        "boundary": boundary,
        "scallop_mm": scallop_mm,
        "toolpaths": toolpaths,
        "smoothing": smoothing,
        "seed": seed,
        "tools": str(getattr(tool_lib, "source", tools)),
        "machine": str(getattr(mach, "source", machine)),
        "outline": outline,
        "work_zero": work_zero,
        "work_offset": work_offset,
    }
    notices = _notices(ol, res.fit, seg, cam, allowance_mm=tool_lib.depth_of_cut_mm)
    return SegmentationResult(
        res.cloud, res.fit, res.curvature, res.kinds, res.planar_k, seg, cam, opts, t, notices, pending
    )
