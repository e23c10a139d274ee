"""The OUTDIR report: ``report.html`` and ``plots/*.png`` (no OCP).

:func:`write_report` gathers the plot data (:class:`~freeseg_cad.plotdata.PlotData`) from the typed
manifest (:class:`~freeseg_cad.manifest.Manifest`) and the per-point values (taken from the result
when the writer has it, otherwise from ``points.csv``), has :mod:`freeseg_cad.plots` draw the PNGs
and writes the page from the sections of :mod:`freeseg_cad.report_sections` and
:mod:`freeseg_cad.report_cam`; :func:`rebuild_report` does the same from an OUTDIR's
``manifest.json`` (read once by :func:`~freeseg_cad.manifest.read_manifest`) and ``points.csv``
alone (``freeseg report OUTDIR``), so both give the same files. Matplotlib is imported only while
the plots are drawn.

The page links only to files that exist in the folder it is written in: the writer writes it
after every other file (:func:`draw_plots` draws the plots earlier, while the STEP translation runs
on the executor; :func:`write_page` writes the page last). docs/report.md describes the page, its
columns and the setup sheet.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .constants import KIND_COLOURS, KINDS
from .errors import InputError
from .manifest import Manifest, read_manifest
from .plotdata import PlotData, as_manifest, data_from_csv, data_from_result
from .plots import PLOT_FILES, write_plots
from .points_csv import REQUIRED_COLUMNS, read_points_table
from .report_cam import comparison_section, finishing_section, verification_section
from .report_html import page
from .report_sections import (
    Ctx,
    classification_section,
    files_box,
    footer,
    input_fit_section,
    kpis,
    machining_section,
    plots_section,
    regions_section,
    runtime_section,
    verdict_box,
    warnings_box,
)

__all__ = [
    "write_report",
    "draw_plots",
    "write_page",
    "DrawnPlots",
    "rebuild_report",
    "render_page",
    "read_points_table",
    "PlotData",
    "PLOT_FILES",
    "REQUIRED_COLUMNS",
    "KIND_COLOURS",
    "CAPTIONS",
]

_REWRITE = "rewrite the OUTDIR with `freeseg segment`"

#: Title and caption of every plot on the page.
CAPTIONS = {  # file: (title, caption)
    "kind_map.png": (
        "Kinds",
        "Convex (including planar), concave and saddle points, from the signs of "
        "K and H of the fitted surface.",
    ),
    "regions.png": (
        "Regions",
        "Region boundaries (Voronoi cells of the sites, merged per kind in the "
        "refined mode) over the kind map, with the region ids; a label that does not fit in its "
        "region stands beside it on a leader line. With many regions the labels are the ids' "
        "numbers (R07 is 7).",
    ),
    "residual.png": (
        "Material left",
        "The simulated finish of the written G-code: material left above the "
        "fitted surface after all region programs (legend: gouges, scallop classes, uncut), "
        "beside the region map.",
    ),
    "clusters.png": (
        "Clusters",
        "Every point in the shade of its nearest cluster centre of its own kind "
        "(its largest fuzzy membership: the clustering runs on u, v), and the centres, "
        "coloured by kind.",
    ),
    "tools.png": (
        "Tools",
        "The ball-end mill chosen for every region (gouge-free: its radius stays under "
        "the region's smallest concave radius).",
    ),
    "comparison.png": (
        "Segmented vs the baselines",
        "Tool path length and finishing time (minutes) of each "
        "way to finish the whole part against the regions with their own tools (stacked per "
        "region, coloured by kind); the percentages are what segmenting saves against each "
        "(negative: it takes longer).",
    ),
    "K_map.png": (
        "Gaussian curvature",
        "K = k1 k2 of the fitted surface at every point (1/mm²); saddles are K < 0.",
    ),
    "H_map.png": (
        "Mean curvature",
        "H = (k1 + k2) / 2 (1/mm), positive where the surface is concave (upward normal).",
    ),
    "deviation.png": (
        "Fit deviation",
        "Measured z minus the fitted surface at every point (µm): noise should look like noise.",
    ),
}


def render_page(man: Manifest, d: PlotData, folder: Path, plots: list[str]) -> str:
    """The HTML of ``report.html`` for plots ``plots`` (file names in ``folder/plots``).

    Links are made to the files that exist in ``folder`` now.
    """
    c = Ctx(man=man, d=d, folder=Path(folder), plots=tuple((f, *CAPTIONS[f]) for f in plots))
    parts = [
        kpis(c),
        warnings_box(c),
        verdict_box(c),
        files_box(c),
        machining_section(c),
        input_fit_section(c),
        classification_section(c),
        regions_section(c),
        finishing_section(c),
        comparison_section(c),
        verification_section(c),
        plots_section(c),
        runtime_section(c),
        footer(c),
    ]
    name = str(man.input.get("path") or "")
    name = Path(name).name if name and not name.startswith("<") else "in-memory cloud"
    kinds = {k: sum(1 for r in man.regions if r.kind == k) for k in KINDS}
    subtitle = (
        f"{man.input.get('points', d.n)} points, {len(man.regions)} regions "
        f"({', '.join(f'{v} {k}' for k, v in kinds.items())})"
    )
    return page(f"freeseg_cad report: {name}", subtitle, [p for p in parts if p])


@dataclass(frozen=True)
class DrawnPlots:
    """The plots of a report, drawn into ``folder/plots``, and the data its page is written from."""

    folder: Path
    man: Manifest
    data: PlotData
    plots: tuple[str, ...]  # file names in folder/plots, in page order


def draw_plots(
    folder: str | Path,
    manifest: Manifest | dict,
    res=None,
    *,
    residual: Callable[[Path], object] | None = None,
) -> DrawnPlots:
    """Draw ``folder/plots/*.png`` (the first half of :func:`write_report`; :func:`write_page` is
    the second). The plots need no other file of the OUTDIR, so a writer can draw them while other
    files are still being made, and write the page, which links the files it finds, last.

    Parameters and Raises are those of :func:`write_report`.
    """
    folder = Path(folder)
    man = as_manifest(manifest, f"{folder / 'manifest.json'}")
    d = data_from_result(man, res) if res is not None else data_from_csv(man, folder / "points.csv")
    plots = write_plots(d, folder / "plots", residual=residual)
    return DrawnPlots(folder, man, d, tuple(plots))


def write_page(drawn: DrawnPlots) -> Path:
    """Write ``report.html`` beside the plots of ``drawn``; links go to the files in the folder now.

    Returns
    -------
    Path
        ``folder/report.html``.
    """
    out = drawn.folder / "report.html"
    out.write_text(render_page(drawn.man, drawn.data, drawn.folder, list(drawn.plots)), encoding="utf-8")
    return out


def write_report(
    folder: str | Path,
    manifest: Manifest | dict,
    res=None,
    *,
    residual: Callable[[Path], object] | None = None,
) -> Path:
    """Write ``folder/report.html`` and ``folder/plots/*.png``.

    Parameters
    ----------
    folder : path
        An OUTDIR (or the writer's temporary folder); must exist and hold every other file of the
        OUTDIR already (the page links to the files it finds).
    manifest : Manifest or dict
        The manifest (a dict is checked by :meth:`Manifest.from_json`).
    res : SegmentationResult, optional
        Source of the per-point values; without it ``folder/points.csv`` is read.
    residual : callable, optional
        ``residual(path)`` writes the residual-material map PNG at ``path`` (e.g.
        ``lambda p: freeseg_cad.verify.render_residual(verification, p)``); the page shows it
        beside the region map.

    Returns
    -------
    Path
        ``folder/report.html``.

    Raises
    ------
    InputError
        A manifest dict that is not a valid manifest, or (without ``res``) a missing or malformed
        points.csv.
    """
    return write_page(draw_plots(folder, manifest, res, residual=residual))


def rebuild_report(outdir: str | Path) -> Path:
    """Rebuild ``report.html`` and ``plots/`` of an OUTDIR from its manifest.json and points.csv.

    The new files are drawn in a temporary folder inside OUTDIR and moved into place when complete;
    an old ``plots/`` is replaced, except ``plots/residual.png`` (the simulation's map, which the
    manifest and points.csv cannot redraw), which is kept.

    Returns
    -------
    Path
        ``OUTDIR/report.html``.

    Raises
    ------
    InputError
        OUTDIR, manifest.json or points.csv missing or malformed, or a points.csv whose row count
        differs from the manifest's.
    """
    out = Path(outdir)
    if not out.is_dir():
        raise InputError(f"{out}: no such folder; give an OUTDIR written by `freeseg segment`")
    man = read_manifest(out / "manifest.json")
    d = data_from_csv(man, out / "points.csv")
    n = man.input.get("points")
    if isinstance(n, int) and n != d.n:
        raise InputError(
            f"{out / 'points.csv'}: {d.n} rows but manifest.json says {n} points; "
            "the two files are from different runs: " + _REWRITE
        )
    old_residual = out / "plots" / "residual.png"
    keep = (lambda p: shutil.copyfile(old_residual, p)) if old_residual.is_file() else None
    tmp = Path(tempfile.mkdtemp(prefix=".report-", dir=out))
    try:
        plots = write_plots(d, tmp / "plots", residual=keep)
        (tmp / "report.html").write_text(render_page(man, d, out, plots), encoding="utf-8")
        old = out / "plots"
        if old.exists():
            shutil.rmtree(old)
        os.replace(tmp / "plots", old)
        os.replace(tmp / "report.html", out / "report.html")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out / "report.html"
