"""Writing OUTDIR (DESIGN.md): manifest, per-point table, region STEP files, assembly, setup sheet.

Atomic: everything is built in a temporary folder beside OUTDIR and moved into place only when
complete. An existing non-empty OUTDIR is refused unless ``force``, and then replaced only after
the new output is complete; on any failure or interruption nothing is left behind.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .constants import KINDS
from .errors import ExportError
from .workers import Background, sigterm_as_interrupt
from .workers import job as _job

__all__ = ["write_outdir", "check_outdir_target", "atomic_outdir", "manifest_dict", "write_points_csv"]

SETUP_COLUMNS = (
    "region", "kind", "area_mm2", "points", "purity", "min_radius_of_curvature_mm", "tool_id", "tool_type",
    "tool_diameter_mm", "flutes", "spindle_rpm", "feed_mm_min", "stepover_mm", "scallop_height_mm",
    "depth_of_cut_mm", "raster_angle_deg", "path_length_mm", "time_min", "step_file", "gcode_file",
)


def check_outdir_target(outdir: str | Path, *, force: bool = False) -> Path:
    """Refuse an OUTDIR we may not write (exit code 2 in the CLI). Checked before the work starts."""
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise ExportError(f"{out}: exists and is not a folder; give a folder for the output")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ExportError(f"{out}: is not empty; choose an empty or new folder, or pass --force to replace it")
    anc = _existing_ancestor(out)
    if not anc.is_dir():
        raise ExportError(f"{out}: {anc} is a file, not a folder; choose another place for the output")
    try:  # really try: os.access says yes to root on a read-only mount or under a file
        probe = tempfile.mkdtemp(prefix=f".{out.name}.freeseg-probe-", dir=anc)
        os.rmdir(probe)
    except OSError as exc:
        raise ExportError(f"{out}: cannot write in {anc} ({exc.strerror}); choose another folder") from exc
    return out


def _existing_ancestor(out: Path) -> Path:
    """The nearest existing folder above OUTDIR (missing parents are created only at the end, like
    ``mkdir -p``, so a failed run leaves none behind)."""
    p = out.resolve().parent
    while not p.exists():
        p = p.parent
    return p


@contextmanager
def atomic_outdir(outdir: str | Path, *, force: bool = False):
    """Yield a temporary folder; on success move it to ``outdir``; on any failure remove it."""
    out = check_outdir_target(outdir, force=force)
    parent = _existing_ancestor(out)  # the temporary folders live here, on the same file system
    with sigterm_as_interrupt():  # so the cleanup below runs
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.freeseg-tmp-", dir=parent))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private (0700); OUTDIR is an ordinary folder
        try:
            yield tmp
            check_outdir_target(out, force=force)
            out.resolve().parent.mkdir(parents=True, exist_ok=True)
            old = None
            if out.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.freeseg-old-", dir=parent))
                os.rename(out, old / "prev")
            try:
                os.rename(tmp, out)
            except OSError:
                if old is not None:
                    os.rename(old / "prev", out)
                raise
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def points_table(res):
    """The rows of points.csv as a ``pyarrow.Table`` (zero-copy over the result's arrays)."""
    import pyarrow as pa

    p = res.cloud.points
    c = res.curvature
    seg = res.segmentation
    # text columns as dictionary arrays: no Python string per row (an object array of 1e6 names
    # took 0.3 s under the GIL, beside the STEP translation)
    kind = pa.DictionaryArray.from_arrays(pa.array(np.asarray(res.kinds, np.int32)), pa.array(KINDS))
    if seg is not None:
        region = pa.DictionaryArray.from_arrays(
            pa.array(np.asarray(seg.point_region, np.int32)), pa.array([r.id for r in seg.regions], pa.string()))
    else:
        region = pa.DictionaryArray.from_arrays(pa.array(np.zeros(len(p), np.int32)), pa.array([""]))
    return pa.table({
        "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
        "u": res.fit.uv[:, 0], "v": res.fit.uv[:, 1],
        "K": c.K, "H": c.H,
        "kind": kind,
        "region": region,
        "k1": c.k1, "k2": c.k2,
        "z_fit": res.fit.z_fit,
    })


def _write_csv(path: Path, table) -> None:
    import pyarrow.csv as pacsv

    pacsv.write_csv(table, str(path), pacsv.WriteOptions(quoting_style="none"))


def write_points_csv(path: Path, res) -> None:
    """points.csv: one row per input point, in input order (pyarrow's writer: ~1 s for 1e6 rows)."""
    _write_csv(path, points_table(res))


def _num(x):
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def manifest_dict(res, *, step_paths: dict | None = None) -> dict:
    """The manifest (DESIGN.md keys, and more)."""
    s = res.surface
    u0, u1, v0, v1 = s.domain
    seg = res.segmentation
    plan = res.cam
    regions = []
    if seg is not None:
        cells = seg.cells  # (outer ring, holes) per region, computed once
        for i, r in enumerate(seg.regions):
            entry = {
                "id": r.id,
                "kind": r.kind,
                "step": f"regions/{r.id}.step",
                "area_mm2": float(r.area_mm2),
                "points": int(r.points),
                "purity": float(r.purity),
                "min_radius_of_curvature_mm": _num(r.min_radius_of_curvature_mm),
                "centroid_uv": [float(a) for a in r.centroid_uv],
                "outline_uv": [np.round(np.asarray(ring, float), 6).tolist() for ring in (cells[i][0], *cells[i][1])],
            }
            if plan is not None:
                entry["cam"] = dict(plan.regions[i].cam)
                tp = plan.regions[i].toolpath
                entry["toolpath"] = None if tp is None else dict(tp)
                if tp is not None:
                    entry["gcode"] = f"toolpaths/{r.id}.nc"
            regions.append(entry)
    fit = res.fit.report()
    return {
        "format": "freeseg-manifest",
        "version": 1,
        "generator": "freeseg_cad " + _version(),
        "units": {"length": "mm", "time": "s (toolpath, comparison), min (setup sheet)", "speed": "rpm",
                  "feed": "mm/min", "curvature": "1/mm"},
        "input": {"path": res.cloud.path, "points": res.cloud.n, "sha256": res.cloud.sha256},
        "fit": fit,
        "domain_uv": [u0, u1, v0, v1],
        "surface_area_mm2": float(seg.parent_area_mm2) if seg is not None else _surface_area(res),
        "classification": {
            "planar_curvature_per_mm": res.planar_k,
            "rule": "upward normal; K>=0,H<0 convex; K>=0,H>0 concave; K<0 saddle; |k1|,|k2| < planar: planar (convex)",
            "fractions": {k: float(np.mean(res.kinds == i)) for i, k in enumerate(KINDS)},
        },
        "segmentation": None if seg is None else {
            "boundary": seg.boundary_mode,
            "purity": float(seg.purity),
            "merged_regions": int(seg.merged_regions),
            "sites": [
                {"uv": [float(a), float(b)], "kind": KINDS[int(k)], "region": seg.regions[int(g)].id}
                for (a, b), k, g in zip(seg.sites_uv, seg.site_kind, seg.site_region)
            ],
            "cluster_centres": [
                {"uv": [float(a), float(b)], "kind": KINDS[int(k)]}
                for (a, b), k in zip(seg.cluster_sites_uv, seg.cluster_site_kind)
            ],
            "clusters": _jsonable(getattr(seg, "cluster_report", None)),
            "timings_s": _jsonable(seg.timings_s),
        },
        "regions": regions,
        "comparison": None if plan is None or plan.comparison is None else dict(plan.comparison),
        "options": _jsonable(res.options),
        "timings_s": {k: round(float(v), 4) for k, v in res.timings_s.items()},
    }


def _surface_area(res) -> float:
    from .occ.surface import face_area, to_face

    return face_area(to_face(res.surface))


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (bool, int, str)) or x is None:
        return x
    return str(x)


