"""The machining sections of ``report.html``: finishing per region, the comparison with the
baselines, the simulated verification (no OCP).

See :mod:`freeseg_cad.report_sections` for the context every section takes and the page's order.
"""

from __future__ import annotations

from .manifest import RegionRecord
from .report_html import (
    DASH,
    Column,
    esc,
    html_cell,
    is_num,
    link,
    minutes_text,
    num_cell,
    table,
    text_cell,
    time_cell,
)
from .report_sections import (
    Ctx,
    Spec,
    always,
    anchor,
    any_cam,
    baseline_title,
    cam_num,
    figure,
    get,
    table_rows,
)

__all__ = ["finishing_section", "comparison_section", "verification_section", "program_order"]


def program_order(c: Ctx) -> list[str]:
    """The region programs in the order they run (:meth:`Manifest.region_order`), [] when unknown."""
    return c.man.region_order()


def _order_cell(c: Ctx, i: int, r: RegionRecord) -> str:
    order = program_order(c)
    return num_cell(order.index(r.id) + 1 if r.id in order else None)


def _rest_cell(c: Ctx, i: int, r: RegionRecord) -> str:
    cam = r.cam or {}
    area = cam.get("rest_area_mm2")
    if not is_num(area):
        return num_cell(None, "", none=DASH, title="no rest-area figure in the manifest")
    if area <= 0:
        return num_cell(area, f"regions.{i}.cam.rest_area_mm2", title="the region's ball reaches everywhere")
    h, rb = cam.get("rest_max_height_mm"), cam.get("rest_ball_radius_mm")
    why = (
        f"the ball cannot reach {area:.3g} mm² of the region and leaves up to {h:.3g} mm there"
        if is_num(h)
        else f"the ball cannot reach {area:.3g} mm² of the region"
    )
    why += f"; a ball of radius {rb:g} mm reaches it" if is_num(rb) else "; no ball of the library reaches it"
    return num_cell(area, f"regions.{i}.cam.rest_area_mm2", flag=True, title=why)


def _verified_cell(c: Ctx, i: int, r: RegionRecord) -> str:
    v = get(c.man.verification, "regions", r.id)
    if not isinstance(v, dict) or not isinstance(v.get("passed"), bool):
        return text_cell("")
    fails = "; ".join(f for f in v.get("failures") or [] if isinstance(f, str))
    inner = link(
        "#verification-" + r.id, "pass" if v["passed"] else "FAIL", title=fails or "meets every target"
    )
    return html_cell(inner, cls=None if v["passed"] else "flag")


def _files_cell(c: Ctx, i: int, r: RegionRecord) -> str:
    links = [
        link(rel, text, title=what)
        for rel, text, what in (
            (r.step, "STEP", "the region's face with its CAM attributes"),
            (r.gcode, "G-code", "the region's finishing program"),
            (
                r.extra.get("boundary_dxf"),
                "DXF",
                "the region's xy boundary (containment) as closed polylines",
            ),
        )
        if isinstance(rel, str) and c.exists(rel)
    ]
    return html_cell(" · ".join(links))


def _has_verification(c: Ctx) -> bool:
    return isinstance(get(c.man.verification, "regions"), dict)


def _has_toolpaths(c: Ctx) -> bool:
    return any(r.toolpath for r in c.man.regions)


