"""STEP writer round trips through OpenCascade's own readers (no mocks).

The faces are trimmed sub-faces of a real B-spline surface: a least-squares cubic fit of the
``bumps`` workpiece, cut into four polygons in (u, v) whose neighbours share edges.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as hst

from freeseg_cad.occ.step import (
    KIND_COLOURS,
    SOLID_COLOUR,
    read_step_metadata,
    step_real,
    step_string,
    write_assembly_step,
    write_region_step,
)
from freeseg_cad.occ.surface import face_area, to_face, to_geom_surface
from freeseg_cad.surface import BSplineSurface, basis_matrix
from freeseg_cad.workpieces import workpiece

CHECKER = Path("/work/shared/tools/check_outdir.py")

# (u, v) corners and the four regions (corner indices, counter-clockwise) tiling [0, 100]^2
PTS = [(0, 0), (60, 0), (100, 0), (100, 55), (100, 100), (40, 100), (0, 100), (0, 45), (50, 50)]
POLYS = [[0, 1, 8, 7], [1, 2, 3, 8], [8, 3, 4, 5], [7, 8, 5, 6]]
KINDS = ["convex", "concave", "saddle", "convex"]
N_EDGES = 12  # 8 on the border + 4 inner edges, each inner one shared by two regions

CAM = {
    "region_id": "R01",
    "kind": "convex",
    "tool_type": "ball",
    "tool_diameter_mm": 6.0,
    "spindle_rpm": 11999.999999999998,
    "feed_mm_min": 1250.5,
    "stepover_mm": 0.12345678901234568,
    "scallop_height_mm": 1e-05,
    "depth_of_cut_mm": 0.2,
    "points": 4321,
}


# ------------------------------------------------------------------------------------------------
# fixtures
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def surface() -> BSplineSurface:
    """Least-squares cubic B-spline (12 x 12 poles) of the bumps heights on a 61 x 61 grid."""
    wp = workpiece("bumps")
    deg, n = 3, 12
    t = np.r_[[0.0] * deg, np.linspace(0.0, 100.0, n - deg + 1), [100.0] * deg]
    g = np.linspace(0.0, 100.0, 61)
    B = basis_matrix(t, deg, g)
    X, Y = np.meshgrid(g, g, indexing="ij")
    Z = wp.height(X.ravel(), Y.ravel()).reshape(X.shape)
    Bp = np.linalg.pinv(B)
    return BSplineSurface.from_heights(t, t, deg, deg, Bp @ Z @ Bp.T)


def _sub_faces(surf: BSplineSurface, *, curves3d: bool = True) -> list:
    """One trimmed face per polygon; 2D line edges on the surface, one edge per shared side;
    3D edge curves built at 1e-7 mm (or none with ``curves3d=False``)."""
    import cadquery as cq
    from OCP.BRep import BRep_Builder
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge, BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakeVertex
    from OCP.BRepLib import BRepLib
    from OCP.Geom2d import Geom2d_Line
    from OCP.gp import gp_Dir2d, gp_Pnt, gp_Pnt2d
    from OCP.TopoDS import TopoDS, TopoDS_Wire

    geom = to_geom_surface(surf)
    uv = np.array(PTS, float)
    xyz = surf.evaluate(uv[:, 0], uv[:, 1])
    verts = [BRepBuilderAPI_MakeVertex(gp_Pnt(*map(float, p))).Vertex() for p in xyz]
    edges: dict = {}
    faces = []
    bb = BRep_Builder()
    for poly in POLYS:
        wire = TopoDS_Wire()
        bb.MakeWire(wire)
        for i, j in zip(poly, poly[1:] + poly[:1], strict=True):
            key = (min(i, j), max(i, j))
            if key not in edges:
                a, b = uv[key[0]], uv[key[1]]
                length = float(np.hypot(*(b - a)))
                d = (b - a) / length
                line = Geom2d_Line(gp_Pnt2d(*a), gp_Dir2d(*d))
                mk = BRepBuilderAPI_MakeEdge(line, geom, verts[key[0]], verts[key[1]], 0.0, length)
                edges[key] = mk.Edge()
            e = edges[key]
            bb.Add(wire, e if (i, j) == key else TopoDS.Edge_s(e.Reversed()))
        f = BRepBuilderAPI_MakeFace(geom, wire, True).Face()
        if curves3d:
            BRepLib.BuildCurves3d_s(f, 1e-7)
        faces.append(cq.Face(f))
    return faces


@pytest.fixture(scope="module")
def faces(surface) -> list:
    return _sub_faces(surface)


@pytest.fixture(scope="module")
def region_file(tmp_path_factory, faces) -> Path:
    path = tmp_path_factory.mktemp("step") / "R01.step"
    write_region_step(path, faces[0], name="R01", rgb=KIND_COLOURS["convex"], attributes=CAM)
    return path


@pytest.fixture(scope="module")
def checker():
    if not CHECKER.exists():
        pytest.skip(f"{CHECKER} is not there")
    spec = importlib.util.spec_from_file_location("check_outdir", CHECKER)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _valid(shape) -> bool:
    from OCP.BRepCheck import BRepCheck_Analyzer

    return BRepCheck_Analyzer(getattr(shape, "wrapped", shape)).IsValid()


def _read_plain(path: Path, surfacecurve_mode: int = 0):
    """The file through STEPControl_Reader, then ShapeFix_Shape; ``read.surfacecurve.mode = -3``
    drops the file's p-curves and makes the reader project the 3D curves anew."""
    from OCP.Interface import Interface_Static
    from OCP.ShapeFix import ShapeFix_Shape
    from OCP.STEPControl import STEPControl_Reader

    saved = Interface_Static.IVal_s("read.surfacecurve.mode")
    try:
        Interface_Static.SetIVal_s("read.surfacecurve.mode", surfacecurve_mode)
        r = STEPControl_Reader()
        assert r.ReadFile(str(path)) == 1
        r.TransferRoots()
        shape = r.OneShape()
    finally:
        Interface_Static.SetIVal_s("read.surfacecurve.mode", saved)
    fix = ShapeFix_Shape(shape)
    fix.Perform()
    return shape, fix.Shape()


