"""report.html and plots/: written by the export, rebuilt from OUTDIR alone, numbers from the manifest,
links that resolve, explained columns, one time unit, warnings, verification and baselines."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from report_outdir import exported_run, page

import freeseg_cad as fs
from freeseg_cad.errors import InputError
from freeseg_cad.report import PLOT_FILES, read_points_table, rebuild_report, write_report
from freeseg_cad.report_html import minutes_text

PIL = pytest.importorskip("PIL.Image")
DRAWN = tuple(f for f in PLOT_FILES if f != "residual.png")  # without a verification hook


@pytest.fixture(scope="module")
def run():
    """A real run with tool paths, exported (the exporter calls write_report(tmp, manifest, res))."""
    return exported_run()


def _lookup(manifest, key):
    cur = manifest
    for part in key.split("."):
        cur = cur[int(part)] if isinstance(cur, list) else cur[part]
    return cur


def _check_png(path: Path):
    with PIL.open(path) as im:
        im.verify()
    with PIL.open(path) as im:
        assert im.format == "PNG"
        w, h = im.size
        assert 400 <= w <= 1600 and 300 <= h <= 1400, (path.name, im.size)
        a = np.asarray(im.convert("RGB"), float)
    assert a.std() > 20  # not blank
    assert len(np.unique(a.reshape(-1, 3), axis=0)) >= 8  # more than a few flat colours


def _variant(run, tmp_path: Path, edit, name="v") -> tuple[Path, dict]:
    """A copy of the run's OUTDIR whose manifest ``edit(m)`` changed, its report rebuilt."""
    out, _, m = run
    copy = tmp_path / name
    shutil.copytree(out, copy)
    m = json.loads(json.dumps(m))
    edit(m)
    (copy / "manifest.json").write_text(json.dumps(m))
    rebuild_report(copy)
    return copy, m


def _shown_seconds(text: str) -> tuple[float, float]:
    """(seconds, half a unit of the last digit shown, in seconds) of a "3.63 s" / "10.6 min" cell."""
    num, unit = text.split()
    f = {"s": 1.0, "min": 60.0}[unit]
    decimals = len(num.split(".")[1]) if "." in num else 0
    half = 0.5 * 10.0**-decimals
    if (
        "." not in num and len(num.lstrip("-")) < 3
    ):  # "38 min": three significant digits, trailing zero dropped
        half = 0.5 * 10.0 ** (len(num.lstrip("-")) - 3)
    return float(num) * f, half * f


def _check_cells(p, m) -> set:
    """Every cell's data-value is the manifest's value, and its text that value as displayed."""
    checked = set()
    for cell in p.cells:
        if not cell["key"] or cell["value"] is None:
            continue
        want = _lookup(m, cell["key"])
        if cell["value"] == "":
            assert want is None, cell
            checked.add(cell["key"])
            continue
        assert float(cell["value"]) == want, cell  # the exact manifest value (repr round-trips)
        text = cell["text"].replace("⚠", "").replace("%", "").strip()
        if cell["attrs"].get("data-none"):
            assert text == "—", cell
        elif cell["attrs"].get("data-unit") == "s":
            got, tol = _shown_seconds(text)
            assert abs(got - want) <= tol * (1 + 1e-9), cell
        elif re.fullmatch(r"-?[\d.]+(e[-+]?\d+)?", text):
            scale = float(cell["attrs"].get("data-scale") or 1.0)
            if "e" in text:  # scientific notation: 4 significant digits
                tol = abs(want * scale) * 5e-4
            else:  # half a unit of the last digit shown
                tol = 0.5 * 10.0 ** -(len(text.split(".")[1]) if "." in text else 0)
            assert abs(float(text) - want * scale) <= tol * (1 + 1e-9), cell
        checked.add(cell["key"])
    return checked


def test_export_writes_report_and_plots(run):
    out, _, m = run
    p = page(out / "report.html")
    assert m["comparison"] is not None
    assert sorted(q.name for q in (out / "plots").iterdir()) == sorted(DRAWN)
    assert sorted(set(p.images)) == sorted(f"plots/{n}" for n in DRAWN)
    for src in set(p.images):
        _check_png(out / src)


