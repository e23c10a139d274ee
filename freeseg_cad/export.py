"""Writing OUTDIR (docs/format.md): manifest, per-point table, region STEP files, assembly, setup sheet.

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

from .areas import surface_area
from .constants import KINDS
from .errors import ExportError
from .interrupts import raise_if_interrupted, signals_deferred, sigterm_as_interrupt
from .manifest import Manifest, RegionRecord, jsonable
from .points_csv import points_table, write_points_csv
from .sheet import write_setup_sheet

__all__ = [
    "write_outdir",
    "check_outdir_target",
    "atomic_outdir",
    "manifest_of",
    "manifest_dict",
    "submit_step_texts",
]


def check_outdir_target(outdir: str | Path, *, force: bool = False) -> Path:
    """Refuse an OUTDIR we may not write (exit code 2 in the CLI). Checked before the work starts."""
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise ExportError(f"{out}: exists and is not a folder; give a folder for the output")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ExportError(
            f"{out}: is not empty; choose an empty or new folder, or pass --force to replace it"
        )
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
    """Yield a temporary folder; on success move it to ``outdir``; on any failure remove it.

    The temporary folder's creation and the publication (the renames that put it in place of an
    existing OUTDIR) hold SIGINT and SIGTERM (:func:`~freeseg_cad.interrupts.signals_deferred`): an
    interruption there takes effect once they are done, so it never leaves the folder behind, nor
    OUTDIR moved away and not replaced.
    """
    out = check_outdir_target(outdir, force=force)
    parent = _existing_ancestor(out)  # the temporary folders live here, on the same file system
    with sigterm_as_interrupt():  # so the cleanup below runs
        tmp = None
        try:
            with signals_deferred():
                tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.freeseg-tmp-", dir=parent))
                umask = os.umask(0)
                os.umask(umask)
                os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private (0700); OUTDIR is ordinary
            yield tmp
            check_outdir_target(out, force=force)
            with signals_deferred():
                raise_if_interrupted()  # a Ctrl-C whose exception Python dropped: still not published
                _publish(tmp, out, parent)
        except BaseException:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
            raise


def _publish(tmp: Path, out: Path, parent: Path) -> None:
    """Move ``tmp`` to ``out``, replacing an existing ``out`` (restored if the move fails)."""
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
            old.rmdir()
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _region_records(res) -> tuple:
    seg, plan = res.segmentation, res.cam
    if seg is None:
        return ()
    import shapely

    cells = seg.cells  # (outer ring, holes) per region, computed once
    out = []
    for r, (outer, holes) in zip(seg.regions, cells, strict=True):
        rp = plan.region(r.id) if plan is not None else None
        extra = {
            "area_xy_mm2": float(shapely.Polygon(outer, holes).area),
            "boundary_dxf": f"boundaries/{r.id}.dxf",
        }
        out.append(
            RegionRecord(
                id=r.id,
                kind=r.kind,
                area_mm2=float(r.area_mm2),
                points=int(r.points),
                purity=float(r.purity),
                min_radius_of_curvature_mm=r.min_radius_of_curvature_mm,
                centroid_uv=[float(a) for a in r.centroid_uv],
                outline_uv=[np.round(np.asarray(ring, float), 6).tolist() for ring in (outer, *holes)],
                cam=None if rp is None else dict(rp.cam),
                toolpath=None if rp is None or rp.toolpath is None else dict(rp.toolpath),
                extra=extra,
            )
        )
    return tuple(out)


def _segmentation_json(seg) -> dict | None:
    if seg is None:
        return None
    ids = [r.id for r in seg.regions]
    return {
        "boundary": seg.boundary_mode,
        "purity": float(seg.purity),
        "merged_regions": int(seg.merged_regions),
        "sites": [
            {"uv": [float(a), float(b)], "kind": KINDS[int(k)], "region": ids[int(g)]}
            for (a, b), k, g in zip(seg.sites_uv, seg.site_kind, seg.site_region, strict=True)
        ],
        "cluster_centres": [
            {"uv": [float(a), float(b)], "kind": KINDS[int(k)]}
            for (a, b), k in zip(seg.cluster_sites_uv, seg.cluster_site_kind, strict=True)
        ],
        "clusters": jsonable(seg.cluster_report),
        "timings_s": jsonable(seg.timings_s),
    }


def _outline_json(res) -> dict:
    """The manifest's ``outline``: the rings the faces' boundary follows (the domain box without one)."""
    seg = res.segmentation
    if seg is not None and seg.outline is not None:
        return seg.outline.to_json()
    from .outline import box_outline

    return box_outline(*res.surface.domain).to_json()


def manifest_of(res) -> Manifest:
    """The typed manifest of a result (docs/format.md)."""
    from . import __version__

    seg, plan = res.segmentation, res.cam
    return Manifest(
        generator="freeseg_cad " + __version__,
        units={
            "length": "mm",
            "time": "s (toolpath, comparison), min (setup sheet)",
            "speed": "rpm",
            "feed": "mm/min",
            "curvature": "1/mm (k1, k2, H), 1/mm² (K)",
        },
        input={"path": res.cloud.path, "points": res.cloud.n, "sha256": res.cloud.sha256},
        fit=res.fit.report(),
        domain_uv=list(res.surface.domain),
        surface_area_mm2=float(seg.parent_area_mm2) if seg is not None else surface_area(res.surface),
        classification={
            "planar_curvature_per_mm": res.planar_k,
            "rule": "upward normal; K>=0,H<0 convex; K>=0,H>0 concave; K<0 saddle; "
            "|k1|,|k2| < planar: planar (convex)",
            "fractions": {k: float(np.mean(res.kinds == i)) for i, k in enumerate(KINDS)},
        },
        segmentation=_segmentation_json(seg),
        regions=_region_records(res),
        outline=_outline_json(res),
        comparison=None if plan is None or plan.comparison is None else dict(plan.comparison),
        machining=None if plan is None else jsonable(plan.machining.to_json()),
        warnings=tuple(res.notices),
        options=jsonable(res.options),
        timings_s={k: round(float(v), 4) for k, v in res.timings_s.items()},
    )


def manifest_dict(res) -> dict:
    """The manifest of a result as JSON (:func:`manifest_of` ``.to_json()``)."""
    return manifest_of(res).to_json()


def submit_step_texts(
    executor, surface, seg, *, solid: bool = False, faces=None, offset_mm=(0.0, 0.0, 0.0)
) -> list:
    """Start the STEP translation of a segmentation's faces on ``executor`` (written at
    ``cloud - offset_mm``, program zero's coordinates).

    Returns the futures of :func:`freeseg_cad.occ.files.step_texts`: one job making the region files,
    the assembly and boundaries.step from faces built once (on a pool it runs in a worker beside the
    CAM plan, the DXF, the tables and the plots, which take about as long in this process).
    """
    from .constants import KIND_COLOURS, SOLID_COLOUR
    from .executor import InlineExecutor
    from .occ.files import step_texts

    names = [r.id for r in seg.regions]
    colours = [KIND_COLOURS[r.kind] for r in seg.regions]
    block = SOLID_COLOUR if solid else None
    rings = None if seg.outline is None else [seg.outline.outer, *seg.outline.holes]
    return [
        executor.submit(
            step_texts,
            surface,
            seg.partition,
            names,
            colours,
            solid_colour=block,
            rings=rings,
            faces=faces if isinstance(executor, InlineExecutor) else None,
            offset_mm=offset_mm,
        )
    ]


def program_zero(res) -> tuple[float, float, float]:
    """Program zero in cloud coordinates (``machining.program_zero_mm``; the cloud's origin without a
    CAM plan): the G-code, region STEP and DXF are written at ``cloud - program_zero``."""
    plan = res.cam
    return (0.0, 0.0, 0.0) if plan is None else tuple(float(a) for a in plan.offset_mm)


def _start_step(res, *, solid: bool, executor) -> list:
    """The futures of OUTDIR's STEP texts: the job :func:`segment` started early, or started here."""
    from .executor import InlineExecutor

    seg = res.segmentation
    early = res.pending.get("step")
    if early is not None and early[0] == solid:
        return early[1]
    faced = res.pending.get("faced") or (seg if seg.has_faces else None)
    ex = executor or InlineExecutor()
    faces = None
    if faced is not None and isinstance(ex, InlineExecutor):
        from .occ.trim import TrimmedFaces

        faces = TrimmedFaces(
            tuple(r.shape for r in faced.regions),
            faced.parent_shape,
            np.full(len(faced.regions), np.nan),
            float("nan"),
        )
    return submit_step_texts(ex, res.surface, seg, solid=solid, faces=faces, offset_mm=program_zero(res))