def _version() -> str:
    from . import __version__

    return __version__


def _setup_rows(manifest: dict) -> list[dict]:
    rows = []
    for r in manifest["regions"]:
        cam = r.get("cam") or {}
        tp = r.get("toolpath") or {}
        row = {
            "region": r["id"], "kind": r["kind"], "area_mm2": round(r["area_mm2"], 3), "points": r["points"],
            "purity": round(r["purity"], 4),
            "min_radius_of_curvature_mm": "" if r["min_radius_of_curvature_mm"] is None
            else round(r["min_radius_of_curvature_mm"], 4),
            "path_length_mm": round(tp["length_mm"], 1) if tp else "",
            "time_min": round(tp["time_s"] / 60.0, 3) if tp else "",
            "step_file": r["step"], "gcode_file": r.get("gcode", ""),
        }
        for k in SETUP_COLUMNS:
            if k not in row:
                v = cam.get(k, "")
                row[k] = round(v, 4) if isinstance(v, float) else v
        rows.append(row)
    return rows


def write_setup_sheet(path: Path, manifest: dict) -> None:
    import csv

    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(SETUP_COLUMNS))
        w.writeheader()
        for row in _setup_rows(manifest):
            w.writerow(row)


def write_outdir(res, outdir: str | Path, *, force: bool = False, solid: bool = False, report: bool = True,
                 progress=None) -> Path:
    """Write the complete OUTDIR for a result, atomically.

    Parameters
    ----------
    res : SegmentationResult
    outdir : path
    force : bool
        Replace a non-empty OUTDIR (only once the new one is complete).
    solid : bool
        Also put the workpiece block (top split into the region faces) into assembly.step.
    report : bool
        Write report.html and plots/ (needs matplotlib).

    Returns
    -------
    Path
        OUTDIR.
    """
    from .progress import null_progress

    progress = progress or null_progress
    out = Path(outdir)
    import pyarrow.csv  # noqa: F401  (the thread imports nothing: a Ctrl-C during an import deadlocked it)

    table = points_table(res)  # built here for the same reason (pyarrow imports pandas on first use)
    man = manifest_dict(res)
    with atomic_outdir(out, force=force) as tmp:
        # pyarrow formats the CSV without the GIL: it runs beside the STEP translation (~1 s at 1e6 rows)
        csv_done = Background(_write_csv, tmp / "points.csv", table)
        assembly = _assembly_job(res, tmp, solid=solid)
        pages = _report_job(res, man, tmp) if report else None
        jobs = [j for j in (assembly, pages) if j is not None]
        try:
            for job in jobs:
                job.start()  # forks before the thread starts
            csv_done.start()
            _write_rest(res, man, tmp, csv_done, assembly, pages, progress=progress)
        finally:
            for job in jobs:
                job.kill()  # only still running if something failed
            csv_done.join()  # before the temporary folder is removed or moved
    return out


