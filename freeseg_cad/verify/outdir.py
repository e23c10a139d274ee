"""``verify_outdir``: the simulation of an OUTDIR's written programs, from its manifest and surface.npz."""

from __future__ import annotations

import json
from concurrent.futures import Executor
from pathlib import Path

from ..errors import InputError
from .check import Targets, Verification, verify_programs

__all__ = ["verify_outdir", "outdir_inputs"]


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


def outdir_inputs(outdir: str | Path) -> dict:
    """The keyword arguments of :func:`verify_programs` for an OUTDIR.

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
    man = _load_manifest(out)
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
    surface_path = out / "surface.npz"
    if not surface_path.is_file():
        raise InputError(
            f"{out}: no surface.npz (the fitted surface): rerun freeseg segment with a version that writes it"
        )
    return dict(
        surface=BSplineSurface.load(surface_path),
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
