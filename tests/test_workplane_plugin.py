"""The CadQuery side of cq_editor_plugin, without Qt: the Workplane method, registration,
show_segmentation with a recording show_object, and the module keeper."""

from __future__ import annotations

import importlib.util
import sys
import warnings

import cadquery as cq
import numpy as np
import pytest

import cq_editor_plugin as fsq
import freeseg_cad as fs
from cq_editor_plugin import keep, plugin
from freeseg_cad.occ.step import KIND_COLOURS, SOLID_COLOUR
from freeseg_cad.occ.surface import face_area, to_face

#: Option keys CQ-editor 0.7 reads in cq_utils.make_AIS (alpha, color, rgba, edgecolor).
CQ_EDITOR_OPTION_KEYS = {"alpha", "color", "rgba", "edgecolor"}


@pytest.fixture(scope="module")
def cloud_file(tmp_path_factory):
    pts = fs.sample_points(fs.workpiece("paper", 40.0), pitch_mm=1.0, seed=3)
    path = tmp_path_factory.mktemp("cloud") / "paper40.txt"
    np.savetxt(path, pts, header="x y z", comments="# paper 40 mm\n")
    return path


@pytest.fixture(scope="module")
def result(cloud_file):
    return fs.segment(cloud_file, toolpaths=False)


@pytest.fixture
def clean_registration():
    """Leave cq.Workplane.freeseg_segment registered (ours) after the test, whatever it did."""
    yield
    for name in ("freeseg_segment", "freeseg_segment_test"):
        current = cq.Workplane.__dict__.get(name)
        if current is not None and not fsq.is_ours(current):
            delattr(cq.Workplane, name)
    fsq.unregister(name="freeseg_segment_test")
    assert fsq.register() is True


def test_import_registers_the_method():
    assert fsq.is_ours(cq.Workplane.freeseg_segment)
    assert getattr(cq.Workplane.freeseg_segment, fsq.MARKER) is True


def test_stack_holds_the_region_faces(result):
    wp = cq.Workplane("XY").freeseg_segment(result)
    faces = wp.vals()
    assert len(faces) == len(result.regions) >= 3
    assert all(isinstance(f, cq.Face) for f in faces)
    assert all(f.wrapped.IsSame(r.face.wrapped) for f, r in zip(faces, result.regions, strict=True))
    areas = [face_area(f) for f in faces]
    whole = face_area(to_face(result.surface))
    assert sum(areas) == pytest.approx(whole, rel=1e-7)
    assert areas == pytest.approx([r.area_mm2 for r in result.regions], rel=1e-6)
    assert all(f.isValid() for f in faces)
    assert wp.freeseg_result is result


def test_chain_continues(result):
    root = cq.Workplane("XY")
    wp = root.freeseg_segment(result)
    assert wp.parent is root and wp.end() is root  # newObject: the chain has its parent
    assert wp.faces().size() == len(result.regions)
    largest = wp.faces(cq.selectors.AreaNthSelector(-1)).val()
    assert face_area(largest) == pytest.approx(max(r.area_mm2 for r in result.regions), rel=1e-6)
    shell = largest.thicken(1.0)
    assert shell.isValid() and shell.Volume() == pytest.approx(face_area(largest), rel=0.05)


def test_method_segments_a_path_with_options(cloud_file, result):
    wp = cq.Workplane().freeseg_segment(cloud_file, toolpaths=False)
    assert wp.size() == len(result.regions)
    assert [r.id for r in wp.freeseg_result.regions] == [r.id for r in result.regions]
    assert wp.freeseg_result.cam is not None and wp.freeseg_result.cam.comparison is None


def test_bad_options(cloud_file, result):
    with pytest.raises(fs.InputError, match="--clusters"):
        cq.Workplane().freeseg_segment(cloud_file, clusters=0)
    with pytest.raises(TypeError):
        cq.Workplane().freeseg_segment(cloud_file, no_such_option=1)
    with pytest.raises(TypeError, match="already segmented"):
        cq.Workplane().freeseg_segment(result, clusters=3)


def test_register_twice_is_harmless(clean_registration):
    assert fsq.register() is True
    first = cq.Workplane.__dict__["freeseg_segment"]
    assert fsq.register() is True
    assert cq.Workplane.__dict__["freeseg_segment"] is first is plugin.freeseg_segment
    assert [k for k in cq.Workplane.__dict__ if k.startswith("freeseg")] == ["freeseg_segment"]