def _sub(shape, kind: str) -> list:
    from OCP import TopAbs
    from OCP.TopExp import TopExp
    from OCP.TopTools import TopTools_IndexedMapOfShape

    m = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, getattr(TopAbs, f"TopAbs_{kind}"), m)
    return [m.FindKey(i) for i in range(1, m.Extent() + 1)]


# ------------------------------------------------------------------------------------------------
# Part 21 literals
# ------------------------------------------------------------------------------------------------
def test_step_string_escapes_quotes_backslashes_and_non_ascii():
    assert step_string("R01") == "'R01'"
    assert step_string("it's") == "'it''s'"
    assert step_string("a\\b") == "'a\\\\b'"
    assert step_string("Ø 2") == "'\\X2\\00D8\\X0\\ 2'"
    assert step_string("üé") == "'\\X2\\00FC00E9\\X0\\'"
    assert step_string("\U0001f600") == "'\\X4\\0001F600\\X0\\'"
    assert step_string("a\nb") == "'a\\X2\\000A\\X0\\b'"


@given(hst.floats(allow_nan=False, allow_infinity=False))
def test_step_real_reads_back_as_the_same_double(x):
    s = step_real(x)
    mantissa = s.split("E")[0]
    assert "." in mantissa and "e" not in s
    assert float(s) == x


def test_step_real_refuses_non_finite():
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError):
            step_real(bad)


# ------------------------------------------------------------------------------------------------
# region files
# ------------------------------------------------------------------------------------------------
def test_region_round_trip_names_colour_attributes(region_file):
    m = read_step_metadata(region_file)
    assert m.names.count("R01") == 2  # the product and its face
    assert set(m.names) == {"R01"}
    assert m.n_coloured_labels == 1
    assert m.colours["R01"] == pytest.approx(KIND_COLOURS["convex"], abs=1e-6)
    assert set(m.attributes) == set(CAM)
    for key, value in CAM.items():
        got = m.attributes[key]
        assert type(got) is type(value), key
        assert got == value, key  # reals bit-exact, not approximately
    assert list(m.named_faces) == ["R01"]