def _step_files(futures, man: Manifest) -> dict[str, str]:
    """The STEP texts of OUTDIR with their attributes, once the translation jobs are done."""
    from .executor import gather
    from .occ.step import add_attributes

    texts: dict[str, str] = {}
    for part in gather(futures, "the STEP translation of the region faces"):
        texts.update(part)
    attrs = {r.id: r.step_attributes() for r in man.regions}
    for r in man.regions:
        texts[r.step] = add_attributes(texts[r.step], {r.id: attrs[r.id]})
    texts["assembly.step"] = add_attributes(texts["assembly.step"], attrs)
    return texts


def _verified(tmp: Path, man: Manifest, res, executor):
    """The simulation of the programs written into ``tmp`` (:mod:`freeseg_cad.verify`): the manifest
    with its ``verification`` and warnings, and the :class:`~freeseg_cad.verify.Verification`."""
    import dataclasses

    from .verify import outdir_inputs, verify_programs

    ver = verify_programs(
        **outdir_inputs(tmp, manifest=man.to_json(), surface=res.surface), executor=executor
    )
    return dataclasses.replace(
        man, verification=ver.to_json(), warnings=man.warnings + tuple(ver.warnings())
    ), ver


def _residual_map(ver):
    from .verify import render_residual

    return lambda path: render_residual(ver, path)


