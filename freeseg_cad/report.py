"""The OUTDIR report: ``report.html`` and ``plots/*.png`` (no OCP).

:func:`write_report` gathers the plot data (:class:`PlotData`) from the manifest and the per-point
values (taken from the result when the exporter has it, otherwise from ``points.csv``), has
:mod:`freeseg_cad.plots` draw the PNGs and writes the page; :func:`rebuild_report` does the same
from an OUTDIR's ``manifest.json`` and ``points.csv`` alone (``freeseg report OUTDIR``), so both
give the same files. Matplotlib is imported only while the plots are drawn.

Manifest keys read (DESIGN.md, all but ``format`` and ``regions`` optional):
``input``, ``fit``, ``classification.fractions``, ``classification.planar_curvature_per_mm``,
``surface_area_mm2``, ``regions[i]`` (``id``, ``kind``, ``area_mm2``, ``points``, ``purity``,
``min_radius_of_curvature_mm``, ``centroid_uv``, ``outline_uv``, ``cam``, ``toolpath``),
``segmentation.boundary``, ``segmentation.sites`` (a list of ``{"uv", "kind", "region"}``),
``segmentation.cluster_centres`` (the same form), ``comparison``, ``timings_s``. Without
``outline_uv`` the region boundaries are drawn where neighbouring pixels change region; without
sites the region centroids stand in.
"""

from __future__ import annotations

import html
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .constants import KIND_COLOURS, KINDS
from .errors import InputError
from .plots import PLOT_FILES, _cam, write_plots
from .points_csv import REQUIRED_COLUMNS, _decode, _read_table, read_points_table

__all__ = ["write_report", "rebuild_report", "read_points_table", "PlotData", "PLOT_FILES",
           "REQUIRED_COLUMNS", "KIND_COLOURS", "CAPTIONS"]

#: The columns the plots draw (a rebuild reads only these).
_PLOTTED = ("u", "v", "z", "K", "H", "z_fit", "kind", "region")
_REWRITE = "rewrite the OUTDIR with `freeseg segment`"

#: Title and caption of every plot on the page.
CAPTIONS = {  # file: (title, caption)
    "kind_map.png": ("Kinds", "Convex (including planar), concave and saddle points, from the signs of "
                     "K and H of the fitted surface."),
    "regions.png": ("Regions", "Region boundaries (Voronoi cells of the sites, merged per kind in the "
                    "refined mode) over the kind map, with the region ids."),
    "clusters.png": ("Clusters", "Every point in the shade of its nearest cluster centre of its own kind "
                     "(its largest fuzzy membership: the clustering runs on u, v), and the centres, "
                     "coloured by kind."),
    "tools.png": ("Tools", "The ball-end mill chosen for every region (gouge-free: its radius stays under "
                  "the region's smallest concave radius)."),
    "comparison.png": ("Whole vs segmented", "Tool path length and finishing time of the whole surface "
                       "with one tool against the regions with their own tools (stacked per region)."),
    "K_map.png": ("Gaussian curvature", "K = k1 k2 of the fitted surface at every point (1/mm²); saddles "
                  "are K < 0."),
    "H_map.png": ("Mean curvature", "H = (k1 + k2) / 2 (1/mm), positive where the surface is concave "
                  "(upward normal)."),
    "deviation.png": ("Fit deviation", "Measured z minus the fitted surface at every point (µm): noise "
                      "should look like noise."),
}


