"""The example scripts in the real CQ-editor (0.7): its main window, or its Editor, Debugger and
ObjectTree widgets with the display path of its viewer.

Two ways, the first one that this machine allows:

* **window**: CQ-editor's real ``MainWindow`` on an X display (``Xvfb``, started by the tests, or
  ``$DISPLAY``): F5 is ``Debugger.render()``, which runs the script loaded in the Editor, and the
  window's own signals carry what ``show_object`` received to the ObjectTree, which builds the
  OpenCascade display objects, and on to the 3D viewer, which displays them
  (``AIS_InteractiveContext::Display``: where the meshing happens) and draws them (OpenGL).
* **headless** (no X server: ``QT_QPA_PLATFORM=offscreen``): the Editor, Debugger and ObjectTree
  under a small ``QWidget`` host whose ``components`` dict holds them, wired as MainWindow wires
  them, and the ObjectTree's objects displayed in an ``AIS_InteractiveContext`` set up as
  CQ-editor's ``OCCTWidget`` and ``OCCViewer`` set theirs up (shaded, face boundaries, the viewer's
  "Deviation" and "Angular deviation" preferences), on an OpenGL driver that is never initialised
  (nothing is drawn; every presentation is computed).

Each example must finish rendering and displaying within ``DISPLAY_BUDGET_S`` (30 s on 2 cores):
a display that does not finish is a failure, not a slow benchmark (the driver reports each script
as it starts, and the test kills the session when one overruns).

Each CQ-editor session is a fresh interpreter (a subprocess running this file with ``--drive``),
as a user's is: module reloading between renders only bites in a process where the libraries were
first imported by a render, and a Qt application in the pytest process would leak into other tests.
``HOME`` (and the XDG folders) point at a temporary folder so CQ-editor's settings do not leak.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "cq_editor_plugin" / "examples"
MARKER = "FREESEG-DRIVE-JSON "
START = "FREESEG-DRIVE-START "
END = "FREESEG-DRIVE-END"
#: Seconds each example may take from F5 to the last object displayed (2 cores).
DISPLAY_BUDGET_S = 30.0


# ------------------------------------------------------------------------------------------------
# the driver (runs in the subprocess)
# ------------------------------------------------------------------------------------------------
def _headless_context():
    """An AIS_InteractiveContext set up as CQ-editor's OCCTWidget.prepare_display and
    OCCViewer.updatePreferences set theirs up, on an OpenGL driver that is not initialised."""
    from cq_editor.widgets.viewer import OCCViewer
    from OCP.AIS import AIS_DisplayMode, AIS_InteractiveContext
    from OCP.OpenGl import OpenGl_GraphicDriver
    from OCP.V3d import V3d_Viewer

    viewer = V3d_Viewer(OpenGl_GraphicDriver(None, False))
    ctx = AIS_InteractiveContext(viewer)
    ctx.SetDisplayMode(AIS_DisplayMode.AIS_Shaded, True)
    ctx.DefaultDrawer().SetFaceBoundaryDraw(True)
    ctx.SetDeviationCoefficient(OCCViewer.preferences["Deviation"])
    ctx.SetDeviationAngle(OCCViewer.preferences["Angular deviation"])
    return ctx


def _session_widgets(mode: str):
    """(keep-alive, editor, debugger, object tree, display context, redraw) of a CQ-editor session."""
    from PyQt5.QtWidgets import QApplication, QWidget

    app = QApplication.instance() or QApplication([])
    if mode == "window":
        from cq_editor.main_window import MainWindow

        win = MainWindow()
        win.show()
        app.processEvents()
        c = win.components
        view = c["viewer"].canvas.view
        return win, c["editor"], c["debugger"], c["object_tree"], c["viewer"].canvas.context, view.Redraw
    from cq_editor.widgets.debugger import Debugger
    from cq_editor.widgets.editor import Editor
    from cq_editor.widgets.object_tree import ObjectTree

    class Host(QWidget):
        def __init__(self):
            super().__init__()
            self.components = {}
            self.components["editor"] = Editor(self)
            self.components["debugger"] = Debugger(self)
            self.components["object_tree"] = ObjectTree(self)

    host = Host()
    editor, debugger, tree = (host.components[k] for k in ("editor", "debugger", "object_tree"))
    ctx = _headless_context()

    def display_many(ais_list, fit=None):  # OCCViewer.display_many
        for ais in ais_list:
            ctx.Display(ais, True)

    debugger.sigRendered.connect(tree.addObjects)  # as MainWindow.prepare_actions does
    tree.sigObjectsAdded[list].connect(display_many)
    tree.sigObjectsAdded[list, bool].connect(display_many)
    return host, editor, debugger, tree, ctx, lambda: None


def _tree_items(tree, ctx) -> list[dict]:
    from OCP.Quantity import Quantity_TOC_sRGB

    items = []
    for i in range(tree.CQ.childCount()):
        child = tree.CQ.child(i)
        aspect = child.ais.Attributes().ShadingAspect()
        items.append(
            {
                "name": child.properties["Name"],
                "srgb": list(aspect.Color().Values(Quantity_TOC_sRGB)),
                "transparency": aspect.Transparency(),
                "ais": type(child.ais).__name__,
                "displayed": bool(ctx.IsDisplayed(child.ais)),
            }
        )
    return items


def _drive(jobs: list[tuple[str, int]], mode: str) -> list[dict]:
    """Render each script ``n`` times in a CQ-editor session; what every render produced."""
    import traceback

    from PyQt5.QtWidgets import QApplication

    keep_alive, editor, debugger, tree, ctx, redraw = _session_widgets(mode)
    app = QApplication.instance()
    rendered, tracebacks = [], []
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
            print(f"{START}{Path(path).name} {k + 1}", flush=True)
            t0 = time.perf_counter()
            debugger.render()  # F5: runs the script, fills the ObjectTree, displays (meshes) everything
            app.processEvents()
            redraw()  # the window draws the displayed objects (OpenGL); headless: nothing
            app.processEvents()
            seconds = time.perf_counter() - t0
            keeper = next((f for f in sys.meta_path if getattr(f, "_freeseg_cad_module_keeper", None)), None)
            out.append(
                {
                    "script": Path(path).name,
                    "render": k + 1,
                    "mode": mode,
                    "seconds": seconds,
                    "deviation": ctx.DeviationCoefficient(),
                    "tracebacks": list(tracebacks),
                    "objects": {
                        name: {"type": type(v.shape).__name__, "options": _jsonable(v.options)}
                        for name, v in (rendered[-1] if rendered else {}).items()
                    },
                    "tree": _tree_items(tree, ctx),
                    "keeper_served": None if keeper is None else keeper.served,
                }
            )
            print(MARKER + json.dumps(out[-1]), flush=True)  # as it goes: a later hang keeps it
    del keep_alive
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x if isinstance(x, (int, float, str, bool)) or x is None else str(x)


if __name__ == "__main__" and sys.argv[1:2] == ["--drive"]:
    _drive(json.loads(sys.argv[2]), sys.argv[3])
    print(END, flush=True)
    os._exit(0)  # not through Qt's and OpenCascade's teardown


# ------------------------------------------------------------------------------------------------
# the tests
# ------------------------------------------------------------------------------------------------
pytestmark = pytest.mark.editor
# ImportError too, not only a missing module: PyQt5 without its system libraries counts as absent
for _mod in ("PyQt5.QtWidgets", "cq_editor"):
    pytest.importorskip(_mod, reason=f"the editor extra ({_mod}) is not importable", exc_type=ImportError)

from freeseg_cad.occ.step import KIND_COLOURS, SOLID_COLOUR  # noqa: E402


def _qt_starts() -> str | None:
    """None where a child process can construct an offscreen QApplication, else what went wrong
    (a PyQt5 build can import and still crash in the constructor: 5.15.12 did, see pyproject)."""
    code = "from PyQt5.QtWidgets import QApplication; QApplication(['probe'])"
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    if r.returncode == 0:
        return None
    from PyQt5.QtCore import PYQT_VERSION_STR, QT_VERSION_STR

    return (
        f"PyQt5 {PYQT_VERSION_STR} on Qt {QT_VERSION_STR} cannot construct a QApplication "
        f"(exit {r.returncode}): {r.stderr.strip()[-500:]}; install a PyQt5 the editor extra allows"
    )


_QT_PROBLEM = _qt_starts()


@pytest.fixture(scope="module", autouse=True)
def _qt_must_start():
    """Each test of this module fails with the probe's message, rather than crashing pytest."""
    if _QT_PROBLEM:
        pytest.fail(_QT_PROBLEM)