def test_tables_hold_the_manifest_numbers(run):
    out, _, m = run
    p = page(out / "report.html")
    checked = _check_cells(p, m)
    for i in range(len(m["regions"])):
        for k in (
            "area_mm2",
            "points",
            "purity",
            "min_radius_of_curvature_mm",
            "cam.tool_diameter_mm",
            "cam.spindle_rpm",
            "cam.feed_mm_min",
            "cam.stepover_mm",
            "cam.scallop_height_mm",
            "toolpath.length_mm",
            "toolpath.time_s",
        ):
            assert f"regions.{i}.{k}" in checked, k
    for k in (
        "comparison.whole.length_mm",
        "comparison.whole.time_s",
        "comparison.segmented.length_mm",
        "comparison.segmented.time_s",
        "comparison.path_reduction",
        "fit.max_deviation_mm",
        "fit.rms_deviation_mm",
        "surface_area_mm2",
        "input.points",
        "classification.fractions.convex",
        "classification.fractions.saddle",
        "timings_s.fit",
    ):
        assert k in checked, k
    # the saving against the single raster: in the baselines table when there is one
    assert {"comparison.time_reduction", "comparison.time_reduction_vs.single_raster"} & checked
    ids = [c["text"] for c in p.cells if c["key"].endswith(".id")]
    assert ids == [r["id"] for r in m["regions"]]
    heads = " ".join(h for h, _ in p.headers)
    for unit in (
        "area (mm²)",
        "tool ⌀ (mm)",
        "spindle (rpm)",
        "feed (mm/min)",
        "step-over (mm)",
        "time",
        "path length (mm)",
        "rms deviation (µm)",
    ):
        assert unit in heads, unit


def test_every_column_is_explained_and_times_are_minutes(run):
    out, _, _ = run
    p = page(out / "report.html")
    assert p.headers
    for text, title in p.headers:
        assert title and len(title) > 10, text  # the tooltip says what the column means
        assert "(s)" not in text, text  # one time unit: no seconds columns
    times = [c for c in p.cells if c["attrs"].get("data-unit") == "s"]
    assert times and all(re.fullmatch(r"-?[\d.]+ (s|min)", c["text"]) for c in times)
    for c in times:  # seconds only under a minute, minutes from a minute on
        assert c["text"].endswith(" s") == (float(c["value"]) < 60.0), c


def test_run_time_names_the_stages(run, tmp_path):
    copy, m = _variant(run, tmp_path, lambda m: m["timings_s"].update(cam_in_parallel=12.5, faces=3.0))
    html = (copy / "report.html").read_text()
    sec = re.sub(r"<[^>]*>", " ", html[html.index("<h2>Run time</h2>") :])  # what the reader sees
    assert "cam_in_parallel" not in sec and "cam in parallel" in sec
    assert "run beside the face trimming" in sec and "trimming the region faces" in sec
    assert {"timings_s.cam_in_parallel", "timings_s.read"} <= _check_cells(page(copy / "report.html"), m)


def test_minutes_text():
    assert [
        minutes_text(x) for x in (0.518, 3.626, 59.94, 60.0, 634.1, 2278.95, 90000.0, None, math.nan)
    ] == ["0.518 s", "3.63 s", "59.9 s", "1 min", "10.6 min", "38 min", "1500 min", "–", "–"]


def test_every_link_resolves(run, tmp_path):
    """Every link of the page is relative and names a file of OUTDIR (or an id of the page); the page
    links each region's STEP and G-code, the assembly and the sheet, and nothing that is missing."""
    out, _, m = run

    def check(folder: Path):
        p = page(folder / "report.html")
        for href in p.links:
            assert href and not href.startswith(("/", "http:", "https:", "file:")), href
            if href.startswith("#"):
                assert href[1:] in p.ids, href
            else:
                assert (folder / href).is_file(), href
        return set(p.links)

    links = check(out)
    for r in m["regions"]:
        assert {r["step"], r["gcode"], f"#region-{r['id']}"} <= links
    assert {"assembly.step", "setup_sheet.csv", "manifest.json", "points.csv", "toolpaths/whole.nc"} <= links
    copy = tmp_path / "fewer"
    shutil.copytree(out, copy)
    (copy / "assembly.step").unlink()
    gone = m["regions"][0]["gcode"]
    (copy / gone).unlink()
    rebuild_report(copy)
    links = check(copy)
    assert "assembly.step" not in links and gone not in links


