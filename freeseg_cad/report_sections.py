"""The sections of ``report.html``, one function each, from the typed manifest (no OCP).

Each section takes a :class:`Ctx` (the manifest, the plot data, the OUTDIR the links point into)
and returns its HTML, or ``""`` when the manifest has nothing for it. The page's order
(:func:`sections`): what the reader must know first (warnings, the simulated verdict, the files),
then the job (machine, datum, order), the data (input, fit, kinds), the regions and their
finishing, the comparison with the baselines, the verification figures, the plots, the run time.

Manifest keys (docs/format.md) the sections use where present and do without otherwise:
``warnings``, ``verification`` (``passed``, ``max_gouge_mm``, ``scallop_p99_mm``, ``uncut_fraction``,
``min_rapid_clearance_mm``, ``cell_mm``, ``failures``, ``regions.<id>``, ``whole``), ``machining``
(``machine``, ``library``, ``material``, ``work_offset``, ``work_zero``, ``program_zero_mm``,
``safe_z_mm``, ``order``, ``total_time_s``, ``tool_changes``, ``tolerance_mm``), per region
``area_xy_mm2``, ``boundary_dxf``, ``cam.tool_number``, ``cam.plunge_feed_mm_min``, ``cam.tolerance_mm``,
``cam.stock_to_leave_mm``, ``cam.min_flute_length_mm``, ``cam.rest_*``, and ``comparison.baselines``
/ ``comparison.time_reduction_vs`` / ``comparison.note``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .constants import KINDS
from .manifest import Manifest, RegionRecord
from .plotdata import PlotData
from .report_html import (
    PURITY_FLAG,
    Column,
    esc,
    html_cell,
    is_num,
    link,
    minutes_text,
    none_cell,
    num_cell,
    table,
    text_cell,
    time_cell,
)

__all__ = [
    "Ctx",
    "no_concave_radius",
    "STAGES",
    "get",
    "anchor",
    "region_link",
    "figure",
    "baseline_title",
    "Spec",
    "always",
    "any_cam",
    "cam_num",
    "table_rows",
]


@dataclass(frozen=True)
class Ctx:
    """What every section reads.

    Attributes
    ----------
    man : Manifest
    d : PlotData
    folder : Path
        The folder the page is written in: links are made only to files that exist there.
    plots : tuple of (file, title, caption)
        The plots drawn into ``folder/plots``.
    """

    man: Manifest
    d: PlotData
    folder: Path
    plots: tuple

    def exists(self, rel: str | None) -> bool:
        return bool(rel) and (self.folder / rel).is_file()

    @property
    def planar_radius_mm(self) -> float | None:
        """Radii above this are planar (``1 / classification.planar_curvature_per_mm``), None if unknown."""
        k = self.man.classification.get("planar_curvature_per_mm")
        return 1.0 / k if is_num(k) and k > 0 else None


def get(d, *keys):
    """``d[k0][k1]...``, None where a level is missing or not a dict."""
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def no_concave_radius(rmin, planar_radius_mm: float | None) -> bool:
    """True where a region's ``min_radius_of_curvature_mm`` means "none": null, or above the
    planar radius (the region curves nowhere concavely more than a plane does)."""
    return rmin is None or (planar_radius_mm is not None and rmin > planar_radius_mm)


def _swatch(rgb) -> str:
    r, g, b = (int(round(c * 255)) for c in rgb[:3])
    return f'<span class="sw" style="background:#{r:02x}{g:02x}{b:02x}"></span>'


def anchor(region_id: str) -> str:
    return f"region-{region_id}"


def region_link(c: Ctx, region_id) -> str:
    ids = {r.id for r in c.man.regions}
    return link(f"#{anchor(region_id)}", region_id) if region_id in ids else esc(region_id)


# ------------------------------------------------------------------------------------------------
# the top of the page
# ------------------------------------------------------------------------------------------------
def kpis(c: Ctx) -> str:
    m, comp = c.man, c.man.comparison or {}
    items = [(f"{len(m.regions)}", "regions", "")]
    if is_num(m.surface_area_mm2):
        items.append((f"{m.surface_area_mm2:.1f} mm²", "surface area", ""))
    if is_num(m.fit.get("rms_deviation_mm")):
        items.append((f"{m.fit['rms_deviation_mm'] * 1e3:.2f} µm", "rms deviation of the fit", ""))
    total = get(m.machining, "total_time_s") or get(comp, "segmented", "time_s")
    if is_num(total):
        items.append((minutes_text(total), "segmented finishing time", ""))
    for name, red in _reductions(comp):
        what = "time saved" if red >= 0 else "time added"
        items.append(
            (
                f"{abs(red):.1%}",
                f"{what} by segmenting vs {_BASELINE_NAMES.get(name, name)}",
                "" if red >= 0 else "worse",
            )
        )
    red = comp.get("path_reduction")
    if is_num(red):
        items.append(
            (
                f"{abs(red):.1%}",
                f"tool path {'saved' if red >= 0 else 'added'} vs the single raster",
                "" if red >= 0 else "worse",
            )
        )
    cells = "".join(f'<div class="{cls}"><b>{esc(a)}</b><span>{esc(b)}</span></div>' for a, b, cls in items)
    return f'<div class="kpi">{cells}</div>'


def _reductions(comp: dict) -> list[tuple[str, float]]:
    """(baseline name, time reduction) against each baseline, or against the whole raster alone."""
    vs = comp.get("time_reduction_vs")
    if isinstance(vs, dict) and vs:
        return [(k, float(v)) for k, v in vs.items() if is_num(v)]
    red = comp.get("time_reduction")
    return [("single_raster", float(red))] if is_num(red) else []


#: A code with more warnings than this is shown as one collapsible entry (its warnings inside).
GROUP_ABOVE = 3


def _warning_item(c: Ctx, n) -> str:
    where = f"{region_link(c, n.region)}: " if n.region else ""
    return f'<li>{where}{esc(n.message)} <span class="code">({esc(n.code)})</span></li>'


def warnings_box(c: Ctx) -> str:
    """The manifest's ``warnings``: one entry each, linked to its region; a code with many warnings
    (a failed simulation in most regions) folds them into one entry that opens."""
    w = c.man.warnings
    if not w:
        return ""
    codes: dict[str, list] = {}
    for n in w:
        codes.setdefault(n.code, []).append(n)
    items = []
    for code, ns in codes.items():
        if len(ns) <= GROUP_ABOVE:
            items += [_warning_item(c, n) for n in ns]
            continue
        regions = ", ".join(region_link(c, n.region) for n in ns if n.region)
        inner = "".join(_warning_item(c, n) for n in ns)
        items.append(
            f'<li><details><summary>{len(ns)} × <span class="code">{esc(code)}</span>'
            f"{f' ({regions})' if regions else ''}</summary><ul>{inner}</ul></details></li>"
        )
    head = f"<b>{len(w)} warning{'s' if len(w) != 1 else ''}</b> about the data or the result"
    return f'<div class="box warnings" id="warnings">{head}<ul>{"".join(items)}</ul></div>'


def _verdict_details(c: Ctx, v: dict) -> str:
    """The regions that fail (linked to their figures) and the part's own failures."""
    regions = v.get("regions") if isinstance(v.get("regions"), dict) else {}
    failing = [rid for rid, rv in regions.items() if isinstance(rv, dict) and rv.get("passed") is False]
    own = {f for rv in regions.values() if isinstance(rv, dict) for f in rv.get("failures") or []}
    rest = [f for f in v.get("failures") or [] if isinstance(f, str) and f not in own]
    items = []
    if failing:
        links = ", ".join(link(f"#verification-{rid}", str(rid)) for rid in failing)
        items.append(f"<li>{len(failing)} of {len(regions)} regions fail: {links}</li>")
    items += [f"<li>{esc(f)}</li>" for f in rest]
    return f"<ul>{''.join(items)}</ul>" if items else ""