FINISHING_COLUMNS: list[Spec] = [
    (
        Column("region", "the region's id (its row in the regions table)"),
        always,
        lambda c, i, r: html_cell(link(f"#{anchor(r.id)}", r.id)),
    ),
    (
        Column("order", "the program's place in the order they are run"),
        lambda c: bool(program_order(c)),
        _order_cell,
    ),
    (
        Column("T", "tool number in the machine's magazine (T… M6, G43 H…)"),
        any_cam("tool_number"),
        cam_num("tool_number"),
    ),
    (
        Column("tool", "the tool library's id of the ball-end mill"),
        always,
        lambda c, i, r: text_cell(
            (r.cam or {}).get("tool_id") or (r.cam or {}).get("tool_type"), f"regions.{i}.cam.tool_id"
        ),
    ),
    (
        Column(
            "tool ⌀ (mm)",
            "ball diameter; its radius stays under the region's min concave radius (gouge-free)",
        ),
        always,
        cam_num("tool_diameter_mm"),
    ),
    (
        Column(
            "spindle (rpm)", "spindle speed from the library's cutting speed at the ball's effective diameter"
        ),
        always,
        cam_num("spindle_rpm", digits=6),
    ),
    (
        Column("feed (mm/min)", "cutting feed: flutes × feed per tooth × spindle speed"),
        always,
        cam_num("feed_mm_min", digits=6),
    ),
    (
        Column("plunge feed (mm/min)", "feed of the descent into the material"),
        any_cam("plunge_feed_mm_min"),
        cam_num("plunge_feed_mm_min", digits=6),
    ),
    (
        Column("step-over (mm)", "distance between neighbouring passes, set by the scallop height"),
        always,
        cam_num("stepover_mm"),
    ),
    (
        Column("scallop (mm)", "target height of the cusps the ball leaves between passes"),
        always,
        cam_num("scallop_height_mm"),
    ),
    (
        Column(
            "stock removed (mm)",
            "depth_of_cut_mm: the finishing allowance the pass removes (left by roughing)",
        ),
        always,
        cam_num("depth_of_cut_mm"),
    ),
    (
        Column("stock to leave (mm)", "material that stays after the pass (0: finished to size)"),
        any_cam("stock_to_leave_mm"),
        cam_num("stock_to_leave_mm"),
    ),
    (
        Column("tolerance (mm)", "how far the programmed path may depart from the exact one"),
        any_cam("tolerance_mm"),
        cam_num("tolerance_mm"),
    ),
    (
        Column(
            "flute length ≥ (mm)",
            "the least flute length (cutting length) the region needs: its z span and wall steepness",
        ),
        any_cam("min_flute_length_mm"),
        cam_num("min_flute_length_mm"),
    ),
    (
        Column(
            "rest area (mm²)",
            "area the region's ball cannot reach (material left there, see the tooltip); "
            "— where it reaches everywhere",
        ),
        any_cam("rest_area_mm2"),
        _rest_cell,
    ),
    (
        Column("path length (mm)", "the program's tool path: cutting, links, plunges and rapids"),
        _has_toolpaths,
        lambda c, i, r: num_cell(
            (r.toolpath or {}).get("length_mm"), f"regions.{i}.toolpath.length_mm", digits=6
        ),
    ),
    (
        Column(
            "time", "the program's machining time (minutes, seconds under a minute), without tool changes"
        ),
        _has_toolpaths,
        lambda c, i, r: time_cell((r.toolpath or {}).get("time_s"), f"regions.{i}.toolpath.time_s"),
    ),
    (
        Column(
            "simulated",
            "the verification of the written program: pass or FAIL against the targets (tooltip: what fails)",
        ),
        _has_verification,
        _verified_cell,
    ),
    (
        Column("files", "the region's STEP face, its G-code and its DXF boundary (links)"),
        always,
        _files_cell,
    ),
]


def finishing_section(c: Ctx) -> str:
    if not any(r.cam for r in c.man.regions):
        return ""
    cols, rows = table_rows(c, FINISHING_COLUMNS)
    ids = [f"cam-{r.id}" for r in c.man.regions]
    return "<h2>Finishing per region</h2>" + table(cols, rows, cls="regions", row_ids=ids)


# ------------------------------------------------------------------------------------------------
# the comparison
# ------------------------------------------------------------------------------------------------
COMPARISON_COLUMNS = [
    Column("finishing", "how the whole part is finished"),
    Column("tool", "the ball-end mills: the main tool, and the rest-finishing tool where there is one"),
    Column("path length (mm)", "tool path of all its programs"),
    Column(
        "time",
        "machining time of all its programs with transfers and tool changes (minutes, seconds "
        "under a minute)",
    ),
    Column("tool changes", "M6 tool changes, the first tool's load included"),
    Column(
        "segmented saves",
        "time saved by the segmented programs against this way: 1 - segmented / this; "
        "negative where segmenting takes longer",
    ),
]


def _saving_cell(red, key: str) -> str:
    if not is_num(red):
        return text_cell("")
    cell = num_cell(
        red, key, pct=True, flag=red < 0, title="segmenting takes longer than this" if red < 0 else None
    )
    return cell


def _baselinetable_rows(c: Ctx, comp: dict) -> list[list[str]]:
    vs = comp.get("time_reduction_vs") if isinstance(comp.get("time_reduction_vs"), dict) else {}
    rows = []
    for i, b in enumerate(x for x in comp.get("baselines") or [] if isinstance(x, dict)):
        k = f"comparison.baselines.{i}"
        w = comp.get("whole") if isinstance(comp.get("whole"), dict) else {}
        if b.get("name") == "single_raster" and all(
            w.get(q) == b.get(q) for q in ("length_mm", "time_s", "tool_changes")
        ):
            k = "comparison.whole"  # the same figures under the key other tools read
        tool = " + ".join(str(t) for t in (b.get("tool"), b.get("rest_tool")) if t)
        rows.append(
            [
                html_cell(
                    f"<b>{esc(baseline_title(str(b.get('name'))))}</b>"
                    + (
                        f'<br><span class="note">{esc(b["description"])}</span>'
                        if b.get("description")
                        else ""
                    )
                ),
                text_cell(tool, f"{k}.tool"),
                num_cell(b.get("length_mm"), f"{k}.length_mm", digits=6),
                time_cell(b.get("time_s"), f"{k}.time_s"),
                num_cell(b.get("tool_changes"), f"{k}.tool_changes"),
                _saving_cell(vs.get(b.get("name")), f"comparison.time_reduction_vs.{b.get('name')}"),
            ]
        )
    return rows