def test_no_concave_radius_is_a_dash(run, tmp_path):
    """Null, or above the planar radius (1 / planar curvature): "—"; a real radius: its value."""
    _, _, m0 = run
    planar = 1.0 / m0["classification"]["planar_curvature_per_mm"]

    def edit(m):
        m["regions"][0]["min_radius_of_curvature_mm"] = None
        m["regions"][1]["min_radius_of_curvature_mm"] = 5.3 * planar  # "3716 mm" on a convex region
        m["regions"][2]["min_radius_of_curvature_mm"] = 0.9 * planar

    copy, m = _variant(run, tmp_path, edit)
    p = page(copy / "report.html")
    _check_cells(p, m)
    cell = {c["key"]: c for c in p.cells}
    shown = [cell[f"regions.{i}.min_radius_of_curvature_mm"]["text"].strip() for i in range(3)]
    assert shown[:2] == ["—", "—"] and shown[2] == f"{0.9 * planar:.4g}"
    assert "none" in cell["regions.1.min_radius_of_curvature_mm"]["attrs"]["title"]


def test_low_purity_is_flagged(run, tmp_path):
    def edit(m):
        m["regions"][0]["purity"] = 0.59
        m["regions"][1]["purity"] = 0.81

    copy, m = _variant(run, tmp_path, edit)
    p = page(copy / "report.html")
    cell = {c["key"]: c for c in p.cells}
    low, ok = cell["regions.0.purity"], cell["regions.1.purity"]
    assert "flag" in low["attrs"]["class"] and "⚠" in low["text"] and "0.8" in low["attrs"]["title"]
    assert "flag" not in ok["attrs"]["class"] and "⚠" not in ok["text"]
    _check_cells(p, m)


def test_warnings_box_links_regions(run, tmp_path):
    _, _, m0 = run
    rid = m0["regions"][1]["id"]

    def edit(m):
        m["warnings"] = [
            {"code": "low_purity", "message": "Region mixes kinds: check it.", "region": rid},
            {"code": "fit_above_noise", "message": "The fit is 3x the noise.", "region": None},
        ]

    copy, _ = _variant(run, tmp_path, edit)
    html = (copy / "report.html").read_text()
    p = page(copy / "report.html")
    box = html[html.index('id="warnings"') :]
    box = box[: box.index("</div>")]
    assert box.count("<li>") == 2 and "Region mixes kinds" in box and "(fit_above_noise)" in box
    assert f'href="#region-{rid}"' in box and f"region-{rid}" in p.ids
    assert html.index('id="warnings"') < html.index("<h2")  # at the top
    plain, _ = _variant(run, tmp_path, lambda m: m.update(warnings=[]), "plain")
    assert 'id="warnings"' not in (plain / "report.html").read_text()

    def many(m):  # one code in every region (a failed simulation): one entry that opens onto all of them
        m["warnings"] = [
            {"code": "verify_failed", "message": f"fails in {r['id']}", "region": r["id"]}
            for r in m["regions"]
        ] + [{"code": "fit_above_noise", "message": "x", "region": None}]

    folded, m = _variant(run, tmp_path, many, "many")
    html = (folded / "report.html").read_text()
    box = html[html.index('id="warnings"') :]
    box = box[: box.index("</div>")]
    n = len(m["regions"])
    assert f"<summary>{n} × " in box and box.count("<li>") == n + 2  # the group, its n warnings, the other
    assert all(f"fails in {r['id']}" in box and f'href="#region-{r["id"]}"' in box for r in m["regions"])


def _verification(m, *, fail: str | None) -> dict:
    """A ``verification`` object as freeseg_cad.verify writes it (its to_json keys)."""
    fig = {
        "max_gouge_mm": 0.0012,
        "scallop_p99_mm": 0.047,
        "scallop_max_mm": 0.06,
        "uncut_area_mm2": 0.0,
        "uncut_fraction": 0.0,
        "area_xy_mm2": 400.0,
    }
    regions = {
        r["id"]: {
            "target_scallop_mm": 0.05,
            **fig,
            "passed": True,
            "failures": [],
            "program": r["gcode"],
            "alone": dict(fig),
        }
        for r in m["regions"]
    }
    if fail:
        regions[fail].update(
            passed=False, failures=[f"{fail}: scallop p99 0.080 mm > 1.1 x 0.05 mm"], scallop_p99_mm=0.08
        )
    return {
        "cell_mm": 0.05,
        **fig,
        "uncut_edge_mm2": 0.0,
        "min_rapid_clearance_mm": 1.5,
        "rapids_into_stock": 0,
        "passed": fail is None,
        "failures": [] if fail is None else list(regions[fail]["failures"]),
        "stock_mm": 0.3,
        "regions": regions,
        "programs": {},
        "whole": {
            **fig,
            "uncut_edge_mm2": 0.0,
            "min_rapid_clearance_mm": 2.0,
            "rapids_into_stock": 0,
            "passed": True,
            "failures": [],
        },
    }