def _start_xvfb():
    """An Xvfb server on a free display (``-displayfd``): (process, ":N"), or None without Xvfb."""
    if os.environ.get("FREESEG_EDITOR_MODE", "window") != "window" or shutil.which("Xvfb") is None:
        return None
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", "1", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    number = proc.stdout.readline().strip()
    if not number.isdigit():
        proc.kill()
        proc.wait()
        return None
    return proc, f":{number}"


@pytest.fixture(scope="module")
def session_env(tmp_path_factory):
    """HOME, the XDG folders and TMPDIR in a temporary folder; an Xvfb display for CQ-editor's main
    window where Xvfb is installed, else offscreen Qt and no display (the headless mode)."""
    home = tmp_path_factory.mktemp("home")
    (home / "run").mkdir(mode=0o700)
    xvfb = _start_xvfb()
    with pytest.MonkeyPatch.context() as mp:
        for key, value in {
            "HOME": home,
            "XDG_CONFIG_HOME": home / ".config",
            "XDG_CACHE_HOME": home / ".cache",
            "XDG_DATA_HOME": home / ".local" / "share",
            "XDG_RUNTIME_DIR": home / "run",
            "TMPDIR": tmp_path_factory.mktemp("tmp"),
            "QT_QPA_PLATFORM": "xcb" if xvfb else "offscreen",
            "OMP_NUM_THREADS": 1,
            "OPENBLAS_NUM_THREADS": 1,
            "PYDEVD_DISABLE_FILE_VALIDATION": 1,
        }.items():
            mp.setenv(key, str(value))
        mp.delenv("WAYLAND_DISPLAY", raising=False)
        if xvfb:
            mp.setenv("DISPLAY", xvfb[1])
        else:
            mp.delenv("DISPLAY", raising=False)
        env = dict(os.environ)
        env["FREESEG_EDITOR_MODE"] = "window" if xvfb else "headless"
        try:
            yield env, home
        finally:
            if xvfb:
                xvfb[0].terminate()
                xvfb[0].wait(10)