def test_region_entities_follow_the_cax_if_structure(region_file):
    text = region_file.read_text()
    for entity in (
        "PROPERTY_DEFINITION(",
        "GENERAL_PROPERTY(",
        "GENERAL_PROPERTY_ASSOCIATION(",
        "PROPERTY_DEFINITION_REPRESENTATION(",
    ):
        assert text.count(entity) == len(CAM), entity
    assert text.count("REAL_REPRESENTATION_ITEM(") == 6
    assert text.count("INTEGER_REPRESENTATION_ITEM(") == 1
    assert text.count("DESCRIPTIVE_REPRESENTATION_ITEM(") == 3
    assert "SI_UNIT(.MILLI.,.METRE.)" in text
    assert "AP242" in text.split("ENDSEC;")[0]
    assert text.count("PRODUCT(") == 1 and text.count("ADVANCED_FACE(") == 1
    assert "ADVANCED_FACE('R01'" in text


def test_region_face_valid_with_same_area(region_file, faces):
    want = face_area(faces[0])
    m = read_step_metadata(region_file)
    assert len(m.faces) == 1
    assert _valid(m.faces[0])
    assert face_area(m.faces[0]) == pytest.approx(want, rel=1e-6)
    for mode in (0, -3):
        shape, fixed = _read_plain(region_file, mode)
        assert len(_sub(shape, "FACE")) == 1
        assert _valid(shape) and _valid(fixed)
        assert face_area(shape) == pytest.approx(want, rel=1e-6)
        assert face_area(fixed) == pytest.approx(want, rel=1e-6)


def test_region_through_check_outdir_readers(region_file, faces, checker):
    names, meta, colours = checker._step_meta(region_file, tuple(CAM))
    assert "R01" in names and colours >= 1
    assert meta == CAM
    shape, got = checker._read_step_face(region_file)
    assert len(got) == 1 and _valid(got[0])
    assert checker._area(got[0]) == pytest.approx(face_area(faces[0]), rel=1e-6)


def test_many_attributes_with_odd_strings(tmp_path, faces, checker):
    attrs = {
        "region_id": "R02",
        "kind": "concave",
        "quote": 'say "hi"',
        "apostrophe": "it's a ''double''",
        "backslash": "C:\\tools\\ball\\6mm",
        "diameter_sign": "Ø6 ball",
        "accents": "Fräser für Stahl, réglage à 5°",
        "emoji": "ok \U0001f600",
        "semicolon": "a;b);#5 = X('",
        "empty": "",
        "tiny_mm": 5e-324,
        "negative": -12,
    }
    assert len(attrs) == 12
    path = tmp_path / "R02.step"
    write_region_step(path, faces[1], name="R02", rgb=KIND_COLOURS["concave"], attributes=attrs)
    text = path.read_text(encoding="ascii")  # escaped: plain ASCII
    assert "\\X2\\00D8\\X0\\6 ball" in text and "'it''s a ''''double'''''" in text
    m = read_step_metadata(path)
    assert m.attributes == attrs
    assert all(type(m.attributes[k]) is type(v) for k, v in attrs.items())
    # OpenCascade 7.9's NamedData holds non-ASCII text as UTF-8 bytes widened to code units
    # (read_step_metadata undoes that); ASCII values come through the checker unchanged
    _, meta, _ = checker._step_meta(path, tuple(attrs))
    for k, v in attrs.items():
        assert meta[k] == (v.encode("utf-8").decode("latin-1") if isinstance(v, str) else v), k


def test_non_ascii_names_are_escaped_and_read_back(tmp_path, faces):
    path = tmp_path / "r.step"
    write_region_step(path, faces[0], name="Ø-région", rgb=(1.0, 0.0, 0.0), attributes={"clé": "Ø"})
    text = path.read_bytes().decode("ascii")  # OpenCascade wrote the name raw; now escaped
    assert "PRODUCT('\\X2\\00D8\\X0\\-r\\X2\\00E9\\X0\\gion'" in text
    m = read_step_metadata(path)
    assert set(m.names) == {"Ø-région"} and m.attributes == {"clé": "Ø"}


def test_missing_3d_curves_are_built(tmp_path, surface):
    from OCP.ShapeAnalysis import ShapeAnalysis_Edge
    from OCP.TopoDS import TopoDS

    bare = _sub_faces(surface, curves3d=False)[2]
    assert not any(ShapeAnalysis_Edge().HasCurve3d(TopoDS.Edge_s(e)) for e in _sub(bare.wrapped, "EDGE"))
    path = tmp_path / "R03.step"
    write_region_step(path, bare, name="R03", rgb=KIND_COLOURS["saddle"], attributes={"n": 1})
    shape, fixed = _read_plain(path, -3)
    assert _valid(shape) and _valid(fixed)
    assert face_area(shape) == pytest.approx(face_area(bare), rel=1e-6)