def test_verification_verdict_and_figures(run, tmp_path):
    _, _, m0 = run
    bad = m0["regions"][-1]["id"]
    copy, m = _variant(run, tmp_path, lambda m: m.update(verification=_verification(m, fail=bad)))
    html = (copy / "report.html").read_text()
    p = page(copy / "report.html")
    assert 'class="box fail" id="verdict"' in html and "FAIL" in html[: html.index("<h2")]
    checked = _check_cells(p, m)
    for r in m["regions"]:
        assert f"verification.regions.{r['id']}.scallop_p99_mm" in checked
        assert f"verification-{r['id']}" in p.ids
    assert {"verification.max_gouge_mm", "verification.whole.max_gouge_mm"} <= checked
    assert "scallop p99 0.080 mm" in html  # what fails, said
    verdict = html[html.index('id="verdict"') :]
    verdict = verdict[: verdict.index("</div>")]
    assert f'1 of {len(m["regions"])} regions fail: <a href="#verification-{bad}"' in verdict
    assert "No residual-material map" in html  # nothing drawn without the simulation's map
    good, _ = _variant(run, tmp_path, lambda m: m.update(verification=_verification(m, fail=None)), "good")
    assert 'class="box pass" id="verdict"' in (good / "report.html").read_text()
    plain, _ = _variant(run, tmp_path, lambda m: None, "plain")
    assert "has not been simulated" in (plain / "report.html").read_text()


def test_residual_hook_draws_beside_the_regions(run, tmp_path):
    """The verification's map comes through the ``residual`` hook, sits beside regions.png, and a
    rebuild keeps it (the manifest cannot redraw it)."""
    out, res, m = run
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def residual(path):
        fig = Figure(figsize=(6, 5), dpi=100)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        u = np.linspace(0, 20, 200)
        ax.imshow(np.sin(u)[None, :] * np.cos(u)[:, None], cmap="viridis")
        fig.savefig(path)

    folder = tmp_path / "hook"
    shutil.copytree(out, folder)
    shutil.rmtree(folder / "plots")
    m = json.loads(json.dumps(m))
    m["verification"] = _verification(m, fail=None)
    (folder / "manifest.json").write_text(json.dumps(m))
    write_report(folder, m, res, residual=residual)
    html = (folder / "report.html").read_text()
    _check_png(folder / "plots" / "residual.png")
    sec = html[html.index('id="verification"') :]
    assert sec.index('src="plots/regions.png"') < sec.index('src="plots/residual.png"')
    before = (folder / "plots" / "residual.png").read_bytes()
    rebuild_report(folder)
    assert (folder / "plots" / "residual.png").read_bytes() == before
    assert (folder / "report.html").read_text() == html


def test_baselines_and_a_plain_loss(run, tmp_path):
    """Segmented vs each baseline in a table and the plot; where segmenting loses, the page says so."""
    _, _, m0 = run
    seg = m0["comparison"]["segmented"]

    def edit(m):
        w = m["comparison"]["whole"]
        m["comparison"]["baselines"] = [
            {
                "name": "single_raster",
                "tool": w["tool_id"],
                "length_mm": w["length_mm"],
                "time_s": w["time_s"],
                "tool_changes": 1,
                "description": "one raster",
            },
            {
                "name": "constant_scallop",
                "tool": "BM4",
                "length_mm": 0.8 * seg["length_mm"],
                "time_s": 0.8 * seg["time_s"],
                "tool_changes": 1,
                "description": "3D offset",
            },
            {
                "name": "big_tool_plus_rest",
                "tool": "BM12",
                "rest_tool": "BM2",
                "length_mm": 1.5 * seg["length_mm"],
                "time_s": 1.25 * seg["time_s"],
                "tool_changes": 2,
                "description": "largest ball plus rest",
            },
        ]
        m["comparison"]["time_reduction_vs"] = {
            b["name"]: 1.0 - seg["time_s"] / b["time_s"] for b in m["comparison"]["baselines"]
        }

    copy, m = _variant(run, tmp_path, edit)
    html = (copy / "report.html").read_text()
    p = page(copy / "report.html")
    checked = _check_cells(p, m)
    for name in ("single_raster", "constant_scallop", "big_tool_plus_rest"):
        assert f"comparison.time_reduction_vs.{name}" in checked
    assert "Segmenting does not win against constant scallop" in html
    assert "does not win against big tool" not in html
    assert "time added by segmenting vs constant scallop" in html  # the headline says it too
    cell = {c["key"]: c for c in p.cells}
    assert "flag" in cell["comparison.time_reduction_vs.constant_scallop"]["attrs"]["class"]
    with PIL.open(copy / "plots" / "comparison.png") as im:
        wide = im.size[0]
    with PIL.open(run[0] / "plots" / "comparison.png") as im:
        assert wide > im.size[0]  # four bars, not two