def test_a_reimported_copy_recognises_ours(clean_registration):
    """CQ-editor re-imports the plugin at every render: the new copy replaces the old function."""
    spec = importlib.util.spec_from_file_location("_plugin_copy", plugin.__file__)
    copy = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(copy)
    assert copy.freeseg_segment is not plugin.freeseg_segment
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert copy.register() is True
    assert cq.Workplane.__dict__["freeseg_segment"] is copy.freeseg_segment
    assert fsq.is_ours(cq.Workplane.freeseg_segment)


def test_foreign_attribute_is_never_overwritten(clean_registration, monkeypatch):
    def foreign(self, *a, **k):
        return "someone else's"

    monkeypatch.setattr(cq.Workplane, "freeseg_segment", foreign)
    with pytest.warns(RuntimeWarning, match="not freeseg_cad's"):
        assert fsq.register() is False
    assert cq.Workplane.freeseg_segment is foreign
    assert fsq.unregister() is False and cq.Workplane.freeseg_segment is foreign
    box = cq.Workplane.box
    with pytest.warns(RuntimeWarning):
        assert fsq.register(name="box") is False  # an attribute CadQuery itself has
    assert cq.Workplane.box is box
    monkeypatch.undo()
    assert fsq.register(name="freeseg_segment_test") is True
    assert fsq.unregister(name="freeseg_segment_test") is True
    assert not hasattr(cq.Workplane, "freeseg_segment_test")


def test_show_segmentation(result):
    calls = []

    def show_object(obj, name=None, options=None):
        calls.append((obj, name, options))

    shown = fsq.show_segmentation(result, show_object, cloud=300, workpiece=True, alpha=0.9)
    names = [c[1] for c in calls]
    assert names == [r.id for r in result.regions] + ["cloud", "workpiece"] == list(shown)
    for (obj, _, opts), r in zip(calls, result.regions, strict=False):
        assert obj is r.face
        assert set(opts) <= CQ_EDITOR_OPTION_KEYS and opts["alpha"] == 0.9
        assert opts["color"] == fsq.colour_of(r.kind)
        assert all(isinstance(c, float) for c in opts["color"])  # CQ-editor reads int tuples as 0..255
    colours = {c[2]["color"] for c in calls[: len(result.regions)]}
    assert len(colours) == len({r.kind for r in result.regions}) >= 2
    cloud = calls[-2][0]
    assert isinstance(cloud, cq.Compound) and 150 <= len(cloud.Vertices()) <= 300
    p = np.array([v.toTuple() for v in cloud.Vertices()])
    assert np.isin(p[:, 0], result.cloud.points[:, 0]).all()
    block = calls[-1][0]
    assert isinstance(block, cq.Solid) and block.isValid() and block.Volume() > 0
    bb, (x0, y0, _), (x1, y1, _) = block.BoundingBox(), result.cloud.points.min(0), result.cloud.points.max(0)
    assert (bb.xmin, bb.ymin, bb.xmax, bb.ymax) == pytest.approx((x0, y0, x1, y1), abs=1e-6)
    assert calls[-1][2] == {"color": fsq.srgb_to_linear(SOLID_COLOUR), "alpha": 0.35}


def test_show_segmentation_hands_over_display_objects(result):
    """mesh=True (the default with CQ-editor's show_object): AIS_Shapes meshed once at one
    deflection fitting the whole part, with their drawer's own absolute deflection."""
    from OCP.AIS import AIS_Shape
    from OCP.Aspect import Aspect_TOD_ABSOLUTE
    from OCP.BRep import BRep_Tool
    from OCP.TopLoc import TopLoc_Location

    calls = []

    def record(obj, name=None, options=None):
        calls.append((obj, name, options))

    shown = fsq.show_segmentation(result, record, workpiece=True, mesh=True)
    names = [r.id for r in result.regions] + ["workpiece"]
    assert [c[1] for c in calls] == names == list(shown)
    u0, u1, v0, v1 = result.surface.domain
    want = fsq.DISPLAY_DEFLECTION * max(u1 - u0, v1 - v0)  # the part's extent (its height is smaller)
    assert fsq.display_deflection_mm([r.face for r in result.regions]) == pytest.approx(want, rel=1e-3)
    for (ais, name, opts), r in zip(calls, result.regions, strict=False):
        assert isinstance(ais, AIS_Shape) and ais.Shape().IsSame(r.face.wrapped)
        d = ais.Attributes()
        assert d.TypeOfDeflection() == Aspect_TOD_ABSOLUTE and d.HasOwnMaximalChordialDeviation()
        assert want <= d.MaximalChordialDeviation() <= 3 * want
        tri = BRep_Tool.Triangulation_s(r.face.wrapped, TopLoc_Location())
        assert tri is not None and tri.NbTriangles() > 0 and tri.Deflection() <= d.MaximalChordialDeviation()
        assert shown[name][0] is r.face and opts["color"] == fsq.colour_of(r.kind)
    assert isinstance(shown["workpiece"][0], cq.Solid)


