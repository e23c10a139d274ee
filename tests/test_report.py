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


def _fine_grid_data(nx=1000, ny=700, pitch=0.1):
    """A 7e5-point grid finer than the screen, kinds by an analytic rule: convex for u < 30 mm,
    concave in the disc of radius 15 mm about (60, 35), saddle elsewhere."""
    from freeseg_cad.constants import KINDS
    from freeseg_cad.fit import detect_grid
    from freeseg_cad.report import KIND_COLOURS, PlotData

    gu, gv = np.meshgrid(np.arange(nx) * pitch, np.arange(ny) * pitch)
    u, v = gu.ravel(), gv.ravel()
    kind = np.full(u.shape, KINDS.index("saddle"))
    kind[u < 30.0] = KINDS.index("convex")
    kind[(u - 60.0) ** 2 + (v - 35.0) ** 2 < 15.0**2] = KINDS.index("concave")
    z = 1e-3 * np.sin(u) * np.cos(v)
    d = PlotData(manifest={"regions": []}, regions=[], u=u, v=v, kind_code=kind,
                 region_code=np.full(u.shape, -1), columns={"K": z, "H": -z, "z": z, "z_fit": 0.9 * z},
                 grid=detect_grid(np.column_stack([u, v])), colours=dict(KIND_COLOURS))
    return d, kind


def test_rasters_are_the_nearest_points_at_screen_resolution():
    """A grid finer than the axes is shown node-nearest-to-pixel-centre, one pixel per screen pixel."""
    from freeseg_cad.plots import raster

    d, _ = _fine_grid_data()
    r = raster(d, 457, 320)
    assert r.index.shape == (320, 457) and not r.exact and (r.index >= 0).all()
    u0, u1, v0, v1 = r.extent
    assert (u0, u1, v0, v1) == pytest.approx((-0.05, 99.95, -0.05, 69.95))
    cu = u0 + (np.arange(457) + 0.5) * (u1 - u0) / 457
    cv = v0 + (np.arange(320) + 0.5) * (v1 - v0) / 320
    assert np.abs(d.u[r.index] - cu[None, :]).max() <= 0.05 + 1e-9  # half the pitch: the nearest node
    assert np.abs(d.v[r.index] - cv[:, None]).max() <= 0.05 + 1e-9
    small = raster(d, 5000, 5000)  # a grid coarser than the screen: one pixel per node, exactly
    assert small.exact and small.index.shape == (700, 1000)
    assert np.array_equal(np.sort(small.index.ravel()), np.arange(d.n))


def test_scattered_raster_shows_the_nearest_point():
    from scipy.spatial import cKDTree

    from freeseg_cad.plots import raster
    from freeseg_cad.report import PlotData

    rng = np.random.default_rng(3)
    uv = rng.uniform(0, 50, size=(3000, 2))
    d = PlotData(manifest={"regions": []}, regions=[], u=uv[:, 0], v=uv[:, 1], kind_code=np.zeros(3000, int),
                 region_code=np.full(3000, -1), columns={}, grid=None, colours={})
    r = raster(d, 300, 300)
    assert max(r.index.shape) <= 300 and (r.index >= 0).mean() > 0.99
    u0, u1, v0, v1 = r.extent
    nv, nu = r.index.shape
    cu, cv = np.meshgrid(u0 + (np.arange(nu) + 0.5) * (u1 - u0) / nu,
                         v0 + (np.arange(nv) + 0.5) * (v1 - v0) / nv)
    want = cKDTree(uv).query(np.column_stack([cu.ravel(), cv.ravel()]))[1].reshape(nv, nu)
    shown = r.index >= 0
    assert np.array_equal(r.index[shown], want[shown])


def test_kind_map_png_shows_the_kinds(tmp_path):
    """The kind map of a grid finer than the screen: bounded PNGs, kind colours in the points' shares."""
    from freeseg_cad.constants import KINDS
    from freeseg_cad.plots import write_plots
    from freeseg_cad.report import KIND_COLOURS

    d, kind = _fine_grid_data()
    made = write_plots(d, tmp_path)
    assert made == ["kind_map.png", "regions.png", "clusters.png", "K_map.png", "H_map.png", "deviation.png"]
    for name in made:
        _check_png(tmp_path / name)
    with PIL.open(tmp_path / "kind_map.png") as im:
        assert im.size[0] <= 800 and im.size[1] <= 600  # the map is drawn at the figure's pixels
        a = np.asarray(im.convert("RGB")).astype(int)
    counts, cols = {}, {}
    for name in KINDS:
        rgb = np.round(255 * np.asarray(KIND_COLOURS[name])).astype(int)
        hit = np.all(a == rgb, axis=2)
        counts[name] = int(hit.sum())
        cols[name] = float(np.nonzero(hit)[1].mean())
    total = sum(counts.values())
    assert total > 0.8 * 545 * 381  # the map's box at 110 dpi, minus the frame: ~all map pixels
    for code, name in enumerate(KINDS):
        assert counts[name] / total == pytest.approx(np.mean(kind == code), abs=0.01), name
    assert cols["convex"] < min(cols["saddle"], cols["concave"])  # convex on the left (u < 30 mm)


def test_power_tick_labels():
    from freeseg_cad.plots import _power_label

    got = [_power_label(x) for x in (0.0, 1e-3, -100.0, 10.0, 2.5e-3)]
    assert got == ["0", "10⁻³", "−10²", "10¹", "0.0025"]


def test_region_labels_lie_in_their_regions():
    """A ring's centroid is in its hole: its id goes inside the ring, not over the region it surrounds."""
    from freeseg_cad.fit import detect_grid
    from freeseg_cad.plots import label_points, raster
    from freeseg_cad.report import KIND_COLOURS, PlotData

    gu, gv = np.meshgrid(np.arange(201) * 0.5, np.arange(201) * 0.5)
    u, v = gu.ravel(), gv.ravel()

    def region(pu, pv):
        rr = np.hypot(np.asarray(pu) - 50.0, np.asarray(pv) - 50.0)
        return np.where(rr < 10.0, 0, np.where(rr < 20.0, 1, 2))

    regions = [{"id": "DISC"}, {"id": "RING"}, {"id": "REST"}]
    d = PlotData(manifest={"regions": regions}, regions=regions, u=u, v=v, kind_code=np.zeros(u.shape, int),
                 region_code=region(u, v), columns={}, grid=detect_grid(np.column_stack([u, v])),
                 colours=dict(KIND_COLOURS))
    pts = label_points(d, raster(d, 457, 457))
    assert d.region_centroid(1) == pytest.approx((50.0, 50.0), abs=1e-9)  # in the disc
    assert [int(region(*p)) for p in pts] == [0, 1, 2]
    assert pts[0] == pytest.approx((50.0, 50.0), abs=1e-9)  # a centroid well inside stays
    assert 11.0 < np.hypot(pts[1][0] - 50.0, pts[1][1] - 50.0) < 19.0  # inside the ring, off its edges