def test_machining_facts(run, tmp_path):
    """The machine, the library and its material named; the datum and order from ``machining``."""
    out, _, m0 = run
    html0 = (out / "report.html").read_text()
    assert "6061-T6" in html0 and "machine" in html0  # from the library named in options.tools

    def edit(m):
        m["machining"] = {
            "work_offset": "G55",
            "work_zero": "top-centre",
            "program_zero_mm": [10.0, 10.0, 3.25],
            "safe_z_mm": 2.3,
            "machine": "HSM VMC",
            "library": "carbide",
            "material": "7075-T6",
            "order": [r["id"] for r in m["regions"]][::-1],
            "total_time_s": 612.0,
            "tool_changes": 2,
            "tolerance_mm": 0.002,
        }

    copy, m = _variant(run, tmp_path, edit)
    html = (copy / "report.html").read_text()
    sec = html[html.index('id="machining"') :]
    sec = sec[: sec.index("</dl>")]
    for s in ("G55", "top-centre", "X 10 / 10 / 3.25 mm", "HSM VMC", "carbide", "7075-T6", "10.2 min"):
        assert s in sec, s
    ids = [r["id"] for r in m["regions"]]
    assert sec.index(f">{ids[-1]}<") < sec.index(f">{ids[0]}<")  # the program order as given
    checked = _check_cells(page(copy / "report.html"), m)
    assert {"machining.total_time_s", "machining.tool_changes", "machining.safe_z_mm"} <= checked


