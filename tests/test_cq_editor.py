"""The example scripts in the real CQ-editor (0.7): its Editor, Debugger and ObjectTree widgets.

The widgets run offscreen (``QT_QPA_PLATFORM=offscreen``, no X server) under a small ``QWidget``
host whose ``components`` dict holds them, the way CQ-editor's MainWindow wires them:
``Debugger.render()`` (F5) runs the script loaded in the Editor as module ``__cq_main__`` with
CQ-editor's own ``show_object``/``debug``/``log``/``cq`` and its "Reload imported modules"
preference (on by default), and ``sigRendered`` carries what ``show_object`` received to the
ObjectTree, which builds the OpenCascade display objects (colours, transparency).

Each CQ-editor session is a fresh interpreter (a subprocess running this file with ``--drive``),
as a user's is: module reloading between renders only bites in a process where the libraries were
first imported by a render, and a Qt application in the pytest process would leak into other tests.
``HOME`` (and the XDG folders) point at a temporary folder so CQ-editor's settings do not leak.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "cq_editor_plugin" / "examples"
MARKER = "FREESEG-DRIVE-JSON "


# ------------------------------------------------------------------------------------------------
# the driver (runs in the subprocess)
# ------------------------------------------------------------------------------------------------
def _drive(jobs: list[tuple[str, int]]) -> list[dict]:
    """Render each script ``n`` times in a CQ-editor Debugger; what every render produced."""
    import traceback

    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PyQt5.QtWidgets import QApplication, QWidget

    app = QApplication.instance() or QApplication([])
    from cq_editor.widgets.debugger import Debugger
    from cq_editor.widgets.editor import Editor
    from cq_editor.widgets.object_tree import ObjectTree
    from OCP.Quantity import Quantity_TOC_sRGB

    class Host(QWidget):
        def __init__(self):
            super().__init__()
            self.components = {}
            self.components["editor"] = Editor(self)
            self.components["debugger"] = Debugger(self)
            self.components["object_tree"] = ObjectTree(self)

    host = Host()
    editor, debugger, tree = (host.components[k] for k in ("editor", "debugger", "object_tree"))
    rendered, tracebacks = [], []
    debugger.sigRendered.connect(tree.addObjects)  # as MainWindow.prepare_actions does
    debugger.sigRendered.connect(lambda objs: rendered.append(objs))

    def on_traceback(exc, script):
        tracebacks.append(None if exc is None else "".join(traceback.format_exception(*exc)))

    debugger.sigTraceback.connect(on_traceback)
    out = []
    for path, n in jobs:
        editor.load_from_file(path)
        for k in range(n):
            rendered.clear()
            tracebacks.clear()
            t0 = time.perf_counter()
            debugger.render()
            app.processEvents()
            items = []
            for i in range(tree.CQ.childCount()):
                child = tree.CQ.child(i)
                aspect = child.ais.Attributes().ShadingAspect()
                items.append({
                    "name": child.properties["Name"],
                    "srgb": list(aspect.Color().Values(Quantity_TOC_sRGB)),
                    "transparency": aspect.Transparency(),
                    "ais": type(child.ais).__name__,
                    "display": type(child.shape_display).__name__,
                })
            keeper = next((f for f in sys.meta_path if getattr(f, "_freeseg_cad_module_keeper", None)), None)
            out.append({
                "script": Path(path).name,
                "render": k + 1,
                "seconds": time.perf_counter() - t0,
                "tracebacks": list(tracebacks),
                "objects": {name: {"type": type(v.shape).__name__, "options": _jsonable(v.options)}
                            for name, v in (rendered[-1] if rendered else {}).items()},
                "tree": items,
                "keeper_served": None if keeper is None else keeper.served,
            })
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x if isinstance(x, (int, float, str, bool)) or x is None else str(x)


if __name__ == "__main__" and sys.argv[1:2] == ["--drive"]:
    print(MARKER + json.dumps(_drive(json.loads(sys.argv[2]))), flush=True)
    raise SystemExit(0)


# ------------------------------------------------------------------------------------------------
# the tests
# ------------------------------------------------------------------------------------------------
pytestmark = pytest.mark.editor
# ImportError too, not only a missing module: PyQt5 without its system libraries counts as absent
for _mod in ("PyQt5.QtWidgets", "cq_editor"):
    pytest.importorskip(_mod, reason=f"the editor extra ({_mod}) is not importable", exc_type=ImportError)

from freeseg_cad.occ.step import KIND_COLOURS, SOLID_COLOUR  # noqa: E402


@pytest.fixture(scope="module")
def session_env(tmp_path_factory):
    """HOME, the XDG folders and TMPDIR in a temporary folder; offscreen Qt; no display."""
    home = tmp_path_factory.mktemp("home")
    (home / "run").mkdir(mode=0o700)
    with pytest.MonkeyPatch.context() as mp:
        for key, value in {"HOME": home, "XDG_CONFIG_HOME": home / ".config",
                           "XDG_CACHE_HOME": home / ".cache", "XDG_DATA_HOME": home / ".local" / "share",
                           "XDG_RUNTIME_DIR": home / "run", "TMPDIR": tmp_path_factory.mktemp("tmp"),
                           "QT_QPA_PLATFORM": "offscreen", "OMP_NUM_THREADS": 1,
                           "OPENBLAS_NUM_THREADS": 1}.items():
            mp.setenv(key, str(value))
        mp.delenv("DISPLAY", raising=False)
        mp.delenv("WAYLAND_DISPLAY", raising=False)
        yield dict(os.environ), home


def _session(env, jobs, timeout=240) -> list[dict]:
    """One fresh CQ-editor process that renders the jobs; its report."""
    p = subprocess.run([sys.executable, __file__, "--drive", json.dumps([[str(a), n] for a, n in jobs])],
                       env=env, cwd=env["HOME"], capture_output=True, text=True, timeout=timeout)
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith(MARKER)), None)
    assert p.returncode == 0 and line is not None, (
        f"driver failed ({p.returncode}):\n{p.stdout[-3000:]}\n{p.stderr[-5000:]}")
    return json.loads(line[len(MARKER):])


@pytest.fixture(scope="module")
def renders(session_env):
    """Every example once, in one session, and one of them again at the end (its second F5)."""
    env, home = session_env
    scripts = sorted(EXAMPLES.glob("*.py"))
    assert len(scripts) >= 3
    out = _session(env, [(s, 1) for s in scripts] + [(EXAMPLES / "parametric_workpiece.py", 1)])
    print("render seconds:", [(r["script"], round(r["seconds"], 1)) for r in out])
    return {r["script"]: r for r in out[:-1]}, out[-1], env


def _close(a, b, tol=2e-3):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("script", sorted(p.name for p in EXAMPLES.glob("*.py")))
def test_example_renders(renders, script):
    r = renders[0][script]
    assert r["tracebacks"] == [None], "\n".join(t for t in r["tracebacks"] if t)
    objects, tree = r["objects"], r["tree"]
    assert len(objects) >= 2 and [i["name"] for i in tree] == list(objects)
    assert all(i["ais"] == "AIS_Shape" and i["display"] == "Compound" for i in tree)  # displayed, each
    colours = {tuple(round(c, 3) for c in i["srgb"]) for i in tree}
    assert len(colours) >= 2, colours
    regions = [n for n in objects if n[:1] == "R" and n[1:].isdigit()]
    for item in tree:
        if item["name"] in regions:  # regions: opaque, in one of the kind colours (sRGB as in the STEP files)
            assert any(_close(item["srgb"], rgb) for rgb in KIND_COLOURS.values()), item
            assert item["transparency"] == pytest.approx(0.0)
    kinds_seen = {k for k, rgb in KIND_COLOURS.items() for i in tree if _close(i["srgb"], rgb)}
    assert len(kinds_seen) >= 2 or len(regions) == 0


def test_example_names(renders):
    by = renders[0]
    seg, par, exp = by["segment_sample.py"], by["parametric_workpiece.py"], by["export_regions.py"]
    ids = [n for n in seg["objects"] if n != "cloud"]
    assert ids == [f"R{i:02d}" for i in range(1, len(ids) + 1)] and list(seg["objects"])[-1] == "cloud"
    assert list(par["objects"])[-2:] == ["cloud", "workpiece"]
    assert par["objects"]["workpiece"]["type"] == "Solid"
    wp = next(i for i in par["tree"] if i["name"] == "workpiece")
    assert _close(wp["srgb"], SOLID_COLOUR) and wp["transparency"] == pytest.approx(0.65)
    assert all(n.startswith("R") for n in exp["objects"]) and len(exp["objects"]) >= 2
    outdir = Path(renders[2]["TMPDIR"]) / "freeseg_cq_editor_export"  # export_regions.py's OUTDIR
    manifest = json.loads((outdir / "manifest.json").read_text())
    assert [r["id"] for r in manifest["regions"]] == list(exp["objects"])
    assert (outdir / "report.html").is_file() and (outdir / "plots" / "kind_map.png").is_file()
    wpm = by["workplane_method.py"]["objects"]
    assert {"all regions", "largest region, 2 mm shell"} <= set(wpm)
    assert wpm["largest region, 2 mm shell"]["type"] == "Workplane"


def test_second_render_survives_module_reload(renders):
    """The first example rendered again at the end of the session: CQ-editor dropped every module
    the renders imported (scipy, numpy.fft, matplotlib, freeseg_cad ...); the keeper hands the
    compiled libraries back, freeseg_cad is imported afresh, and the result is the same."""
    first = renders[0][renders[1]["script"]]
    again = renders[1]
    assert again["tracebacks"] == [None], "\n".join(t for t in again["tracebacks"] if t)
    assert list(again["objects"]) == list(first["objects"])
    assert [i["srgb"] for i in again["tree"]] == [i["srgb"] for i in first["tree"]]
    assert again["keeper_served"] > 0  # library modules were served again, not re-initialised


def test_reload_hazard_is_real(session_env, tmp_path):
    """Without the plugin a script using freeseg_cad fails on its second F5 in CQ-editor: the
    guard that makes test_second_render_survives_module_reload meaningful."""
    env, _ = session_env
    script = tmp_path / "plain.py"
    script.write_text(
        "import freeseg_cad as fs\n"
        "res = fs.analyse(fs.sample_points(fs.workpiece('bumps', 20.0), pitch_mm=1.0))\n"
        "show_object(cq.Workplane().box(1, 1, 1), name='box')\n"
    )
    first, second = _session(env, [(script, 2)])
    assert first["tracebacks"] == [None]
    if second["tracebacks"] == [None]:
        pytest.skip("this numpy/scipy re-initialise their extensions: the keeper is not needed here")
    assert "ImportError" in second["tracebacks"][0], second["tracebacks"][0]


def test_workplane_method_without_show_object(session_env, tmp_path):
    """A plain CadQuery script: CQ-editor shows the Workplane variables it finds (no show_object)."""
    env, _ = session_env
    script = tmp_path / "plain_workplane.py"
    script.write_text(
        "import cq_editor_plugin\n"
        "import freeseg_cad as fs\n"
        "pts = fs.sample_points(fs.workpiece('bumps', 24.0), pitch_mm=1.0)\n"
        "regions = cq.Workplane('XY').freeseg_segment(pts, toolpaths=False)\n"
        "biggest = regions.faces(cq.selectors.AreaNthSelector(-1))\n"
    )
    (r,) = _session(env, [(script, 1)])
    assert r["tracebacks"] == [None], r["tracebacks"][0]
    assert set(r["objects"]) == {"regions", "biggest"}
    assert all(o["type"] == "Workplane" for o in r["objects"].values())