# ------------------------------------------------------------------------------------------------
# the plot data
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PlotData:
    """What the plots are drawn from (:func:`freeseg_cad.plots.write_plots`).

    Attributes
    ----------
    manifest : dict
        The manifest (DESIGN.md); ``regions``, ``segmentation``, ``classification`` and
        ``comparison`` are read.
    regions : list of dict
        ``manifest["regions"]`` (the dict entries), in order.
    u, v : (n,) float
        Parameters of every point, mm.
    kind_code : (n,) int
        Index into :data:`~freeseg_cad.constants.KINDS`, -1 for an unknown kind.
    region_code : (n,) int
        Index into ``regions``, -1 for none.
    columns : dict of (n,) float
        ``K`` (1/mm²), ``H`` (1/mm), ``z`` (mm) and ``z_fit`` (mm) when known.
    grid : GridLayout or None
        The regular grid of (u, v) (:func:`freeseg_cad.fit.detect_grid`), None when scattered.
    colours : dict
        Kind name -> RGB in [0, 1].
    """

    manifest: dict
    regions: list
    u: np.ndarray
    v: np.ndarray
    kind_code: np.ndarray
    region_code: np.ndarray
    columns: dict
    grid: object | None
    colours: dict
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def n(self) -> int:
        return len(self.u)

    def segmentation(self) -> dict:
        seg = self.manifest.get("segmentation")
        return seg if isinstance(seg, dict) else {}

    def region_centroid(self, i: int):
        c = self.regions[i].get("centroid_uv")
        if isinstance(c, (list, tuple)) and len(c) == 2 and all(isinstance(x, (int, float)) for x in c):
            return float(c[0]), float(c[1])
        if "centroids" not in self._cache:  # every region's mean (u, v) at once
            m = self.region_code >= 0
            cnt = np.bincount(self.region_code[m], minlength=len(self.regions)).astype(float)
            su = np.bincount(self.region_code[m], self.u[m], minlength=len(self.regions))
            sv = np.bincount(self.region_code[m], self.v[m], minlength=len(self.regions))
            with np.errstate(invalid="ignore", divide="ignore"):
                self._cache["centroids"] = (su / cnt, sv / cnt, cnt)
        su, sv, cnt = self._cache["centroids"]
        return None if cnt[i] == 0 else (float(su[i]), float(sv[i]))

    def outlines(self, i: int):
        rings = self.regions[i].get("outline_uv")
        try:
            out = [np.asarray(r, float).reshape(-1, 2) for r in rings or []]
        except (TypeError, ValueError):
            return None
        return out or None


def _manifest_regions(manifest: dict) -> list[dict]:
    return [r for r in manifest.get("regions") or [] if isinstance(r, dict)]


def _lookup(positions: dict):
    """names -> (k,) int64 array of ``positions[name]``, -1 for a name not in it."""
    return lambda names: np.array([positions.get(str(s), -1) for s in names], dtype=np.int64)


def _kind_lookup():
    return _lookup({k: i for i, k in enumerate(KINDS)})


def _region_lookup(regions: list[dict]):
    return _lookup({str(r.get("id")): i for i, r in enumerate(regions)})


def _data_from_result(manifest: dict, res) -> PlotData:
    """The plot data straight from a SegmentationResult (its kind codes and regions, its grid)."""
    regions = _manifest_regions(manifest)
    seg = res.segmentation
    n = res.cloud.n
    if seg is not None and len(seg.regions):
        lut = np.append(_region_lookup(regions)([r.id for r in seg.regions]), -1)  # index -1 -> -1
        region_code = lut[np.asarray(seg.point_region, dtype=np.int64)]
    else:
        region_code = np.full(n, -1, dtype=np.int64)
    uv = res.fit.uv
    if hasattr(res.fit, "grid"):  # the fit's own detect_grid of the points' (x, y) = (u, v)
        grid = res.fit.grid
    else:
        from .fit import detect_grid

        grid = detect_grid(uv)
    c = res.curvature
    return PlotData(manifest=manifest, regions=regions, u=uv[:, 0], v=uv[:, 1],
                    kind_code=np.asarray(res.kinds, dtype=np.int64), region_code=region_code,
                    columns={"K": c.K, "H": c.H, "z": res.cloud.points[:, 2], "z_fit": res.fit.z_fit},
                    grid=grid, colours=dict(KIND_COLOURS))


