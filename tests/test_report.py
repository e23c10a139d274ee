"""report.html and plots/: written by the export, rebuilt from OUTDIR alone, numbers from the manifest."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

import freeseg_cad as fs
from freeseg_cad.errors import InputError
from freeseg_cad.report import PLOT_FILES, read_points_table, rebuild_report, write_report

PIL = pytest.importorskip("PIL.Image")


class _Page(HTMLParser):
    """The parts of report.html the tests look at."""

    def __init__(self):
        super().__init__()
        self.images, self.links, self.headers, self.cells = [], [], [], []
        self._cell = None
        self._th = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append(a.get("src"))
        elif tag == "a":
            self.links.append(a.get("href"))
        elif tag == "td" and "data-key" in a:
            self._cell = {"key": a["data-key"], "value": a.get("data-value"), "text": ""}
        elif tag == "th":
            self._th = ""

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self.cells.append(self._cell)
            self._cell = None
        elif tag == "th" and self._th is not None:
            self.headers.append(self._th)
            self._th = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell["text"] += data
        if self._th is not None:
            self._th += data


def _page(path: Path) -> _Page:
    p = _Page()
    p.feed(path.read_text(encoding="utf-8"))
    return p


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


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A real run with tool paths, exported (the exporter calls write_report(tmp, manifest, res))."""
    pts = fs.sample_points(fs.workpiece("bumps", 20.0), pitch_mm=1.0, seed=2)
    res = fs.segment(pts, toolpaths=True)
    out = res.export(tmp_path_factory.mktemp("run") / "out")
    return out, res, json.loads((out / "manifest.json").read_text())


def test_export_writes_report_and_plots(run):
    out, _, m = run
    page = _page(out / "report.html")
    assert m["comparison"] is not None
    assert sorted(p.name for p in (out / "plots").iterdir()) == sorted(PLOT_FILES)
    assert sorted(page.images) == sorted(f"plots/{n}" for n in PLOT_FILES)
    for src in set(page.images) | {h for h in page.links if h}:
        assert not src.startswith(("/", "http:", "https:", "file:"))  # relative: the folder can move
        _check_png(out / src)


def test_tables_hold_the_manifest_numbers(run):
    out, _, m = run
    page = _page(out / "report.html")
    checked = set()
    for cell in page.cells:
        if not cell["key"] or cell["value"] is None:
            continue
        want = _lookup(m, cell["key"])
        if cell["value"] == "":
            assert want is None, cell
            continue
        got = float(cell["value"])
        assert got == want, cell  # the exact manifest value (repr round-trips)
        text = cell["text"].replace("%", "").strip()
        shown = float(text)
        key = cell["key"]
        scale = 100.0 if ("purity" in key or "fraction" in key or "reduction" in key) else (
            1e3 if key.startswith("fit.") and key.endswith("_mm") else 1.0)
        if "e" in text:  # displayed in scientific notation: 4 significant digits
            tol = abs(want * scale) * 5e-4
        else:  # half a unit of the last digit shown
            tol = 0.5 * 10.0 ** -(len(text.split(".")[1]) if "." in text else 0)
        assert abs(shown - want * scale) <= tol * (1 + 1e-9), cell  # displayed = the value, rounded
        checked.add(key)
    for i in range(len(m["regions"])):
        for k in ("area_mm2", "points", "purity", "cam.tool_diameter_mm", "cam.spindle_rpm",
                  "cam.feed_mm_min", "cam.stepover_mm", "cam.scallop_height_mm", "toolpath.length_mm",
                  "toolpath.time_s"):
            assert f"regions.{i}.{k}" in checked, k
    for k in ("comparison.whole.length_mm", "comparison.whole.time_s", "comparison.segmented.length_mm",
              "comparison.segmented.time_s", "comparison.time_reduction", "comparison.path_reduction",
              "fit.max_deviation_mm", "fit.rms_deviation_mm", "surface_area_mm2", "input.points",
              "classification.fractions.convex", "classification.fractions.saddle"):
        assert k in checked, k
    ids = [c["text"] for c in page.cells if c["key"].endswith(".id")]
    assert ids == [r["id"] for r in m["regions"]]
    heads = " ".join(page.headers)
    for unit in ("area (mm²)", "tool ⌀ (mm)", "spindle (rpm)", "feed (mm/min)", "step-over (mm)", "time (s)",
                 "path length (mm)", "rms deviation (µm)"):
        assert unit in heads, unit


def test_rebuild_from_outdir_alone(run, tmp_path):
    """`freeseg report OUTDIR` in a fresh interpreter: same files, same page, no OpenCascade, no pyplot."""
    out, _, _ = run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "plots")
    (copy / "report.html").unlink()
    (copy / "plots").mkdir()
    (copy / "plots" / "stale.png").write_bytes(b"old")  # an old plots/ is replaced, not merged
    code = ("import sys\nfrom freeseg_cad.cli import main\nrc = main(['report', sys.argv[1]])\n"
            "bad = [m for m in ('OCP', 'cadquery', 'matplotlib.pyplot') if m in sys.modules]\n"
            "print('LOADED', bad)\nsys.exit(rc)\n")
    p = subprocess.run([sys.executable, "-c", code, str(copy)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "LOADED []" in p.stdout
    names = sorted(q.name for q in (copy / "plots").iterdir())
    assert names == sorted(q.name for q in (out / "plots").iterdir())
    assert not any(q.name.startswith(".report-") for q in copy.iterdir())  # its temporary folder is gone
    # the table from the result and the one read back from points.csv give the same report
    assert (copy / "report.html").read_text() == (out / "report.html").read_text()
    for name in PLOT_FILES:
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
    elif how == "regions not a list":
        m = json.loads((out / "manifest.json").read_text())
        m["regions"] = {"R01": 1}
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


@pytest.mark.parametrize("how, message", [
    ("no folder", "no such folder"),
    ("no manifest", "manifest.json: no such file"),
    ("manifest not json", "line 3: not valid JSON"),
    ("not a manifest", "not a freeseg manifest"),
    ("regions not a list", '"regions" must be a list'),
    ("no points.csv", "points.csv: no such file"),
    ("column missing", "lacks column(s) H, kind, region"),
    ("not a number", "line 8: column 'K' holds 'abc'"),
    ("rows missing", "rows but manifest.json says"),
])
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
    page = _page(out / "report.html")
    names = {Path(s).name for s in page.images}
    assert "comparison.png" not in names and not (out / "plots" / "comparison.png").exists()
    assert {"kind_map.png", "regions.png", "clusters.png", "tools.png", "K_map.png", "H_map.png"} <= names
    for n in names:
        _check_png(out / "plots" / n)
    assert "no comparison" in (out / "report.html").read_text()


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
    page = _page(html)
    assert sorted(Path(s).name for s in page.images) == sorted(PLOT_FILES)
    for n in PLOT_FILES:
        _check_png(folder / "plots" / n)
    has_outlines = all("outline_uv" in r for r in m["regions"])
    a = np.asarray(PIL.open(out / "plots" / "regions.png").convert("RGB"), float)
    b = np.asarray(PIL.open(folder / "plots" / "regions.png").convert("RGB"), float)
    if has_outlines:  # the exact outlines and the pixel boundaries are different drawings
        assert a.shape != b.shape or np.abs(a - b).mean() > 0.1
    assert math.isfinite(b.mean())