def test_bad_arguments_raise_and_write_nothing(tmp_path, faces):
    path = tmp_path / "bad.step"
    cases = [
        dict(name="", rgb=(0, 0, 1), attributes={}),
        dict(name="R01", rgb=(0, 0, 2), attributes={}),
        dict(name="R01", rgb=(0, 0), attributes={}),
        dict(name="R01", rgb=(0, 0, 1), attributes={"x": math.nan}),
        dict(name="R01", rgb=(0, 0, 1), attributes={"x": 2**40}),
        dict(name="R01", rgb=(0, 0, 1), attributes={"": 1.0}),
    ]
    for kw in cases:
        with pytest.raises(ValueError):
            write_region_step(path, faces[0], **kw)
    for bad in (True, None, [1.0]):
        with pytest.raises(TypeError):
            write_region_step(path, faces[0], name="R01", rgb=(0, 0, 1), attributes={"x": bad})
    with pytest.raises(TypeError):
        write_region_step(path, None, name="R01", rgb=(0, 0, 1), attributes={})
    assert list(tmp_path.iterdir()) == []


def test_numpy_scalars_are_accepted(tmp_path, faces):
    path = tmp_path / "R03.step"
    attrs = {"a_mm": np.float64(0.1), "n": np.int64(3), "f": np.float32(0.5)}
    write_region_step(path, faces[2], name="R03", rgb=KIND_COLOURS["saddle"], attributes=attrs)
    got = read_step_metadata(path).attributes
    assert got == {"a_mm": 0.1, "n": 3, "f": 0.5}
    assert type(got["n"]) is int and type(got["a_mm"]) is float


def test_writer_statics_are_restored(tmp_path, faces):
    from OCP.Interface import Interface_Static

    Interface_Static.SetIVal_s("write.stepcaf.subshapes.name", 0)
    write_region_step(tmp_path / "R04.step", faces[3], name="R04", rgb=(0.1, 0.2, 0.3), attributes={})
    assert Interface_Static.IVal_s("write.stepcaf.subshapes.name") == 0
    assert "ADVANCED_FACE('R04'" in (tmp_path / "R04.step").read_text()


# ------------------------------------------------------------------------------------------------
# assembly
# ------------------------------------------------------------------------------------------------
def _parts(faces):
    return [(f"R{i + 1:02d}", f, KIND_COLOURS[k]) for i, (f, k) in enumerate(zip(faces, KINDS, strict=True))]


def test_assembly_names_colours_and_shared_edges(tmp_path, faces, surface, checker):
    path = tmp_path / "assembly.step"
    write_assembly_step(path, _parts(faces), name="bumps")
    m = read_step_metadata(path)
    assert set(m.names) == {"bumps", "R01", "R02", "R03", "R04"}
    for n, f, rgb in _parts(faces):
        assert m.colours[n] == pytest.approx(rgb, abs=1e-6)
        assert face_area(m.named_faces[n]) == pytest.approx(face_area(f), rel=1e-6)
        assert _valid(m.named_faces[n])
    assert len(m.faces) == 4
    assert sum(face_area(f) for f in m.faces) == pytest.approx(face_area(to_face(surface)), rel=1e-6)
    # one topology: the inner edges are written once and shared again after reading
    shape, fixed = _read_plain(path, -3)
    assert len(_sub(shape, "FACE")) == 4 and len(_sub(shape, "EDGE")) == N_EDGES
    assert _valid(fixed)
    names, _, colours = checker._step_meta(path)
    assert {"R01", "R02", "R03", "R04"} <= set(names)
    assert colours >= len(set(KINDS))