def _data_from_csv(manifest: dict, path: Path) -> PlotData:
    """The plot data from points.csv (only the columns the plots draw are read)."""
    from .fit import detect_grid

    numeric, text = _read_table(path, _PLOTTED)
    regions = _manifest_regions(manifest)
    u, v = numeric["u"], numeric["v"]
    return PlotData(manifest=manifest, regions=regions, u=u, v=v,
                    kind_code=_decode(text["kind"], _kind_lookup()).astype(np.int64),
                    region_code=_decode(text["region"], _region_lookup(regions)).astype(np.int64),
                    columns={k: numeric[k] for k in ("K", "H", "z", "z_fit") if k in numeric},
                    grid=detect_grid(np.column_stack([u, v])), colours=dict(KIND_COLOURS))


# ------------------------------------------------------------------------------------------------
# HTML
# ------------------------------------------------------------------------------------------------
def _num_cell(value, key: str, *, digits: int = 4, scale: float = 1.0, pct: bool = False) -> str:
    """A table cell with the display value and the exact manifest value (``data-value``)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        return f'<td class="num" data-key="{html.escape(key)}" data-value="">–</td>'
    shown = value * (100.0 if pct else scale)
    text = f"{shown:.{digits}g}" if abs(shown) >= 1e-3 or shown == 0 else f"{shown:.3e}"
    if pct:
        text = f"{shown:.{max(digits - 2, 1)}f} %"
    elif isinstance(value, int):
        text = f"{value:d}"
    return f'<td class="num" data-key="{html.escape(key)}" data-value="{value!r}">{text}</td>'


def _text_cell(value, key: str = "") -> str:
    k = f' data-key="{html.escape(key)}"' if key else ""
    return f"<td{k}>{html.escape('' if value is None else str(value))}</td>"


def _table(headers: list[str], rows: list[list[str]], cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "\n".join(f"<tr>{''.join(r)}</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>\n{body}\n</tbody></table>'


def _swatch(rgb) -> str:
    r, g, b = (int(round(c * 255)) for c in rgb[:3])
    return f'<span class="sw" style="background:#{r:02x}{g:02x}{b:02x}"></span>'


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1d1d1f;
background:#fafafa}
header{background:#1f2933;color:#fff;padding:18px 32px}
header h1{margin:0 0 4px;font-size:22px;font-weight:600}
header p{margin:0;color:#cbd2d9;font-size:14px}
main{padding:8px 32px 40px;max-width:1500px}
h2{font-size:17px;margin:28px 0 8px;border-bottom:1px solid #d9dde1;padding-bottom:4px}
table{border-collapse:collapse;font-size:13px;background:#fff;margin:4px 0 8px}
th,td{border:1px solid #d9dde1;padding:3px 8px;white-space:nowrap}
th{white-space:normal}
th{background:#eef1f4;font-weight:600;text-align:left}
td.num{text-align:right;font-variant-numeric:tabular-nums}
.sw{display:inline-block;width:11px;height:11px;border:1px solid #555;margin-right:5px;vertical-align:-1px}
.kpi{display:flex;gap:14px;flex-wrap:wrap;margin:16px 0}
.kpi div{background:#fff;border:1px solid #d9dde1;border-radius:6px;padding:8px 14px;min-width:120px}
.kpi b{display:block;font-size:20px}
.kpi span{font-size:12px;color:#52606d}
.plots{display:grid;grid-template-columns:repeat(auto-fill,minmax(520px,1fr));gap:18px}
figure{margin:0;background:#fff;border:1px solid #d9dde1;border-radius:6px;padding:8px}
figure img{width:100%;height:auto}
figcaption{font-size:13px;color:#3e4c59;margin-top:4px}
.note{font-size:12px;color:#616e7c}
"""