def test_rebuild_from_outdir_alone(run, tmp_path):
    """`freeseg report OUTDIR` in a fresh interpreter: same files, same page, no OpenCascade, no pyplot."""
    out, _, _ = run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "plots")
    (copy / "report.html").unlink()
    (copy / "plots").mkdir()
    (copy / "plots" / "stale.png").write_bytes(b"old")  # an old plots/ is replaced, not merged
    code = (
        "import sys\nfrom freeseg_cad.cli import main\nrc = main(['report', sys.argv[1]])\n"
        "bad = [m for m in ('OCP', 'cadquery', 'matplotlib.pyplot') if m in sys.modules]\n"
        "print('LOADED', bad)\nsys.exit(rc)\n"
    )
    p = subprocess.run([sys.executable, "-c", code, str(copy)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "LOADED []" in p.stdout
    names = sorted(q.name for q in (copy / "plots").iterdir())
    assert names == sorted(q.name for q in (out / "plots").iterdir())
    assert not any(q.name.startswith(".report-") for q in copy.iterdir())  # its temporary folder is gone
    # the table from the result and the one read back from points.csv give the same report
    assert (copy / "report.html").read_text() == (out / "report.html").read_text()
    for name in DRAWN:
        a = np.asarray(PIL.open(out / "plots" / name).convert("RGB"), float)
        b = np.asarray(PIL.open(copy / "plots" / name).convert("RGB"), float)
        assert a.shape == b.shape and np.abs(a - b).mean() < 0.5, name


def test_points_table_round_trip(run):
    out, res, _ = run
    t = read_points_table(out / "points.csv")
    assert len(t["u"]) == res.cloud.n
    assert np.array_equal(t["K"], res.curvature.K) and np.array_equal(t["z_fit"], res.fit.z_fit)
    assert list(t["region"][:5]) == [res.regions[i].id for i in res.segmentation.point_region[:5]]


def _break(out: Path, how: str) -> Path:
    if how == "no folder":
        return out / "missing"
    if how == "no manifest":
        (out / "manifest.json").unlink()
    elif how == "manifest not json":
        (out / "manifest.json").write_text('{\n  "format": "freeseg-manifest",\n  "regions": [,]\n}\n')
    elif how == "not a manifest":
        (out / "manifest.json").write_text('{"format": "something else", "regions": []}')
    elif how in ("regions not a list", "purity not a number"):
        m = json.loads((out / "manifest.json").read_text())
        if how == "regions not a list":
            m["regions"] = {"R01": 1}
        else:
            m["regions"][1]["purity"] = "high"
        (out / "manifest.json").write_text(json.dumps(m))
    elif how == "no points.csv":
        (out / "points.csv").unlink()
    elif how == "column missing":
        lines = (out / "points.csv").read_text().splitlines()
        (out / "points.csv").write_text("\n".join(",".join(ln.split(",")[:6]) for ln in lines) + "\n")
    elif how == "not a number":
        lines = (out / "points.csv").read_text().splitlines()
        f = lines[7].split(",")
        f[5] = "abc"
        lines[7] = ",".join(f)
        (out / "points.csv").write_text("\n".join(lines) + "\n")
    elif how == "rows missing":
        lines = (out / "points.csv").read_text().splitlines()
        (out / "points.csv").write_text("\n".join(lines[:-3]) + "\n")
    return out


@pytest.mark.parametrize(
    "how, message",
    [
        ("no folder", "no such folder"),
        ("no manifest", "manifest.json: no such file"),
        ("manifest not json", "line 3: not valid JSON"),
        ("not a manifest", "not a freeseg manifest"),
        ("regions not a list", '"regions" must be a list'),
        ("purity not a number", "regions[1].purity"),
        ("no points.csv", "points.csv: no such file"),
        ("column missing", "lacks column(s) H, kind, region"),
        ("not a number", "line 8: column 'K' holds 'abc'"),
        ("rows missing", "rows but manifest.json says"),
    ],
)
def test_malformed_outdir_is_an_input_error(run, tmp_path, how, message):
    out, _, _ = run
    copy = tmp_path / "o"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("*.step", "toolpaths", "plots"))
    target = _break(copy, how)
    with pytest.raises(InputError) as e:
        rebuild_report(target)
    assert message in str(e.value)
    assert str(target) in str(e.value) or how == "no folder"
    assert "freeseg segment" in str(e.value)  # what to do
    if how != "no folder":
        assert not (copy / "plots").exists()  # nothing half-written
    if how == "not a number":  # and the command line says it in one line, exit code 2
        from freeseg_cad.cli import main

        assert main(["report", str(target)]) == 2


def test_scattered_cloud_without_toolpaths(tmp_path):
    pts = fs.sample_points(fs.workpiece("bumps", 24.0), scattered=True, n_points=700, seed=4)
    res = fs.segment(pts, toolpaths=False)
    out = res.export(tmp_path / "out")
    m = json.loads((out / "manifest.json").read_text())
    assert m["comparison"] is None and m["fit"]["layout"] == "scattered"
    p = page(out / "report.html")
    names = {Path(s).name for s in p.images}
    assert "comparison.png" not in names and not (out / "plots" / "comparison.png").exists()
    assert {"kind_map.png", "regions.png", "clusters.png", "tools.png", "K_map.png", "H_map.png"} <= names
    for n in names:
        _check_png(out / "plots" / n)
    html = (out / "report.html").read_text()
    assert "no comparison" in html and "has not been simulated" not in html  # no G-code to simulate


def test_degrades_without_outlines_and_sites(run, tmp_path):
    """Older manifests without regions[i].outline_uv or segmentation.sites still give every plot."""
    out, res, m = run
    lean = json.loads(json.dumps(m))
    for r in lean["regions"]:
        r.pop("outline_uv", None)
        r.pop("centroid_uv", None)
    if isinstance(lean.get("segmentation"), dict):
        lean["segmentation"].pop("sites", None)
        lean["segmentation"].pop("clusters", None)
    lean.pop("classification", None)
    folder = tmp_path / "lean"
    folder.mkdir()
    shutil.copy(out / "points.csv", folder / "points.csv")
    html = write_report(folder, lean)  # no result: reads points.csv
    p = page(html)
    assert sorted(Path(s).name for s in p.images) == sorted(DRAWN)
    for n in DRAWN:
        _check_png(folder / "plots" / n)
    a = np.asarray(PIL.open(out / "plots" / "regions.png").convert("RGB"), float)
    b = np.asarray(PIL.open(folder / "plots" / "regions.png").convert("RGB"), float)
    assert a.shape != b.shape or np.abs(a - b).mean() > 0.1  # exact outlines vs pixel boundaries
    assert math.isfinite(b.mean())
    assert not any(h for h in p.links if not h.startswith("#") and h.startswith("regions/"))  # no STEP here
