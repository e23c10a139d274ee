"""``verify_outdir``: the simulation of an OUTDIR's written programs, from its manifest and surface.npz."""

from __future__ import annotations

import json
from concurrent.futures import Executor
from pathlib import Path

from ..errors import InputError
from .check import Targets, Verification, verify_programs

__all__ = ["verify_outdir", "outdir_inputs", "report_lines"]


def _load_manifest(out: Path) -> dict:
    path = out / "manifest.json"
    if not out.is_dir():
        raise InputError(f"{out}: not a folder: give an OUTDIR written by freeseg segment")
    if not path.is_file():
        raise InputError(f"{out}: no manifest.json: give an OUTDIR written by freeseg segment")
    try:
        man = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the manifest ({exc})") from exc
    if not isinstance(man, dict) or man.get("format") != "freeseg-manifest":
        raise InputError(f"{path}: not a freeseg manifest (its format key is not 'freeseg-manifest')")
    return man


def _tools(regions: list, where: Path) -> dict[int, float]:
    tools: dict[int, float] = {}
    for r in regions:
        cam = r.get("cam") or {}
        if cam.get("tool_type", "ball") != "ball":
            raise InputError(
                f"{where}: region {r.get('id')}: tool type {cam.get('tool_type')!r}: the simulator "
                "models ball end mills only"
            )
        t, d = cam.get("tool_number"), cam.get("tool_diameter_mm")
        if t is not None and d is not None:
            t = int(round(float(t)))
            if t in tools and abs(tools[t] - float(d)) > 1e-9:
                raise InputError(f"{where}: T{t} is D{tools[t]:g} in one region and D{float(d):g} in another")
            tools[t] = float(d)
    return tools


def _order(man: dict, programs: dict) -> list[str]:
    seg = (man.get("comparison") or {}).get("segmented") or {}
    order = list(seg.get("order") or [])
    if order == ["whole"] or not order:  # the plan fell back to the raster; the region programs still exist
        order = list(((man.get("comparison") or {}).get("segmented_by_region") or {}).get("order") or [])
    order = [n for n in order if n in programs and n != "whole"]
    rest = sorted(n for n in programs if n != "whole" and n not in order)
    return order + rest


def outdir_inputs(outdir: str | Path, *, manifest: dict | None = None, surface=None) -> dict:
    """The keyword arguments of :func:`verify_programs` for an OUTDIR.

    ``manifest`` (a dict) and ``surface`` (a BSplineSurface) stand in for the files, so that a writer
    can verify its programs in the folder it is building, before the manifest is written.

    Reads ``manifest.json`` (regions' ``outline_uv``, ``cam.scallop_height_mm``,
    ``cam.depth_of_cut_mm``, ``cam.tool_number`` / ``tool_diameter_mm``, ``gcode``;
    ``comparison.segmented.order``; ``machining.program_zero_mm``, default [0, 0, 0]) and
    ``surface.npz`` (:meth:`freeseg_cad.surface.BSplineSurface.load`).

    Raises
    ------
    InputError
        Not an OUTDIR, no tool paths in it, a missing program or surface file.
    """
    from ..surface import BSplineSurface

    out = Path(outdir)
    man = manifest if manifest is not None else _load_manifest(out)
    where = out / "manifest.json"
    regions = man.get("regions") or []
    if not regions:
        raise InputError(f"{where}: no regions")
    programs, rings, scallop, stock = {}, {}, {}, []
    for r in regions:
        rid = r.get("id")
        if not r.get("outline_uv"):
            raise InputError(f"{where}: region {rid} has no outline_uv")
        rings[rid] = r["outline_uv"]
        cam = r.get("cam") or {}
        if "scallop_height_mm" not in cam:
            raise InputError(
                f"{where}: region {rid} has no cam.scallop_height_mm (written with --no-toolpaths?)"
            )
        scallop[rid] = float(cam["scallop_height_mm"])
        stock.append(float(cam.get("depth_of_cut_mm", 0.0)))
        if r.get("gcode"):
            programs[rid] = out / r["gcode"]
    if not programs:
        raise InputError(
            f"{out}: no region programs (toolpaths/*.nc): the OUTDIR was written with --no-toolpaths"
        )
    if (out / "toolpaths" / "whole.nc").is_file():
        programs["whole"] = out / "toolpaths" / "whole.nc"
    for name, p in programs.items():
        if not p.is_file():
            raise InputError(f"{p}: the manifest names this program ({name}) but the file is missing")
    zero = (man.get("machining") or {}).get("program_zero_mm") or [0.0, 0.0, 0.0]
    if surface is None:
        surface_path = out / "surface.npz"
        if not surface_path.is_file():
            raise InputError(
                f"{out}: no surface.npz (the fitted surface): rerun freeseg segment (a version writing it)"
            )
        surface = BSplineSurface.load(surface_path)
    return dict(
        source_root=out,
        surface=surface,
        programs=programs,
        regions=rings,
        stock_mm=max(stock),
        scallop_mm=scallop,
        order=_order(man, programs),
        tools=_tools(regions, where),
        program_zero_mm=[float(a) for a in zero],
    )