def _wholetable_rows(comp: dict) -> list[list[str]]:
    w = comp.get("whole") or {}
    dia = w.get("tool_diameter_mm")
    tool = w.get("tool_id") or (f"⌀{dia:g} mm" if is_num(dia) else "")
    return [
        [
            html_cell(
                '<b>the single raster</b><br><span class="note">the whole surface with one tool '
                "and one step-over (the paper's comparison)</span>"
            ),
            text_cell(tool),
            num_cell(w.get("length_mm"), "comparison.whole.length_mm", digits=6),
            time_cell(w.get("time_s"), "comparison.whole.time_s"),
            num_cell(w.get("tool_changes"), "comparison.whole.tool_changes"),
            _saving_cell(comp.get("time_reduction"), "comparison.time_reduction"),
        ]
    ]


def _verdicts(c: Ctx, comp: dict) -> str:
    """One plain sentence per baseline that segmenting does not beat, or one that it beats them all."""
    seg_t = get(comp, "segmented", "time_s")
    vs = comp.get("time_reduction_vs") if isinstance(comp.get("time_reduction_vs"), dict) else {}
    if not vs and is_num(comp.get("time_reduction")):
        vs = {"single_raster": comp["time_reduction"]}
    times = {b.get("name"): b.get("time_s") for b in comp.get("baselines") or [] if isinstance(b, dict)}
    times.setdefault("single_raster", get(comp, "whole", "time_s"))
    lose = [(n, r) for n, r in vs.items() if is_num(r) and r < 0]
    out = []
    for n, r in lose:
        out.append(
            f"<b>Segmenting does not win against {esc(baseline_title(n))}</b>: the region programs take "
            f"{esc(minutes_text(seg_t))}, {esc(baseline_title(n))} {esc(minutes_text(times.get(n)))} "
            f"({-r:.1%} less). Finishing this part that way is faster."
        )
    wins = [(n, r) for n, r in vs.items() if is_num(r) and r >= 0]
    if wins and not lose:
        n, r = min(wins, key=lambda x: x[1])
        name = esc(baseline_title(n))
        if len(wins) > 1:
            out.append(
                f"Segmenting is faster than every baseline; the least saving is {r:.1%}, against {name}."
            )
        else:
            out.append(f"Segmenting is faster than {name} by {r:.1%}.")
    if comp.get("note"):
        out.append(esc(comp["note"]))
    return "".join(f"<p>{s}</p>" for s in out)


def comparison_section(c: Ctx) -> str:
    comp = c.man.comparison
    head = '<h2 id="comparison">Segmented vs the whole surface</h2>'
    if not comp or not isinstance(comp.get("segmented"), dict):
        return head + '<p class="note">No tool paths were computed (--no-toolpaths): no comparison.</p>'
    s = comp["segmented"]
    rows = _baselinetable_rows(c, comp) if comp.get("baselines") else _wholetable_rows(comp)
    tools = sorted({str((r.cam or {}).get("tool_id")) for r in c.man.regions if r.cam})
    rows.append(
        [
            html_cell(
                f'<b>segmented</b><br><span class="note">{len(c.man.regions)} regions, each '
                "with its own tool, in the program order</span>"
            ),
            text_cell(", ".join(tools)),
            num_cell(s.get("length_mm"), "comparison.segmented.length_mm", digits=6),
            time_cell(s.get("time_s"), "comparison.segmented.time_s"),
            num_cell(s.get("tool_changes"), "comparison.segmented.tool_changes"),
            text_cell(""),
        ]
    )
    path = _path_note(comp) if is_num(comp.get("path_reduction")) else ""
    return head + table(COMPARISON_COLUMNS, rows) + _verdicts(c, comp) + path


def _path_note(comp: dict) -> str:
    red = comp["path_reduction"]
    word = "shorter" if red >= 0 else "longer"
    return (
        f'<p class="note">Tool path of the segmented programs against the single raster: '
        f'<span data-key="comparison.path_reduction" data-value="{red!r}" data-scale="100.0">'
        f"{abs(red) * 100:.1f}</span> % {word}.</p>"
    )