def _session(env, jobs, *, startup_s: float = 180.0) -> tuple[list[dict], str | None]:
    """One fresh CQ-editor process that renders the jobs: its report, and the script (with its
    render number) that was still rendering when its time ran out (killed then), or None.

    A script has ``2 * DISPLAY_BUDGET_S`` to finish; over ``DISPLAY_BUDGET_S`` already fails the
    tests (they read each render's seconds), so this only stops a display that never ends."""
    import queue
    import tempfile
    import threading

    jobs_json = json.dumps([[str(a), n] for a, n in jobs])
    cmd = [sys.executable, __file__, "--drive", jobs_json, env["FREESEG_EDITOR_MODE"]]
    err = tempfile.TemporaryFile(mode="w+")
    p = subprocess.Popen(cmd, env=env, cwd=env["HOME"], stdout=subprocess.PIPE, stderr=err, text=True)
    lines: queue.Queue = queue.Queue()

    def pump() -> None:
        for ln in p.stdout:
            lines.put(ln)
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    current, deadline, out, seen, ended = None, time.monotonic() + startup_s, [], [], False
    while True:
        try:
            ln = lines.get(timeout=max(0.1, deadline - time.monotonic()))
        except queue.Empty:
            p.kill()
            p.wait()
            return out, current or "(start-up)"
        if ln is None:
            break
        seen.append(ln)
        if ln.startswith(START):
            current, deadline = ln[len(START) :].strip(), time.monotonic() + 2 * DISPLAY_BUDGET_S
        elif ln.startswith(MARKER):
            out.append(json.loads(ln[len(MARKER) :]))
            current = None
        ended = ended or ln.strip() == END
    p.wait()
    err.seek(0)
    assert p.returncode == 0 and ended, (
        f"driver failed ({p.returncode}):\n{''.join(seen)[-3000:]}\n{err.read()[-5000:]}"
    )
    return out, None