def verify_outdir(
    outdir: str | Path,
    *,
    cell_mm: float | None = None,
    targets: Targets | None = None,
    executor: Executor | None = None,
) -> Verification:
    """Simulate an OUTDIR's written G-code (region programs in ``comparison.segmented.order``, then
    ``whole.nc`` on its own) on its fitted surface.

    Parameters
    ----------
    outdir : str or Path
    cell_mm : float, optional
        Node spacing, mm (default: from the scallop and the smallest ball, see
        :func:`freeseg_cad.verify.check.choose_cell_mm`).
    targets : Targets, optional
    executor : concurrent.futures.Executor, optional
        Default inline.

    Returns
    -------
    Verification
    """
    kw = outdir_inputs(outdir)
    return verify_programs(**kw, cell_mm=cell_mm, targets=targets, executor=executor)


def report_lines(ver: Verification) -> list[str]:
    """The pass/fail line, then one line per region and per program with a problem (for the CLI)."""
    out = [ver.summary()]
    out.append(
        f"{'region':8} {'target':>7} {'gouge µm':>9} {'p99 mm':>8} {'max mm':>8} {'uncut mm²':>10}  verdict"
    )
    for rid, r in ver.regions.items():
        f = r.figures
        out.append(
            f"{rid:8} {r.target_scallop_mm:7.3f} {f.max_gouge_mm * 1000:9.1f} {f.scallop_p99_mm:8.4f} "
            f"{f.scallop_max_mm:8.4f} {f.uncut_area_mm2:10.2f}  {'pass' if r.passed else 'FAIL'}"
        )
    for name, p in ver.programs.items():
        bad = []
        if p.rapids_into_stock:
            bad.append(f"{p.rapids_into_stock} rapid(s) into the stock")
        if p.min_rapid_clearance_mm is not None and p.min_rapid_clearance_mm < 0:
            bad.append(
                f"least rapid clearance {p.min_rapid_clearance_mm:.3f} mm at line {p.worst_rapid_line}"
            )
        if p.transfer_in_clearance_mm is not None and p.transfer_in_clearance_mm < 0:
            bad.append(f"the transfer into it passes {p.transfer_in_clearance_mm:.3f} mm from the stock")
        if bad:
            out.append(f"{name}: " + "; ".join(bad))
    if ver.whole is not None:
        w = ver.whole
        out.append(
            f"whole.nc alone: {'PASS' if w.passed else 'FAIL'}: "
            f"gouge {w.figures.max_gouge_mm * 1000:.1f} µm, "
            f"p99 {w.figures.scallop_p99_mm:.4f} mm, uncut {w.figures.uncut_fraction:.3%}"
        )
    for f in ver.segmented.failures:
        out.append(f"fail: {f}")
    return out