def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _html(m: dict, d: PlotData, plots: list[tuple[str, str, str]]) -> str:
    inp = m.get("input") if isinstance(m.get("input"), dict) else {}
    fit = m.get("fit") if isinstance(m.get("fit"), dict) else {}
    comp = m.get("comparison") if isinstance(m.get("comparison"), dict) else None
    name = str(inp.get("path") or "")
    name = Path(name).name if name and not name.startswith("<") else "in-memory cloud"
    kinds = {k: sum(1 for r in d.regions if r.get("kind") == k) for k in KINDS}
    subtitle = (f"{inp.get('points', d.n)} points, {len(d.regions)} regions "
                f"({', '.join(f'{v} {k}' for k, v in kinds.items())})")
    kpi = [(f"{len(d.regions)}", "regions")]
    if isinstance(m.get("surface_area_mm2"), (int, float)):
        kpi.append((f"{m['surface_area_mm2']:.1f} mm²", "surface area"))
    if isinstance(fit.get("rms_deviation_mm"), (int, float)):
        kpi.append((f"{fit['rms_deviation_mm'] * 1e3:.2f} µm", "rms deviation of the fit"))
    for key, what in (("time_reduction", "finishing time"), ("path_reduction", "tool path")):
        red = (comp or {}).get(key)
        if isinstance(red, (int, float)):  # a negative reduction is an increase: say so
            kpi.append((f"{abs(red):.1%}", f"{what} {'saved' if red >= 0 else 'added'} by segmenting"))
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>freeseg_cad report: {html.escape(name)}</title><style>{_CSS}</style></head><body>",
        f"<header><h1>freeseg_cad report: {html.escape(name)}</h1>",
        f"<p>{html.escape(subtitle)}</p></header><main>",
        '<div class="kpi">' + "".join(f"<div><b>{html.escape(a)}</b><span>{html.escape(b)}</span></div>"
                                      for a, b in kpi) + "</div>",
    ]
    # input and fit
    rows = [[_text_cell(inp.get("path"), "input.path"), _num_cell(inp.get("points"), "input.points"),
             _text_cell((inp.get("sha256") or "")[:16], "")]]
    parts.append("<h2>Input</h2>" + _table(["file", "points", "sha256 (first 16 hex)"], rows))
    fr = [[_num_cell(fit.get("max_deviation_mm"), "fit.max_deviation_mm", scale=1e3),
           _num_cell(fit.get("rms_deviation_mm"), "fit.rms_deviation_mm", scale=1e3),
           _num_cell(fit.get("max_between_samples_mm"), "fit.max_between_samples_mm", scale=1e3),
           _text_cell(" × ".join(str(x) for x in fit.get("degree") or []), "fit.degree"),
           _text_cell(" × ".join(str(x) for x in fit.get("poles") or []), "fit.poles"),
           _text_cell(fit.get("layout"), "fit.layout"), _num_cell(fit.get("outliers"), "fit.outliers"),
           _num_cell(m.get("surface_area_mm2"), "surface_area_mm2", digits=7)]]
    parts.append("<h2>Fit</h2>" + _table(
        ["max deviation (µm)", "rms deviation (µm)", "max between samples (µm)", "degree (u × v)",
         "poles (u × v)", "layout", "outliers (points)", "surface area (mm²)"], fr))
    cls = m.get("classification") if isinstance(m.get("classification"), dict) else {}
    frac = cls.get("fractions") if isinstance(cls.get("fractions"), dict) else {}
    crow = [[f"<td>{_swatch(d.colours[k])}{k}</td>",
             _num_cell(frac.get(k), f"classification.fractions.{k}", pct=True),
             _num_cell(kinds[k], ""),
             _num_cell(sum(float(r.get("area_mm2") or 0) for r in d.regions if r.get("kind") == k), "",
                       digits=6)] for k in KINDS]
    note = ""
    if isinstance(cls.get("planar_curvature_per_mm"), (int, float)):
        note = (f'<p class="note">Planar below |k| = {cls["planar_curvature_per_mm"]:.3g} /mm '
                "(reported as convex). " + html.escape(str(cls.get("rule", ""))) + "</p>")
    heads = ["kind", "points (share)", "regions", "region area (mm²)"]
    parts.append("<h2>Classification</h2>" + _table(heads, crow) + note)
    # regions
    rrows = []
    for i, r in enumerate(d.regions):
        cam = _cam(r)
        tp = r.get("toolpath") if isinstance(r.get("toolpath"), dict) else {}
        k = f"regions.{i}"
        rrows.append([
            _text_cell(r.get("id"), f"{k}.id"),
            f'<td data-key="{k}.kind">{_swatch(d.colours.get(str(r.get("kind")), (0.7, 0.7, 0.7)))}'
            f'{html.escape(str(r.get("kind")))}</td>',
            _num_cell(r.get("area_mm2"), f"{k}.area_mm2", digits=6),
            _num_cell(r.get("points"), f"{k}.points"),
            _num_cell(r.get("purity"), f"{k}.purity", pct=True),
            _num_cell(r.get("min_radius_of_curvature_mm"), f"{k}.min_radius_of_curvature_mm"),
            _text_cell(cam.get("tool_id") or cam.get("tool_type"), f"{k}.cam.tool_id"),
            _num_cell(cam.get("tool_diameter_mm"), f"{k}.cam.tool_diameter_mm"),
            _num_cell(cam.get("spindle_rpm"), f"{k}.cam.spindle_rpm", digits=6),
            _num_cell(cam.get("feed_mm_min"), f"{k}.cam.feed_mm_min", digits=6),
            _num_cell(cam.get("stepover_mm"), f"{k}.cam.stepover_mm"),
            _num_cell(cam.get("scallop_height_mm"), f"{k}.cam.scallop_height_mm"),
            _num_cell(cam.get("depth_of_cut_mm"), f"{k}.cam.depth_of_cut_mm"),
            _num_cell(tp.get("length_mm"), f"{k}.toolpath.length_mm", digits=6),
            _num_cell(tp.get("time_s"), f"{k}.toolpath.time_s", digits=5),
        ])
    parts.append("<h2>Regions</h2>" + _table(
        ["region", "kind", "area (mm²)", "points", "purity", "min concave radius (mm)", "tool", "tool ⌀ (mm)",
         "spindle (rpm)", "feed (mm/min)", "step-over (mm)", "scallop (mm)", "depth of cut (mm)",
         "path length (mm)", "time (s)"], rrows, "regions"))
    # comparison
    if comp and isinstance(comp.get("whole"), dict) and isinstance(comp.get("segmented"), dict):
        w, s = comp["whole"], comp["segmented"]
        crows = [
            [_text_cell("whole surface"),
             _num_cell(w.get("tool_diameter_mm"), "comparison.whole.tool_diameter_mm"),
             _num_cell(w.get("length_mm"), "comparison.whole.length_mm", digits=6),
             _num_cell(w.get("time_s"), "comparison.whole.time_s", digits=6),
             _num_cell(w.get("tool_changes"), "comparison.whole.tool_changes")],
            [_text_cell("segmented"), _text_cell("per region"),
             _num_cell(s.get("length_mm"), "comparison.segmented.length_mm", digits=6),
             _num_cell(s.get("time_s"), "comparison.segmented.time_s", digits=6),
             _num_cell(s.get("tool_changes"), "comparison.segmented.tool_changes")],
            [_text_cell("reduction"), _text_cell(""),
             _num_cell(comp.get("path_reduction"), "comparison.path_reduction", pct=True),
             _num_cell(comp.get("time_reduction"), "comparison.time_reduction", pct=True), _text_cell("")],
        ]
        parts.append("<h2>Whole vs segmented finishing</h2>" + _table(
            ["", "tool ⌀ (mm)", "path length (mm)", "time (s)", "tool changes"], crows))
    else:
        parts.append('<h2>Whole vs segmented finishing</h2><p class="note">No tool paths were computed '
                     "(--no-toolpaths): no comparison.</p>")
    # plots
    parts.append('<h2>Plots</h2><div class="plots">')
    for fname, title, caption in plots:
        t = html.escape(title)
        parts.append(f'<figure><a href="plots/{fname}"><img src="plots/{fname}" alt="{t}"></a>'
                     f"<figcaption><b>{html.escape(title)}.</b> {html.escape(caption)}</figcaption></figure>")
    parts.append("</div>")
    t = m.get("timings_s") if isinstance(m.get("timings_s"), dict) else {}
    if t:
        parts.append("<h2>Run time</h2>" + _table(
            [f"{k} (s)" for k in t], [[_num_cell(v, f"timings_s.{k}", digits=3) for k, v in t.items()]]))
    gen = html.escape(str(m.get("generator", "freeseg_cad")))
    parts.append(f'<p class="note">Written by {gen}. Plots are in plots/; the numbers are those of '
                 "manifest.json (every number cell carries its exact value in data-value).</p>"
                 "</main></body></html>")
    return "\n".join(parts) + "\n"