def _block_with_split_top(surface, faces):
    """A solid: the surface swept 20 mm down, its top face split along the regions' inner edges
    (so its top faces are copies of the region faces, not the same faces)."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepFeat import BRepFeat_SplitShape
    from OCP.BRepPrimAPI import BRepPrimAPI_MakePrism
    from OCP.gp import gp_Vec
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS, TopoDS_Shell
    from OCP.TopTools import TopTools_IndexedDataMapOfShapeListOfShape

    whole = to_face(surface).wrapped
    prism = BRepPrimAPI_MakePrism(whole, gp_Vec(0, 0, -20)).Shape()
    top = next(TopoDS.Face_s(f) for f in _sub(prism, "FACE") if f.IsSame(whole))
    shell = TopoDS_Shell()
    bb = BRep_Builder()
    bb.MakeShell(shell)
    for f in faces:
        bb.Add(shell, f.wrapped)
    ancestors = TopTools_IndexedDataMapOfShapeListOfShape()
    TopExp.MapShapesAndAncestors_s(shell, TopAbs_EDGE, TopAbs_FACE, ancestors)
    split = BRepFeat_SplitShape(prism)
    for i in range(1, ancestors.Extent() + 1):
        if ancestors.FindFromIndex(i).Size() == 2:
            split.Add(TopoDS.Edge_s(ancestors.FindKey(i)), top)
    split.Build()
    return split.Shape()


def test_assembly_with_solid_names_its_top_faces(tmp_path, faces, surface):
    solid = _block_with_split_top(surface, faces)
    assert _valid(solid) and len(_sub(solid, "FACE")) == 9
    path = tmp_path / "assembly.step"
    write_assembly_step(path, _parts(faces), solid=("workpiece", solid, SOLID_COLOUR), name="bumps")
    m = read_step_metadata(path)
    assert {"bumps", "workpiece", "R01", "R02", "R03", "R04"} == set(m.names)
    assert m.colours["workpiece"] == pytest.approx(SOLID_COLOUR, abs=1e-6)
    for n, f, rgb in _parts(faces):
        assert m.colours[n] == pytest.approx(rgb, abs=1e-6)
        assert face_area(m.named_faces[n]) == pytest.approx(face_area(f), rel=1e-6)  # the right face
    assert len(m.faces) == 9  # no separate copies: the regions are the solid's own faces
    text = path.read_text()
    assert text.count("MANIFOLD_SOLID_BREP(") == 1 and text.count("ADVANCED_FACE(") == 9
    shape, fixed = _read_plain(path)
    assert len(_sub(shape, "SOLID")) == 1 and _valid(shape) and _valid(fixed)


def test_assembly_faces_off_the_solid_become_components(tmp_path, faces, surface):
    """A solid whose faces are not the regions (here the unsplit block): every region is its own
    named, coloured component beside the solid."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakePrism
    from OCP.gp import gp_Vec

    block = BRepPrimAPI_MakePrism(to_face(surface).wrapped, gp_Vec(0, 0, -20)).Shape()
    path = tmp_path / "assembly.step"
    write_assembly_step(path, _parts(faces), solid=("block", block, SOLID_COLOUR))
    m = read_step_metadata(path)
    assert {"freeseg", "block", "R01", "R02", "R03", "R04"} == set(m.names)
    assert len(m.faces) == 6 + 4
    for n, f, rgb in _parts(faces):
        assert m.colours[n] == pytest.approx(rgb, abs=1e-6)
        assert face_area(m.named_faces[n]) == pytest.approx(face_area(f), rel=1e-6)


def test_assembly_refuses_repeated_names(tmp_path, faces):
    parts = _parts(faces)
    parts[1] = ("R01", parts[1][1], parts[1][2])
    with pytest.raises(ValueError, match="repeat"):
        write_assembly_step(tmp_path / "a.step", parts)
    assert not (tmp_path / "a.step").exists()


def test_largest_entity_id_with_and_without_opencascade_numbering():
    from freeseg_cad.occ.step import _data_section, _max_entity_id

    head = "ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n"
    seq = head + "".join(f"#{i} = CARTESIAN_POINT('',(0.,0.,{i}.));\n" for i in range(1, 51)) + "ENDSEC;\n"
    assert _max_entity_id(seq, *_data_section(seq)) == 50
    # ids out of order, a gap, and a wrapped line that starts with a reference: every id is read
    odd = head + "#7 = A(#1,\n#2);\n#90 = B();\n#3 = C();\nENDSEC;\n"
    assert _max_entity_id(odd, *_data_section(odd)) == 90