def _finished(env, jobs) -> list[dict]:
    out, hung = _session(env, jobs)
    assert hung is None, f"CQ-editor had not finished {hung} after {2 * DISPLAY_BUDGET_S:.0f} s"
    return out


@pytest.fixture(scope="module")
def renders(session_env):
    """Every example once, in one session, and one of them again at the end (its second F5)."""
    env, home = session_env
    scripts = sorted(EXAMPLES.glob("*.py"))
    assert len(scripts) >= 3
    out, hung = _session(env, [(s, 1) for s in scripts] + [(EXAMPLES / "parametric_workpiece.py", 1)])
    print("mode", env["FREESEG_EDITOR_MODE"], [(r["script"], round(r["seconds"], 1)) for r in out])
    first = {r["script"]: r for r in out[: len(scripts)]}
    return first, (out[len(scripts)] if len(out) > len(scripts) else None), env, hung


def _render(renders, script: str) -> dict:
    by, _, _, hung = renders
    if hung is not None and script not in by:
        where = "it" if hung.split()[0] == script else f"{hung}, before this script was reached"
        limit = 2 * DISPLAY_BUDGET_S
        pytest.fail(f"{script}: CQ-editor had not finished displaying {where} after {limit:.0f} s")
    return by[script]


def _close(a, b, tol=2e-3):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py"))


@pytest.mark.parametrize("script", SCRIPTS)
def test_example_displays_within_budget(renders, script):
    """F5 to the last object displayed (meshed; in the window also drawn) within 30 s on 2 cores:
    the examples used to leave CQ-editor meshing B-spline and offset faces at its viewer deviation
    for minutes (workplane_method.py: not done after 90 s; segment_sample.py: 84 s in the window)."""
    r = _render(renders, script)
    assert r["tracebacks"] == [None], "\n".join(t for t in r["tracebacks"] if t)
    assert r["tree"] and all(i["displayed"] for i in r["tree"]), r["tree"]
    assert r["deviation"] == pytest.approx(1e-5)  # CQ-editor's own viewer setting, untouched
    assert r["seconds"] <= DISPLAY_BUDGET_S, f"{script}: {r['seconds']:.1f} s in {r['mode']} mode"


@pytest.mark.parametrize("script", SCRIPTS)
def test_example_renders(renders, script):
    r = _render(renders, script)
    assert r["tracebacks"] == [None], "\n".join(t for t in r["tracebacks"] if t)
    objects, tree = r["objects"], r["tree"]
    assert len(objects) >= 2 and [i["name"] for i in tree] == list(objects)
    assert all(i["ais"] == "AIS_Shape" for i in tree)
    # the plugin's display objects (own deflection), not cadquery shapes for CQ-editor to mesh
    assert all(o["type"] == "AIS_Shape" for o in objects.values()), objects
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
    seg, par, exp = (
        _render(renders, s) for s in ("segment_sample.py", "parametric_workpiece.py", "export_regions.py")
    )
    ids = [n for n in seg["objects"] if n != "cloud"]
    assert ids == [f"R{i:02d}" for i in range(1, len(ids) + 1)] and list(seg["objects"])[-1] == "cloud"
    assert list(par["objects"])[-2:] == ["cloud", "workpiece"]
    wp = next(i for i in par["tree"] if i["name"] == "workpiece")
    assert _close(wp["srgb"], SOLID_COLOUR) and wp["transparency"] == pytest.approx(0.65)
    assert all(n.startswith("R") for n in exp["objects"]) and len(exp["objects"]) >= 2
    outdir = Path(renders[2]["TMPDIR"]) / "freeseg_cq_editor_export"  # export_regions.py's OUTDIR
    manifest = json.loads((outdir / "manifest.json").read_text())
    assert [r["id"] for r in manifest["regions"]] == list(exp["objects"])
    assert (outdir / "report.html").is_file() and (outdir / "plots" / "kind_map.png").is_file()
    wpm = _render(renders, "workplane_method.py")["objects"]
    assert {"all regions", "largest region", "largest region's boundary"} <= set(wpm)