def test_display_object_refuses_nothing_and_bad_deflections():
    with pytest.raises(ValueError, match="nothing to show"):
        fsq.display_object(cq.Workplane())
    with pytest.raises(TypeError):
        fsq.display_object("a box")
    with pytest.raises(ValueError, match="positive"):
        fsq.display_object(cq.Workplane().box(1, 1, 1), deflection_mm=0.0)
    ais = fsq.display_object(cq.Workplane().box(10, 20, 30))
    assert ais.Attributes().MaximalChordialDeviation() == pytest.approx(0.03)


def test_colours_are_linear_for_cq_editor():
    """CQ-editor makes Quantity_Color(r, g, b, TOC_RGB) (linear) of the option: the plugin hands it
    the linear value of the sRGB kind colour, so the viewer shows the colour of the STEP files."""
    from OCP.Quantity import Quantity_Color, Quantity_TOC_RGB, Quantity_TOC_sRGB

    for kind, srgb in KIND_COLOURS.items():
        lin = fsq.colour_of(kind)
        back = Quantity_Color(*lin, Quantity_TOC_RGB).Values(Quantity_TOC_sRGB)
        assert back == pytest.approx(srgb, abs=2e-3)
    assert len({fsq.colour_of(k) for k in KIND_COLOURS}) == 3
    # IEC 61966-2-1 at a few known points: 0 -> 0, 1 -> 1, sRGB 0.5 -> linear 0.2140
    assert fsq.srgb_to_linear((0.0, 1.0, 0.5)) == pytest.approx((0.0, 1.0, 0.21404), abs=1e-4)


def test_show_segmentation_refuses_bad_input(result):
    with pytest.raises(ValueError, match="opacity"):
        fsq.show_segmentation(result, lambda *a, **k: None, alpha=1.5)
    with pytest.raises(ValueError, match="no regions"):
        fsq.show_segmentation(fs.analyse(result.cloud.points[:400]), lambda *a, **k: None)


# ------------------------------------------------------------------------------------------------
# the module keeper (what lets a second render in CQ-editor import the same libraries again)
# ------------------------------------------------------------------------------------------------
@pytest.fixture
def keeper():
    k = keep.ModuleKeeper()
    saved = dict(sys.modules)
    sys.meta_path.insert(0, k)
    try:
        yield k
    finally:
        sys.meta_path.remove(k)
        for name in set(sys.modules) - set(saved):
            del sys.modules[name]
        sys.modules.update(saved)


def test_keeper_serves_dropped_library_modules(keeper, tmp_path, monkeypatch):
    import numpy.fft  # noqa: F401
    import scipy.spatial  # noqa: F401

    import freeseg_cad.report  # noqa: F401

    (tmp_path / "my_helper_mod.py").write_text("VALUE = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import my_helper_mod  # noqa: F401  (a user's module next to the script)

    keeper.collect()
    assert {"numpy.fft", "scipy.spatial"} <= set(keeper.kept)
    assert "my_helper_mod" not in keeper.kept
    assert not any(n.split(".")[0] in keep.NEVER_KEPT for n in keeper.kept)
    old = {n: sys.modules[n] for n in ("numpy.fft", "scipy.spatial", "my_helper_mod", "freeseg_cad.report")}
    for n in old:  # what CQ-editor's module_manager does after a render
        del sys.modules[n]
    served = keeper.served
    import numpy.fft as fft2
    import scipy.spatial as sp2

    assert fft2 is old["numpy.fft"] and sp2 is old["scipy.spatial"]
    assert fft2.__spec__ is old["numpy.fft"].__spec__  # its own spec given back
    assert keeper.served == served + 2
    import my_helper_mod as mine2

    import freeseg_cad.report as rep2

    assert mine2 is not old["my_helper_mod"]  # user code and freeseg_cad are reloaded
    assert rep2 is not old["freeseg_cad.report"]


def test_install_is_idempotent(monkeypatch):
    monkeypatch.setattr(sys, "meta_path", list(sys.meta_path))
    first = keep.install()
    assert keep.install() is first and keep.installed_keeper() is first
    assert sum(1 for f in sys.meta_path if getattr(f, keep.MARKER, None)) == 1