def verdict_box(c: Ctx) -> str:
    """The simulated finish's pass/fail line (``verification``), or a note that there is none."""
    v = c.man.verification
    if not v:
        if c.man.comparison is None:
            return ""
        return (
            '<div class="box untested">The written G-code has not been simulated: run '
            '<span class="code">freeseg verify OUTDIR</span> before machining.</div>'
        )
    ok = v.get("passed")
    verdict = "PASS" if ok is True else "FAIL" if ok is False else "no verdict"
    parts = []
    for key, label, fmt in (
        ("max_gouge_mm", "max gouge", lambda x: f"{x * 1e3:.1f} µm"),
        ("scallop_p99_mm", "scallop p99", lambda x: f"{x:.4f} mm"),
        ("uncut_fraction", "uncut", lambda x: f"{x:.3%} of the part"),
        ("min_rapid_clearance_mm", "least rapid clearance", lambda x: f"{x:.3f} mm"),
    ):
        if is_num(v.get(key)):
            parts.append(f"{label} {fmt(v[key])}")
    cell = f" (z-map at {v['cell_mm']:g} mm cells)" if is_num(v.get("cell_mm")) else ""
    cls = "pass" if ok is True else "fail"
    return (
        f'<div class="box {cls}" id="verdict"><b>Simulated finish of the written G-code{esc(cell)}: '
        f"{verdict}</b>: {esc(', '.join(parts))}. {link('#verification', 'Figures per region')}."
        f"{_verdict_details(c, v)}</div>"
    )