def test_second_render_survives_module_reload(renders):
    """The first example rendered again at the end of the session: CQ-editor dropped every module
    the renders imported (scipy, numpy.fft, matplotlib, freeseg_cad ...); the keeper hands the
    compiled libraries back, freeseg_cad is imported afresh, and the result is the same."""
    again = renders[1]
    if again is None:
        pytest.fail(f"the session did not get to the second render ({renders[3]} hung)")
    first = _render(renders, again["script"])
    assert again["tracebacks"] == [None], "\n".join(t for t in again["tracebacks"] if t)
    assert list(again["objects"]) == list(first["objects"])
    assert [i["srgb"] for i in again["tree"]] == [i["srgb"] for i in first["tree"]]
    assert again["keeper_served"] > 0  # library modules were served again, not re-initialised
    assert again["seconds"] <= DISPLAY_BUDGET_S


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
    first, second = _finished(env, [(script, 2)])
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
    (r,) = _finished(env, [(script, 1)])
    assert r["tracebacks"] == [None], r["tracebacks"][0]
    assert set(r["objects"]) == {"regions", "biggest"}
    assert all(o["type"] == "Workplane" for o in r["objects"].values())


def test_display_object_is_not_meshed_again_by_cq_editor():
    """CQ-editor's make_AIS takes the plugin's display object as it is, and displaying it in a
    context with CQ-editor's deviation keeps the plugin's mesh; the same face handed over as a
    cadquery shape is meshed at the viewer's deviation into many times the triangles."""
    from cq_editor.cq_utils import make_AIS, to_occ_color
    from OCP.BRep import BRep_Tool
    from OCP.BRepTools import BRepTools
    from OCP.TopLoc import TopLoc_Location

    import cq_editor_plugin as fsq
    import freeseg_cad as fs

    res = fs.segment(fs.sample_points(fs.workpiece("paper", 40.0), pitch_mm=1.0), toolpaths=False)
    face = max((r.face for r in res.regions), key=lambda f: f.Area())
    ctx = _headless_context()

    def triangles():
        tri = BRep_Tool.Triangulation_s(face.wrapped, TopLoc_Location())
        return (0, None) if tri is None else (tri.NbTriangles(), tri.Deflection())

    ours = fsq.display_object(face, deflection_mm=0.04)
    n_ours, defl = triangles()
    assert n_ours > 0 and defl < 0.1  # BRepMesh records what it reached: a little over 0.04 at places
    assert ours.Attributes().MaximalChordialDeviation() == pytest.approx(max(0.04, defl))
    ais, shape = make_AIS(ours, {"color": fsq.colour_of("convex"), "alpha": 1.0})
    assert ais is ours and shape is None
    assert ais.Attributes().ShadingAspect().Color().IsEqual(to_occ_color(fsq.colour_of("convex")))
    ctx.Display(ais, True)
    assert triangles() == (n_ours, defl)  # kept, not meshed again at CQ-editor's deviation
    BRepTools.Clean_s(face.wrapped)
    plain, _ = make_AIS(face, {})  # what CQ-editor does with a cadquery shape
    ctx.Display(plain, True)
    n_plain, defl_plain = triangles()
    assert defl_plain < 0.01 and n_plain > 10 * n_ours