def _report_job(res, man: dict, tmp: Path):
    """The job that writes report.html and plots/ (forked where possible, like the assembly: the
    plots, ~0.7 s at 1e6 points, then run beside the STEP files); None without matplotlib."""
    try:
        from .report import write_report
    except ImportError:
        return None

    def write() -> None:
        write_report(tmp, man, res)

    return _job(write, what="the report writer")


def _assembly_job(res, tmp: Path, *, solid: bool):
    """The job that writes assembly.step: a forked child where the platform allows
    (the assembly's translation, ~1.3 s at 1e6 points, then runs on the second core while this
    process writes the region files), else inline (:func:`freeseg_cad.workers.job`); not started.
    None without regions."""
    seg = res.segmentation
    if seg is None or not seg.regions:
        return None
    from .constants import KIND_COLOURS, SOLID_COLOUR
    from .occ.step import write_assembly_step

    parts = [(r.id, r.shape, KIND_COLOURS[r.kind]) for r in seg.regions]
    block = None
    if solid:
        from .occ.solid import block_solid

        block = ("workpiece", block_solid(res.surface, [r.shape for r in seg.regions]), SOLID_COLOUR)

    def write() -> None:
        write_assembly_step(tmp / "assembly.step", parts, solid=block, name="freeseg")

    return _job(write, what="the assembly writer")


def _write_rest(res, man: dict, tmp: Path, csv_done: Background, assembly, pages, *, progress) -> None:
    """Everything of an OUTDIR but the jobs' own files: points.csv (``csv_done``), assembly.step
    (``assembly``) and the report (``pages``, or None), which it waits for."""
    seg = res.segmentation
    if seg is not None and seg.regions:
        from .constants import KIND_COLOURS
        from .occ.step import write_region_step

        (tmp / "regions").mkdir()
        for i, r in enumerate(seg.regions):
            attrs = {"region_id": r.id, "kind": r.kind}
            if res.cam is not None:  # a null (rest_ball_radius_mm) has no STEP real: the string "None"
                attrs.update({k: "None" if v is None else v for k, v in res.cam.regions[i].cam.items()})
            write_region_step(tmp / "regions" / f"{r.id}.step", r.shape, name=r.id,
                              rgb=KIND_COLOURS[r.kind], attributes=attrs)
        assembly.wait()
        progress(f"wrote {len(seg.regions)} region STEP files and assembly.step")
        if res.cam is not None and res.cam.comparison is not None:
            (tmp / "toolpaths").mkdir()
            res.cam.write_gcode(tmp / "toolpaths")
            progress("wrote toolpaths/*.nc")
    csv_done.result()
    progress("wrote points.csv")
    write_setup_sheet(tmp / "setup_sheet.csv", man)
    (tmp / "manifest.json").write_text(json.dumps(man, indent=2, allow_nan=False) + "\n")
    if pages is not None:
        pages.wait()
        progress("wrote report.html and plots/")