#: Files of OUTDIR the page links to when they exist (path, what it is).
TOP_FILES = (
    ("assembly.step", "assembly.step", "every region as a named, coloured component with its CAM attributes"),
    (
        "boundaries.step",
        "boundaries.step",
        "each region's boundary wires on the surface, one named set per region",
    ),
    ("setup_sheet.csv", "setup sheet", "one row per region for the machinist (times in minutes)"),
    ("toolpaths/whole.nc", "whole.nc", "the single-raster baseline program"),
    ("manifest.json", "manifest.json", "every figure of this page, machine-readable"),
    ("points.csv", "points.csv", "every input point with its curvature, kind and region"),
)


def files_box(c: Ctx) -> str:
    links = [link(rel, text, title=what) for rel, text, what in TOP_FILES if c.exists(rel)]
    if not links:
        return ""
    return (
        '<p class="files"><b>Files:</b> '
        + " ".join(links)
        + ' <span class="note">(per region: STEP, G-code and DXF in the finishing table)</span></p>'
    )


# ------------------------------------------------------------------------------------------------
# the job: machine, library, datum, order
# ------------------------------------------------------------------------------------------------
def _library_facts(path) -> dict:
    """``name``, ``material``, ``description`` of a tool library TOML, {} if it cannot be read."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - exercised on 3.10 only
        import tomli as tomllib
    try:
        with open(path, "rb") as f:
            lib = tomllib.load(f)
    except (OSError, TypeError, ValueError):
        return {}
    return {k: lib[k] for k in ("name", "material", "description") if isinstance(lib.get(k), str)}


def _fact(label: str, value_html: str, *, key: str = "", value=None, help: str = "") -> str:
    a = f' data-key="{esc(key)}" data-value="{esc(repr(value))}"' if key else ""
    t = f' title="{esc(help)}"' if help else ""
    return f"<dt{t}>{esc(label)}</dt><dd{a}>{value_html}</dd>"


def _named(mach: dict, key: str, path) -> tuple[str | None, dict]:
    """The machine's or the library's name (``machining.<key>``, else the TOML ``path`` names it,
    else its file name) and what that file says of itself."""
    facts = {} if mach.get(key) else _library_facts(path)
    name = mach.get(key) or facts.get("name") or (Path(str(path)).stem if path else None)
    return name, facts


def machining_section(c: Ctx) -> str:
    mach, opts = c.man.machining or {}, c.man.options
    facts = []
    machine, mf = _named(mach, "machine", opts.get("machine"))
    if machine:
        desc = f' <span class="note">{esc(mf["description"])}</span>' if mf.get("description") else ""
        facts.append(
            _fact(
                "machine",
                esc(machine) + desc,
                help="the machine profile the feeds, speeds and times were planned for (--machine)",
            )
        )
    library, lf = _named(mach, "library", opts.get("tools"))
    if library:
        desc = f' <span class="note">{esc(lf["description"])}</span>' if lf.get("description") else ""
        facts.append(
            _fact(
                "tool library",
                esc(library) + desc,
                help="the ball-end mills the tools were chosen from (--tools)",
            )
        )
    material = mach.get("material") or lf.get("material") or _library_facts(opts.get("tools")).get("material")
    if material:
        facts.append(
            _fact("material", esc(material), help="the workpiece material the library's cutting data are for")
        )
    facts += _datum_facts(mach)
    facts += _order_facts(c)
    stock = {r.cam.get("depth_of_cut_mm") for r in c.man.regions if r.cam}
    if len(stock) == 1 and is_num(next(iter(stock))):
        facts.append(
            _fact(
                "finishing allowance",
                f"{next(iter(stock)):g} mm",
                help="depth_of_cut_mm: the "
                "stock the finishing pass removes (left by roughing), the same in every region",
            )
        )
    if not facts:
        return ""
    return f'<h2 id="machining">Machining</h2><dl class="facts">{"".join(facts)}</dl>'


def _datum_facts(mach: dict) -> list[str]:
    out = []
    if mach.get("work_offset"):
        out.append(
            _fact(
                "work offset",
                esc(mach["work_offset"]),
                help="the fixture offset the machinist sets to program zero (every program selects it)",
            )
        )
    zero = mach.get("program_zero_mm")
    if isinstance(zero, list) and len(zero) == 3 and all(is_num(x) for x in zero):
        how = f" ({esc(mach['work_zero'])})" if mach.get("work_zero") else ""
        xyz = ", ".join(f"{float(x):g}" for x in zero)
        out.append(
            _fact(
                "program zero",
                f"X {xyz.replace(', ', ' / ', 2)} mm in the cloud's coordinates{how}",
                help="where X0 Y0 Z0 of the programs lies: program coordinates = cloud "
                "coordinates - program zero",
            )
        )
    if is_num(mach.get("safe_z_mm")):
        out.append(
            _fact(
                "safe height",
                f"Z {mach['safe_z_mm']:g} mm (program)",
                key="machining.safe_z_mm",
                value=mach["safe_z_mm"],
                help="every program starts and ends there: above the part's "
                "highest point, the finishing stock and the clearance",
            )
        )
    if is_num(mach.get("tolerance_mm")):
        out.append(
            _fact(
                "tool-path tolerance",
                f"{mach['tolerance_mm']:g} mm",
                key="machining.tolerance_mm",
                value=mach["tolerance_mm"],
                help="how far the programmed path may depart from the exact one",
            )
        )
    return out


def _order_facts(c: Ctx) -> list[str]:
    mach, seg = c.man.machining or {}, get(c.man.comparison, "segmented") or {}
    out = []
    order = mach.get("order") or seg.get("order")
    if isinstance(order, list) and order:
        out.append(
            _fact(
                "program order",
                " → ".join(region_link(c, r) for r in order),
                help="the region programs in the order they are run (tools grouped)",
            )
        )
    total, key = (
        (mach.get("total_time_s"), "machining.total_time_s")
        if is_num(mach.get("total_time_s"))
        else (seg.get("time_s"), "comparison.segmented.time_s")
    )
    if is_num(total):
        out.append(
            _fact(
                "total finishing time",
                esc(minutes_text(total)),
                key=key,
                value=total,
                help="all region programs one after another, with transfers and tool changes",
            )
        )
    changes, key = (
        (mach.get("tool_changes"), "machining.tool_changes")
        if is_num(mach.get("tool_changes"))
        else (seg.get("tool_changes"), "comparison.segmented.tool_changes")
    )
    if is_num(changes):
        out.append(
            _fact(
                "tool changes",
                f"{int(changes)}",
                key=key,
                value=changes,
                help="M6 tool changes in the program order, the first tool's load included",
            )
        )
    return out


# ------------------------------------------------------------------------------------------------
# the data: input, fit, classification
# ------------------------------------------------------------------------------------------------
def input_fit_section(c: Ctx) -> str:
    inp, fit, m = c.man.input, c.man.fit, c.man
    rows = [
        [
            text_cell(inp.get("path"), "input.path"),
            num_cell(inp.get("points"), "input.points"),
            text_cell((inp.get("sha256") or "")[:16]),
        ]
    ]
    cols = [
        Column("file", "the cloud file read"),
        Column("points", "points read (after dropping outliers)"),
        Column("sha256 (first 16 hex)", "the checksum of the file: tells runs on different data apart"),
    ]
    out = "<h2>Input</h2>" + table(cols, rows, caption=False)
    fr = [
        [
            num_cell(fit.get("max_deviation_mm"), "fit.max_deviation_mm", scale=1e3),
            num_cell(fit.get("rms_deviation_mm"), "fit.rms_deviation_mm", scale=1e3),
            num_cell(fit.get("max_between_samples_mm"), "fit.max_between_samples_mm", scale=1e3),
            text_cell(" × ".join(str(x) for x in fit.get("degree") or []), "fit.degree"),
            text_cell(" × ".join(str(x) for x in fit.get("poles") or []), "fit.poles"),
            text_cell(fit.get("layout"), "fit.layout"),
            num_cell(fit.get("outliers"), "fit.outliers"),
            num_cell(m.surface_area_mm2, "surface_area_mm2", digits=7),
        ]
    ]
    cols = [
        Column("max deviation (µm)", "largest |measured z - fitted z| over the points"),
        Column("rms deviation (µm)", "root mean square of measured z - fitted z: should be the noise"),
        Column(
            "max between samples (µm)",
            "largest departure of the fit between the samples from a "
            "local interpolation of them: a fit that oscillates shows here",
        ),
        Column("degree (u × v)", "polynomial degree of the B-spline surface in u and v"),
        Column("poles (u × v)", "control points of the B-spline surface in u and v"),
        Column("layout", "grid (a regular grid of x, y) or scattered"),
        Column("outliers (points)", "points dropped as outliers before the fit"),
        Column(
            "surface area (mm²)", "area of the fitted surface over the part (the regions' areas sum to it)"
        ),
    ]
    return out + "<h2>Fit</h2>" + table(cols, fr)


def classification_section(c: Ctx) -> str:
    cls = c.man.classification
    frac = cls.get("fractions") if isinstance(cls.get("fractions"), dict) else {}
    rows = []
    for k in KINDS:
        mine = [r for r in c.man.regions if r.kind == k]
        rows.append(
            [
                html_cell(f"{_swatch(c.d.colours[k])}{esc(k)}"),
                num_cell(frac.get(k), f"classification.fractions.{k}", pct=True),
                num_cell(len(mine)),
                num_cell(sum(r.area_mm2 for r in mine), digits=6),
            ]
        )
    note = ""
    if is_num(cls.get("planar_curvature_per_mm")):
        k = cls["planar_curvature_per_mm"]
        note = (
            f'<p class="note">Planar below |k| = {k:.3g} /mm (radii above {1 / k:.0f} mm; reported as '
            f"convex). {esc(cls.get('rule', ''))}</p>"
        )
    cols = [
        Column("kind", "convex (incl. planar), concave or saddle, from the signs of K and H (upward normal)"),
        Column("points (share)", "share of the input points of this kind"),
        Column("regions", "regions of this kind"),
        Column("region area (mm²)", "surface area of the regions of this kind"),
    ]
    return "<h2>Classification</h2>" + table(cols, rows) + note


# ------------------------------------------------------------------------------------------------
# regions and their finishing
# ------------------------------------------------------------------------------------------------
#: A column of a per-region table: (column, shown when, cell(ctx, index, region)).
Spec = tuple[Column, Callable[[Ctx], bool], Callable[[Ctx, int, RegionRecord], str]]


def always(_c: Ctx) -> bool:
    return True


def any_extra(key: str):
    return lambda c: any(key in r.extra for r in c.man.regions)


def any_cam(key: str):
    return lambda c: any(key in (r.cam or {}) for r in c.man.regions)


def cam_num(key: str, **kw):
    return lambda c, i, r: num_cell((r.cam or {}).get(key), f"regions.{i}.cam.{key}", **kw)


def _kind_cell(c: Ctx, i: int, r: RegionRecord) -> str:
    sw = _swatch(c.d.colours.get(r.kind, (0.7, 0.7, 0.7)))
    return f'<td data-key="regions.{i}.kind">{sw}{esc(r.kind)}</td>'


def _purity_cell(c: Ctx, i: int, r: RegionRecord) -> str:
    low = r.purity < PURITY_FLAG
    why = (
        (
            f"below {PURITY_FLAG:g}: under {PURITY_FLAG:.0%} of the region's points are {r.kind}; its tool "
            "and step-over were chosen for its kind and fit only part of it"
        )
        if low
        else None
    )
    return num_cell(r.purity, f"regions.{i}.purity", pct=True, flag=low, title=why)


def _radius_cell(c: Ctx, i: int, r: RegionRecord) -> str:
    rmin, key = r.min_radius_of_curvature_mm, f"regions.{i}.min_radius_of_curvature_mm"
    if no_concave_radius(rmin, c.planar_radius_mm):
        flat = "" if rmin is None else f" ({rmin:.0f} mm is above the planar radius)"
        return none_cell(rmin, key, title="none: the region curves nowhere concavely" + flat)
    return num_cell(rmin, key)


REGION_COLUMNS: list[Spec] = [
    (
        Column("region", "the region's id: its STEP product, face, G-code and DXF carry it"),
        always,
        lambda c, i, r: text_cell(r.id, f"regions.{i}.id"),
    ),
    (
        Column("kind", "the kind the region was made for: convex (incl. planar), concave or saddle"),
        always,
        _kind_cell,
    ),
    (
        Column("area (mm²)", "surface area of the region's face"),
        always,
        lambda c, i, r: num_cell(r.area_mm2, f"regions.{i}.area_mm2", digits=6),
    ),
    (
        Column("plan area (mm²)", "area of the region's xy outline (its DXF boundary), holes subtracted"),
        any_extra("area_xy_mm2"),
        lambda c, i, r: num_cell(r.extra.get("area_xy_mm2"), f"regions.{i}.area_xy_mm2", digits=6),
    ),
    (
        Column("points", "input points in the region"),
        always,
        lambda c, i, r: num_cell(r.points, f"regions.{i}.points"),
    ),
    (
        Column(
            "purity",
            f"share of the region's points whose own kind is the region's; flagged ⚠ below {PURITY_FLAG:g}",
        ),
        always,
        _purity_cell,
    ),
    (
        Column(
            "min concave radius (mm)",
            "smallest radius of concave (tool-side) curvature in the region: a "
            "ball with a larger radius gouges there; — where it curves nowhere concavely",
        ),
        always,
        _radius_cell,
    ),
]


def table_rows(c: Ctx, specs: list[Spec]) -> tuple[list[Column], list[list[str]]]:
    used = [s for s in specs if s[1](c)]
    rows = [[s[2](c, i, r) for s in used] for i, r in enumerate(c.man.regions)]
    return [s[0] for s in used], rows


def regions_section(c: Ctx) -> str:
    cols, rows = table_rows(c, REGION_COLUMNS)
    low = sum(r.purity < PURITY_FLAG for r in c.man.regions)
    note = (
        f'<p class="note">⚠ {low} region{"s" if low != 1 else ""} below {PURITY_FLAG:g} purity.</p>'
        if low
        else ""
    )
    ids = [anchor(r.id) for r in c.man.regions]
    return "<h2>Regions</h2>" + table(cols, rows, cls="regions", row_ids=ids) + note


# ------------------------------------------------------------------------------------------------
# plots, run time
# ------------------------------------------------------------------------------------------------
def figure(fname: str, title: str, caption: str) -> str:
    t = esc(title)
    return (
        f'<figure><a href="plots/{esc(fname)}"><img src="plots/{esc(fname)}" alt="{t}"></a>'
        f"<figcaption><b>{t}.</b> {esc(caption)}</figcaption></figure>"
    )


def plots_section(c: Ctx) -> str:
    figs = [figure(*p) for p in c.plots if p[0] != "residual.png"]
    return '<h2>Plots</h2><div class="plots">' + "".join(figs) + "</div>" if figs else ""


#: What each ``timings_s`` key measured (a key not listed here is shown by its name).
STAGES = {
    "read": "reading the cloud file",
    "fit": "fitting the B-spline surface (smoothing chosen by cross-validation)",
    "curvature": "curvature (K, H, k1, k2) at every point and the kinds",
    "segment": "clustering, Voronoi partition, region areas",
    "faces": "trimming the region faces (OpenCascade)",
    "cam": "CAM plan: tools, feeds, step-overs, tool paths and baselines",
    "cam_in_parallel": "CAM plan, run beside the face trimming: overlaps the other stages, not added to them",
    "verify": "simulating the written G-code (z-map)",
    "write": "writing the output folder",
}


def runtime_section(c: Ctx) -> str:
    t = {k: v for k, v in c.man.timings_s.items() if is_num(v)}
    if not t:
        return ""
    rows = [
        [text_cell(k.replace("_", " ")), text_cell(STAGES.get(k, "")), time_cell(v, f"timings_s.{k}")]
        for k, v in t.items()
    ]
    cols = [
        Column("stage", "a stage of the run, in the order it ran"),
        Column("what it does", "what the stage computes"),
        Column(
            "time",
            "wall-clock time of the stage on this machine (minutes, seconds under a minute); "
            "the report and the files were written after these",
        ),
    ]
    return "<h2>Run time</h2>" + table(cols, rows, caption=False)


def footer(c: Ctx) -> str:
    gen = esc(c.man.generator or "freeseg_cad")
    return (
        f'<p class="note">Written by {gen}. Plots are in plots/; the numbers are those of manifest.json '
        "(every number cell carries its exact value in data-value; times are shown in minutes, or in "
        "seconds under a minute, while the manifest keeps seconds).</p>"
    )


_BASELINE_NAMES = {
    "single_raster": "the single raster",
    "constant_scallop": "constant scallop",
    "big_tool_plus_rest": "big tool + rest",
}


def baseline_title(name: str) -> str:
    return _BASELINE_NAMES.get(name, name.replace("_", " "))