def _draw_plots(tmp: Path, man: Manifest, res, ver):
    """The report's plots drawn into ``tmp/plots`` (:func:`freeseg_cad.report.draw_plots`), or None
    without matplotlib."""
    try:
        from .report import draw_plots
    except ImportError:  # no matplotlib
        return None
    return draw_plots(tmp, man, res, residual=None if ver is None else _residual_map(ver))


def region_dxf_files(ids, kinds, cells, zero=(0.0, 0.0, 0.0)) -> dict[str, bytes]:
    """``boundaries/Rxx.dxf``: each region's xy outline and holes (ezdxf, mm), at ``xy - zero``.

    A job of picklable arguments that writes nothing: the owner writes the files it returns, so that
    a worker never touches the temporary OUTDIR (an interrupted run removes it while workers may
    still be running).

    Parameters
    ----------
    ids, kinds : sequences of str
        Per region: its id (``"R01"``, the file's and the layer's name) and kind (its colour).
    cells : sequence of (outer (k, 2), holes list of (m, 2)) float
        Per region: its xy rings in the cloud's frame, mm.
    zero : (3,) float
        Program zero in cloud coordinates.

    Returns
    -------
    dict
        ``{"boundaries/R01.dxf": bytes, ...}`` in region order.
    """
    from .constants import KIND_COLOURS
    from .dxf import region_dxf_bytes

    dz = np.asarray(zero[:2], float)
    out = {}
    for rid, kind, (outer, holes) in zip(ids, kinds, cells, strict=True):
        out[f"boundaries/{rid}.dxf"] = region_dxf_bytes(
            rid,
            np.asarray(outer, float) - dz,
            [np.asarray(h, float) - dz for h in holes],
            rgb=KIND_COLOURS[kind],
        )[0]
    return out


def _start_dxf(seg, zero, executor) -> list:
    """:func:`region_dxf_files` on a local process pool's worker (beside the STEP translation), or
    here now (inline, or a cluster): the job's futures."""
    import concurrent.futures as cf
    import concurrent.futures.process  # noqa: F401 - cf.process.BrokenProcessPool

    from .executor import InlineExecutor

    args = ([r.id for r in seg.regions], [r.kind for r in seg.regions], list(seg.cells), tuple(zero))
    if isinstance(executor, cf.ProcessPoolExecutor):
        try:
            return [executor.submit(region_dxf_files, *args)]
        except cf.process.BrokenProcessPool:  # a job before it broke the pool: its gather says which
            pass
    return [InlineExecutor().submit(region_dxf_files, *args)]


def write_outdir(
    res,
    outdir: str | Path,
    *,
    force: bool = False,
    solid: bool = False,
    report: bool = True,
    progress=None,
    executor=None,
    verify: bool = True,
) -> Path:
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
    executor : concurrent.futures.Executor, optional
        Where the STEP translation and the simulation run (default: here); the files are the same
        either way.
    verify : bool
        With tool paths: simulate the written G-code (:func:`freeseg_cad.verify.verify_programs`)
        and put the result into the manifest (``verification``, its warnings), the sheet and the
        report (the residual-material map).

    Returns
    -------
    Path
        OUTDIR.
    """
    from .progress import null_progress

    progress = progress or null_progress
    out = Path(outdir)
    man = manifest_of(res)
    seg = res.segmentation
    ver = None
    with atomic_outdir(out, force=force) as tmp:
        # the STEP translation (and on a local pool the DXF) runs on the executor while this process
        # writes the programs, the tables and the plots; gathered before the page (inline: done)
        has_regions = seg is not None and bool(seg.regions)
        step_jobs = _start_step(res, solid=solid, executor=executor) if has_regions else None
        if step_jobs is not None:
            dxf_jobs = _start_dxf(seg, program_zero(res), executor)
            if res.cam is not None and res.cam.comparison is not None:
                (tmp / "toolpaths").mkdir()
                res.cam.write_gcode(tmp / "toolpaths")
                progress("wrote toolpaths/*.nc")
                if verify:
                    man, ver = _verified(tmp, man, res, executor)
                    progress(ver.summary())
        write_points_csv(tmp / "points.csv", points_table(res))
        res.surface.save(tmp / "surface.npz")
        progress("wrote points.csv and surface.npz")
        # the plots need no other file: drawn while the STEP translation may still run on a worker
        drawn = _draw_plots(tmp, man, res, ver) if report else None
        if step_jobs is not None:  # before the page, which links the files it finds
            from .executor import gather

            texts = _step_files(step_jobs, man)  # first: a pool broken by OCC names its job
            (tmp / "boundaries").mkdir()
            for name, data in gather(dxf_jobs, "the DXF writer")[0].items():
                (tmp / name).write_bytes(data)
            progress(f"wrote boundaries/*.dxf ({len(seg.regions)} containment boundaries)")
            (tmp / "regions").mkdir()
            for name, text in texts.items():
                (tmp / name).write_text(text, encoding="ascii")
            progress(f"wrote {len(seg.regions)} region STEP files, assembly.step and boundaries.step")
        write_setup_sheet(tmp / "setup_sheet.csv", man)
        doc = man.to_json()
        (tmp / "manifest.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        if drawn is not None:
            from .report import write_page

            write_page(drawn)
            progress("wrote report.html and plots/")
    return out