# ------------------------------------------------------------------------------------------------
# public
# ------------------------------------------------------------------------------------------------
def write_report(folder: str | Path, manifest: dict, res=None) -> Path:
    """Write ``folder/report.html`` and ``folder/plots/*.png``.

    Parameters
    ----------
    folder : path
        An OUTDIR (or the exporter's temporary folder); must exist.
    manifest : dict
        The manifest (DESIGN.md).
    res : SegmentationResult, optional
        Source of the per-point table; without it ``folder/points.csv`` is read.

    Returns
    -------
    Path
        ``folder/report.html``.
    """
    folder = Path(folder)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("regions"), list):
        raise InputError("write_report: the manifest must be a dict with a 'regions' list (DESIGN.md)")
    if res is not None:
        d = _data_from_result(manifest, res)
    else:
        d = _data_from_csv(manifest, folder / "points.csv")
    plots = [(f, *CAPTIONS[f]) for f in write_plots(d, folder / "plots")]
    out = folder / "report.html"
    out.write_text(_html(manifest, d, plots), encoding="utf-8")
    return out


def _read_manifest(path: Path) -> dict:
    if not path.is_file():
        raise InputError(f"{path}: no such file; give an OUTDIR written by `freeseg segment`")
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: line {exc.lineno}: not valid JSON ({exc.msg}); "
                         + _REWRITE) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc}); {_REWRITE}") from exc
    if not isinstance(m, dict) or m.get("format") != "freeseg-manifest":
        raise InputError(f"{path}: not a freeseg manifest (no \"format\": \"freeseg-manifest\"); "
                         "give an OUTDIR written by `freeseg segment`")
    regions = m.get("regions")
    if not isinstance(regions, list) or not all(isinstance(r, dict) and "id" in r for r in regions):
        raise InputError(f"{path}: \"regions\" must be a list of objects with an \"id\"; "
                         + _REWRITE)
    return m


def rebuild_report(outdir: str | Path) -> Path:
    """Rebuild ``report.html`` and ``plots/`` of an OUTDIR from its manifest.json and points.csv.

    The new files are drawn in a temporary folder inside OUTDIR and moved into place when complete;
    an old ``plots/`` is replaced.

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
    m = _read_manifest(out / "manifest.json")
    d = _data_from_csv(m, out / "points.csv")
    n = _get(m, "input", "points")
    if isinstance(n, int) and n != d.n:
        raise InputError(f"{out / 'points.csv'}: {d.n} rows but manifest.json says {n} points; "
                         "the two files are from different runs: " + _REWRITE)
    tmp = Path(tempfile.mkdtemp(prefix=".report-", dir=out))
    try:
        plots = [(f, *CAPTIONS[f]) for f in write_plots(d, tmp / "plots")]
        (tmp / "report.html").write_text(_html(m, d, plots), encoding="utf-8")
        old = out / "plots"
        if old.exists():
            shutil.rmtree(old)
        os.replace(tmp / "plots", old)
        os.replace(tmp / "report.html", out / "report.html")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out / "report.html"