# ------------------------------------------------------------------------------------------------
# the verification
# ------------------------------------------------------------------------------------------------
VERIFY_COLUMNS = [
    Column(
        "programs",
        "which programs were simulated: one region's area after all region programs, all of "
        "them over the whole part, or whole.nc alone",
    ),
    Column("target scallop (mm)", "the scallop height the region was planned for"),
    Column(
        "max gouge (µm)", "deepest point of the simulated surface below the fitted surface (target ≤ 2 µm)"
    ),
    Column(
        "scallop p99 (mm)",
        "99th percentile of the material left above the fitted surface (target ≤ 1.1 × the scallop)",
    ),
    Column("scallop max (mm)", "the most material left anywhere above the fitted surface"),
    Column("uncut (mm²)", "area left more than 2 × its target scallop above the surface"),
    Column(
        "least rapid clearance (mm)",
        "lowest height of a rapid move's ball above the material (a region: "
        "its program's rapids); flagged where a rapid passes through it",
    ),
    Column("verdict", "pass: every target met; FAIL: the tooltip and the list below say what fails"),
]


def _verify_row(
    v: dict, key: str, label: str, *, rid: str | None = None, rapid: tuple = (None, "")
) -> list[str]:
    """One row of the verification table; ``rapid`` is (the least rapid clearance, its key) when it is
    not in ``v`` itself (a region's: that of its program)."""
    ok = v.get("passed")
    fails = "; ".join(f for f in v.get("failures") or [] if isinstance(f, str))
    name = f"<b>{esc(label)}</b>" if rid is None else esc(label)

    def k(name: str) -> str:  # the manifest key of a figure the object has
        return f"{key}.{name}" if name in v else ""

    clr, clr_key = (
        (v["min_rapid_clearance_mm"], k("min_rapid_clearance_mm")) if "min_rapid_clearance_mm" in v else rapid
    )
    verdict = "pass" if ok is True else "FAIL" if ok is False else ""
    return [
        html_cell(name),
        num_cell(v.get("target_scallop_mm"), k("target_scallop_mm")),
        num_cell(v.get("max_gouge_mm"), k("max_gouge_mm"), scale=1e3, digits=4),
        num_cell(v.get("scallop_p99_mm"), k("scallop_p99_mm")),
        num_cell(v.get("scallop_max_mm"), k("scallop_max_mm")),
        num_cell(v.get("uncut_area_mm2"), k("uncut_area_mm2")),
        num_cell(clr, clr_key, flag=is_num(clr) and clr < 0),
        html_cell(esc(verdict), cls="flag" if ok is False else None, title=fails or None),
    ]


def _region_rapid(v: dict, rv: dict) -> tuple:
    """The least rapid clearance of a region's program (``verification.programs[program]``)."""
    prog = rv.get("program")
    p = get(v, "programs", prog) if isinstance(prog, str) else None
    if isinstance(p, dict) and "min_rapid_clearance_mm" in p:
        return p["min_rapid_clearance_mm"], f"verification.programs.{prog}.min_rapid_clearance_mm"
    return None, ""


def verification_section(c: Ctx) -> str:
    v = c.man.verification
    if not v:
        return ""
    regions = v.get("regions") if isinstance(v.get("regions"), dict) else {}
    rows, ids = [], []
    for rid, rv in regions.items():
        if isinstance(rv, dict):
            rows.append(
                _verify_row(
                    rv, f"verification.regions.{rid}", str(rid), rid=str(rid), rapid=_region_rapid(v, rv)
                )
            )
            ids.append(f"verification-{rid}")
    rows.append(_verify_row(v, "verification", "all region programs"))
    ids.append("")
    if isinstance(v.get("whole"), dict):
        rows.append(_verify_row(v["whole"], "verification.whole", "whole.nc alone"))
        ids.append("")
    fails = [f for f in v.get("failures") or [] if isinstance(f, str)]
    out = '<h2 id="verification">Simulated finish</h2>' + table(VERIFY_COLUMNS, rows, row_ids=ids)
    if fails:
        items = "".join(f"<li>{esc(f)}</li>" for f in fails)
        opened = " open" if len(fails) <= 6 else ""  # a long list stays folded
        summary = f"<summary>What fails ({len(fails)})</summary>"
        out += f'<details class="cols"{opened}>{summary}<ul>{items}</ul></details>'
    return out + _residual_pair(c)


def _residual_pair(c: Ctx) -> str:
    """The residual-material map beside the region map (``plots/residual.png`` when drawn)."""
    plots = {p[0]: p for p in c.plots}
    if "residual.png" not in plots:
        return (
            '<p class="note">No residual-material map in plots/ (drawn by the verification; '
            '<span class="code">freeseg verify OUTDIR --png</span> writes one).</p>'
        )
    figs = [figure(*plots[f]) for f in ("regions.png", "residual.png") if f in plots]
    return '<div class="plots">' + "".join(figs) + "</div>"
