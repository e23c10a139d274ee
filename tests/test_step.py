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
    AssemblyPart,
    read_step_metadata,
    region_attributes,
    step_real,
    step_string,
    write_assembly_step,
    write_boundaries_step,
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
    assert set(m.names) == {"R01", "R01_boundary"}  # and the face's (outer) wire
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
    assert set(m.names) == {"Ø-région", "Ø-région_boundary"} and m.attributes == {"clé": "Ø"}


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
# region attributes
# ------------------------------------------------------------------------------------------------
def test_region_attributes_types_and_omissions():
    cam = {
        "tool_type": "ball",
        "tool_diameter_mm": np.float64(6.0),
        "flutes": 2.0,
        "tool_number": np.float64(7),
        "spindle_rpm": 12000.0,
        "rest_ball_radius_mm": None,
        "baselines": [1, 2],
        "points": np.int64(5),
        "climb": True,
    }
    a = region_attributes("R03", "saddle", cam)
    assert list(a) == [
        "region_id",
        "kind",
        "tool_type",
        "tool_diameter_mm",
        "flutes",
        "tool_number",
        "spindle_rpm",
        "rest_ball_radius_mm",
        "points",
        "climb",
    ]
    assert a["rest_ball_radius_mm"] == "None" and "baselines" not in a
    assert a["flutes"] == 2 and type(a["flutes"]) is int and type(a["tool_number"]) is int
    assert type(a["tool_diameter_mm"]) is float and type(a["spindle_rpm"]) is float and a["climb"] == 1
    assert region_attributes("R01", "convex") == {"region_id": "R01", "kind": "convex"}
    with pytest.raises(ValueError, match="flutes"):
        region_attributes("R01", "convex", {"flutes": 2.5})


def test_integers_are_written_as_integers(tmp_path, faces):
    """flutes and tool_number come from the CAM plan as floats; the file holds INTEGERs."""
    attrs = region_attributes("R01", "convex", {"flutes": 2.0, "tool_number": 3.0, "feed_mm_min": 800.0})
    path = tmp_path / "R01.step"
    write_region_step(path, faces[0], name="R01", rgb=KIND_COLOURS["convex"], attributes=attrs)
    text = path.read_text()
    assert "INTEGER_REPRESENTATION_ITEM('flutes',2);" in text
    assert "INTEGER_REPRESENTATION_ITEM('tool_number',3);" in text
    got = read_step_metadata(path).attributes
    assert got["flutes"] == 2 and type(got["flutes"]) is int and type(got["feed_mm_min"]) is float


# ------------------------------------------------------------------------------------------------
# assembly
# ------------------------------------------------------------------------------------------------
def _parts(faces, **cam):
    ids = [f"R{i + 1:02d}" for i in range(len(faces))]
    return [
        AssemblyPart(n, f, KIND_COLOURS[k], region_attributes(n, k, {**CAM_PLAN, **cam}))
        for n, f, k in zip(ids, faces, KINDS, strict=True)
    ]


CAM_PLAN = {
    "tool_type": "ball",
    "tool_diameter_mm": 4.0,
    "spindle_rpm": 15000.0,
    "feed_mm_min": 960.0,
    "stepover_mm": 0.71,
    "scallop_height_mm": 0.05,
    "depth_of_cut_mm": 0.2,
    "tool_id": "D4",
    "tool_number": 4.0,
    "flutes": 2.0,
}


def _xcaf_tree(path: Path):
    """The file through a plain STEPCAFControl_Reader: (top names, [(instance, product, face names,
    colour of the face)] per component), walking the assembly structure, not only the names."""
    from OCP.Interface import Interface_Static
    from OCP.Quantity import Quantity_Color, Quantity_TOC_sRGB
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDF import TDF_ChildIterator, TDF_Label, TDF_LabelSequence
    from OCP.TDocStd import TDocStd_Document
    from OCP.XCAFDoc import XCAFDoc_ColorSurf, XCAFDoc_ColorTool, XCAFDoc_DocumentTool, XCAFDoc_ShapeTool

    def name(lab):  # IsAttribute first: FindAttribute of a missing attribute crashed through OCP
        if not lab.IsAttribute(TDataStd_Name.GetID_s()):
            return None
        a = TDataStd_Name()
        lab.FindAttribute(TDataStd_Name.GetID_s(), a)
        return a.Get().ToExtString()

    r = STEPCAFControl_Reader()
    r.SetNameMode(True)
    r.SetColorMode(True)
    saved = Interface_Static.IVal_s("read.stepcaf.subshapes.name")
    Interface_Static.SetIVal_s("read.stepcaf.subshapes.name", 1)  # names of faces and wires too
    try:
        assert r.ReadFile(str(path)) == 1
        doc = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
        assert r.Transfer(doc)
    finally:
        Interface_Static.SetIVal_s("read.stepcaf.subshapes.name", saved)
    st = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    free = TDF_LabelSequence()
    st.GetFreeShapes(free)
    tops = [free.Value(i) for i in range(1, free.Length() + 1)]
    comps = []
    for top in tops:
        assert XCAFDoc_ShapeTool.IsAssembly_s(top)
        seq = TDF_LabelSequence()
        XCAFDoc_ShapeTool.GetComponents_s(top, seq, False)
        for i in range(1, seq.Length() + 1):
            inst = seq.Value(i)
            part = TDF_Label()
            assert XCAFDoc_ShapeTool.GetReferredShape_s(inst, part)
            subs, colours = [], {}
            it = TDF_ChildIterator(part, False)
            while it.More():
                sub = it.Value()
                subs.append(name(sub))
                c = Quantity_Color()
                if XCAFDoc_ColorTool.GetColor_s(sub, XCAFDoc_ColorSurf, c):
                    colours[name(sub)] = c.Values(Quantity_TOC_sRGB)
                it.Next()
            comps.append((name(inst), name(part), subs, colours, XCAFDoc_ShapeTool.GetShape_s(part)))
    return [name(t) for t in tops], comps


def test_assembly_is_one_named_coloured_component_per_region(tmp_path, faces, surface, checker):
    path = tmp_path / "assembly.step"
    parts = _parts(faces)
    write_assembly_step(path, parts, name="bumps")
    tops, comps = _xcaf_tree(path)
    assert tops == ["bumps"] and len(comps) == 4
    for p, (inst, prod, subs, colours, shape) in zip(parts, comps, strict=True):
        assert inst == prod == p.name
        assert subs == [p.name, f"{p.name}_boundary"]  # the face, its outer wire
        assert colours[p.name] == pytest.approx(p.rgb, abs=1e-6)
        assert face_area(shape) == pytest.approx(face_area(p.face), rel=1e-6)
    m = read_step_metadata(path)
    assert set(m.attributes_by_name) == {p.name for p in parts}
    for p in parts:
        got = m.attributes_by_name[p.name]
        assert got == p.attributes and all(type(got[k]) is type(v) for k, v in p.attributes.items())
        assert type(got["flutes"]) is int and got["region_id"] == p.name
    # what check_outdir.py metadata reads: every region named, the kinds' colours
    names, meta, colours = checker._step_meta(path, tuple(CAM_PLAN))
    assert {"R01", "R02", "R03", "R04"} <= set(names) and colours >= 3
    # re-imported as plain STEP: the four faces, valid, areas as written, tiling the surface
    for mode in (0, -3):
        shape, fixed = _read_plain(path, mode)
        got = _sub(shape, "FACE")
        assert len(got) == 4 and all(_valid(f) for f in got) and _valid(fixed)
        want = sorted(face_area(f) for f in faces)
        assert sorted(face_area(f) for f in got) == pytest.approx(want, rel=1e-6)
    assert sum(face_area(f) for f in m.faces) == pytest.approx(face_area(to_face(surface)), rel=1e-6)
    text = path.read_text()
    assert text.count("NEXT_ASSEMBLY_USAGE_OCCURRENCE(") == 4 and text.count("PRODUCT(") == 5
    assert text.count("PROPERTY_DEFINITION(") == 4 * len(parts[0].attributes)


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


def test_assembly_with_solid_has_the_block_as_its_own_product(tmp_path, faces, surface):
    solid = _block_with_split_top(surface, faces)
    assert _valid(solid) and len(_sub(solid, "FACE")) == 9
    path = tmp_path / "assembly.step"
    parts = _parts(faces)
    write_assembly_step(path, parts, solid=("workpiece", solid, SOLID_COLOUR), name="bumps")
    tops, comps = _xcaf_tree(path)
    assert tops == ["bumps"] and [c[1] for c in comps] == ["workpiece", "R01", "R02", "R03", "R04"]
    block = comps[0]
    assert len(_sub(block[4], "SOLID")) == 1 and _valid(block[4])
    assert block[2] == ["R01", "R02", "R03", "R04"]  # its top faces, named and coloured as the regions
    m = read_step_metadata(path)
    assert m.colours["workpiece"] == pytest.approx(SOLID_COLOUR, abs=1e-6)
    assert set(m.attributes_by_name) == {"R01", "R02", "R03", "R04"}
    assert len(m.faces) == 9 + 4
    shape, fixed = _read_plain(path)
    assert len(_sub(shape, "SOLID")) == 1 and _valid(shape) and _valid(fixed)


def test_assembly_with_a_solid_sharing_the_region_faces(tmp_path, faces, surface):
    """A workpiece shape holding the very region faces (freeseg's block_solid keeps the faces it
    need not change: 10 of 14 on the paper sample): every component keeps its colour (a face
    shared with the block lost it; FreeCAD showed those regions grey), and the block names its own."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from OCP.gp import gp_Pnt
    from OCP.TopoDS import TopoDS_Compound

    b = BRep_Builder()
    block = TopoDS_Compound()
    b.MakeCompound(block)
    for f in faces:
        b.Add(block, f.wrapped)
    b.Add(block, BRepPrimAPI_MakeBox(gp_Pnt(0, 0, -30), 100.0, 100.0, 10.0).Shape())
    path = tmp_path / "assembly.step"
    parts = _parts(faces)
    write_assembly_step(path, parts, solid=("workpiece", block, SOLID_COLOUR))
    _, comps = _xcaf_tree(path)
    assert [c[1] for c in comps] == ["workpiece", "R01", "R02", "R03", "R04"]
    assert [n for n in comps[0][2] if n] == ["R01", "R02", "R03", "R04"]  # (and the box, unnamed)
    for p, (_, _, _, colours, shape) in zip(parts, comps[1:], strict=True):
        assert colours[p.name] == pytest.approx(p.rgb, abs=1e-6), p.name
        assert face_area(shape) == pytest.approx(face_area(p.face), rel=1e-6)
    named = [(n, c) for n, c in comps[0][3].items() if n]
    for (n, colour), p in zip(named, parts, strict=True):
        assert n == p.name and colour == pytest.approx(p.rgb, abs=1e-6)


def test_assembly_written_twice_is_the_same_file(tmp_path, faces, surface):
    """OpenCascade writes component colours in hash-map order and numbers occurrences from a
    process-wide counter; the writer puts both in content order (two writes: one DATA section)."""
    solid = _block_with_split_top(surface, faces)

    def data(p):
        text = p.read_text()
        return text[text.index("\nDATA;") :]

    for kw in ({}, {"solid": ("workpiece", solid, SOLID_COLOUR)}):
        a, b = tmp_path / "a.step", tmp_path / "b.step"
        write_assembly_step(a, _parts(faces), **kw)
        write_assembly_step(b, _parts(faces), **kw)
        assert data(a) == data(b)
        assert "NEXT_ASSEMBLY_USAGE_OCCURRENCE('1','" in data(a)


def test_assembly_refuses_repeated_names(tmp_path, faces):
    parts = _parts(faces)
    parts[1] = parts[1]._replace(name="R01")
    with pytest.raises(ValueError, match="repeat"):
        write_assembly_step(tmp_path / "a.step", parts)
    with pytest.raises(ValueError, match="repeat"):
        write_assembly_step(tmp_path / "a.step", _parts(faces), name="R02")
    assert not (tmp_path / "a.step").exists()


def test_plain_tuples_are_parts_without_attributes(tmp_path, faces):
    path = tmp_path / "a.step"
    write_assembly_step(path, [(p.name, p.face, p.rgb) for p in _parts(faces)])
    m = read_step_metadata(path)
    assert m.attributes == {} and {"freeseg", "R01", "R04_boundary"} <= set(m.names)


# ------------------------------------------------------------------------------------------------
# boundary wires
# ------------------------------------------------------------------------------------------------
def _face_with_hole(surf: BSplineSurface):
    """The whole surface with a square hole (30..50 x 40..70 in uv): an outer and an inner wire."""
    import cadquery as cq
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge, BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakeWire
    from OCP.BRepLib import BRepLib
    from OCP.Geom2d import Geom2d_Line
    from OCP.gp import gp_Dir2d, gp_Pnt2d

    geom = to_geom_surface(surf)
    hole = [(30.0, 40.0), (30.0, 70.0), (50.0, 70.0), (50.0, 40.0)]  # clockwise: the region on the left
    mw = BRepBuilderAPI_MakeWire()
    for a, b in zip(hole, hole[1:] + hole[:1], strict=True):
        d = np.subtract(b, a)
        n = float(np.hypot(*d))
        mw.Add(BRepBuilderAPI_MakeEdge(Geom2d_Line(gp_Pnt2d(*a), gp_Dir2d(*(d / n))), geom, 0.0, n).Edge())
    mf = BRepBuilderAPI_MakeFace(geom, 1e-7)  # the natural bounds; the hole's pcurves on the same surface
    mf.Add(mw.Wire())
    f = mf.Face()
    BRepLib.BuildCurves3d_s(f, 1e-7)
    return cq.Face(f)


def _on_face(edge_or_wire, face, n: int = 25) -> float:
    """Largest distance (mm) from points along the edges to the face's surface (inside its domain)."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.GeomAPI import GeomAPI_ProjectPointOnSurf
    from OCP.TopoDS import TopoDS

    geom = BRep_Tool.Surface_s(getattr(face, "wrapped", face))
    worst = 0.0
    for e in _sub(edge_or_wire, "EDGE"):
        c = BRepAdaptor_Curve(TopoDS.Edge_s(e))
        for t in np.linspace(c.FirstParameter(), c.LastParameter(), n):
            proj = GeomAPI_ProjectPointOnSurf(c.Value(float(t)), geom)
            worst = max(worst, proj.LowerDistance())
    return worst


def _length(shape) -> float:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    g = GProp_GProps()
    BRepGProp.LinearProperties_s(shape, g)
    return g.Mass()


def test_region_file_names_its_outer_and_inner_wires(tmp_path, surface):
    from OCP.BRep import BRep_Tool

    holed = _face_with_hole(surface)
    assert _valid(holed) and face_area(holed) < face_area(to_face(surface)) - 500
    path = tmp_path / "R05.step"
    write_region_step(path, holed, name="R05", rgb=KIND_COLOURS["saddle"], attributes={"region_id": "R05"})
    assert "EDGE_LOOP('R05_boundary'" in path.read_text()
    m = read_step_metadata(path)
    assert set(m.names) == {"R05", "R05_boundary", "R05_boundary_hole1"}
    (face,) = m.faces
    outer, inner = m.shapes_by_name["R05_boundary"][0], m.shapes_by_name["R05_boundary_hole1"][0]
    for wire, length in ((outer, 400.0), (inner, 100.0)):
        assert wire.ShapeType().name == "TopAbs_WIRE" and BRep_Tool.IsClosed_s(wire)
        assert _on_face(wire, face) < 1e-6
        assert _length(wire) > length  # the xy perimeter; the curves climb over the bumps
    assert _length(outer) == pytest.approx(_length(_sub(to_face(surface).wrapped, "WIRE")[0]), rel=1e-6)
    assert face_area(face) == pytest.approx(face_area(holed), rel=1e-6)


def test_boundaries_file_holds_one_named_curve_set_per_region(tmp_path, faces, surface, checker):
    from OCP.BRep import BRep_Tool
    from OCP.ShapeAnalysis import ShapeAnalysis_FreeBounds
    from OCP.TopTools import TopTools_HSequenceOfShape

    holed = _face_with_hole(surface)
    parts = [
        AssemblyPart("R01", faces[0], KIND_COLOURS["convex"], {"region_id": "R01", "kind": "convex"}),
        AssemblyPart("R02", holed, KIND_COLOURS["saddle"], {"region_id": "R02", "kind": "saddle"}),
    ]
    path = tmp_path / "boundaries.step"
    write_boundaries_step(path, parts)
    text = path.read_text()
    assert "ADVANCED_FACE(" not in text
    sets = ["R01_boundary", "R02_boundary", "R02_boundary_hole1"]  # one named curve set per wire
    assert [ln.split("'")[1] for ln in text.splitlines() if "GEOMETRIC_CURVE_SET(" in ln] == sets
    tops, comps = _xcaf_tree(path)
    assert tops == ["boundaries"]
    assert [(c[0], c[1]) for c in comps] == [("R01_boundary",) * 2, ("R02_boundary",) * 2]
    m = read_step_metadata(path)
    assert m.colours["R01_boundary"] == pytest.approx(KIND_COLOURS["convex"], abs=1e-6)
    assert m.n_coloured_labels == 3  # a curve colour per wire (R02's on its wires' unnamed labels)
    assert m.attributes_by_name["R02_boundary"] == {"region_id": "R02", "kind": "saddle"}
    for (_, _, _, _, shape), p, n_wires in zip(comps, parts, (1, 2), strict=True):
        edges = TopTools_HSequenceOfShape()
        for e in _sub(shape, "EDGE"):
            edges.Append(e)
        wires = TopTools_HSequenceOfShape()
        ShapeAnalysis_FreeBounds.ConnectEdgesToWires_s(edges, 1e-6, False, wires)
        got = [wires.Value(i) for i in range(1, wires.Length() + 1)]
        assert len(got) == n_wires and all(BRep_Tool.IsClosed_s(w) for w in got)  # closed chains
        assert _on_face(shape, p.face) < 1e-6  # on the region's surface
        want = sorted(_length(w) for w in _sub(p.face.wrapped, "WIRE"))
        assert sorted(_length(w) for w in got) == pytest.approx(want, rel=1e-7)
    names, _, colours = checker._step_meta(path)
    assert {"R01_boundary", "R02_boundary"} <= set(names) and colours >= 2


# ------------------------------------------------------------------------------------------------
# Part 21 index
# ------------------------------------------------------------------------------------------------
def test_entity_index_with_and_without_opencascade_numbering():
    from freeseg_cad.occ.part21 import Part21Index

    head = "ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n"
    seq = head + "".join(f"#{i} = CARTESIAN_POINT('',(0.,0.,{i}.));\n" for i in range(1, 50001)) + "ENDSEC;\n"
    idx = Part21Index(seq)
    assert idx.max_id == 50000 and idx.sequential
    for i in (1, 2, 777, 25000, 49999, 50000):
        assert idx.body(i) == f"CARTESIAN_POINT('',(0.,0.,{i}.))"
    assert idx.body(50001) == ""
    # ids out of order, a gap, and a wrapped line that starts with a reference: every id is read
    odd = head + "#7 = A(#1,\n#2);\n#90 = B('x;y');\n#3 = C();\nENDSEC;\n"
    idx = Part21Index(odd)
    assert idx.max_id == 90 and not idx.sequential
    assert idx.body(90) == "B('x;y')" and idx.body(3) == "C()" and idx.body(7) == "A(#1,\n#2)"
    assert idx.of_type("B") == [(90, "B('x;y')")] and idx.of_type("A") == [(7, "A(#1,\n#2)")]


# ------------------------------------------------------------------------------------------------
# a second reader: FreeCAD (Debian's freecad, OpenCascade 7.6)
# ------------------------------------------------------------------------------------------------
_FREECAD_SCRIPT = r"""
import json, os, FreeCAD
# FreeCAD's default ("Enable STEP Compound merge") merges every STEP file into one object
prefs = FreeCAD.ParamGet("User parameter:BaseApp/Preferences/Mod/Import/hSTEP")
prefs.SetBool("ReadShapeCompoundMode", False)
gui = FreeCAD.GuiUp
if gui:
    import ImportGui as importer
else:
    import Import as importer
doc = FreeCAD.newDocument()
importer.insert(os.environ["FREESEG_STEP"], doc.Name)
out = []
for o in doc.Objects:
    sh = getattr(o, "Shape", None)
    vo = getattr(o, "ViewObject", None) if gui else None
    dc = getattr(vo, "DiffuseColor", None) if vo is not None else None
    out.append({"label": o.Label, "type": o.TypeId, "parents": [p.Label for p in o.InList],
                "shape": sh.ShapeType if sh is not None and not sh.isNull() else None,
                "faces": len(sh.Faces) if sh is not None else 0,
                "valid": bool(sh.isValid()) if sh is not None and not sh.isNull() else None,
                "area": sh.Area if sh is not None and not sh.isNull() else None,
                "colours": sorted({tuple(c[:3]) for c in dc}) if dc else None})
with open(os.environ["FREESEG_OUT"], "w") as f:
    json.dump({"gui": bool(gui), "objects": out}, f)
os._exit(0)
"""


def _freecad(path: Path, tmp: Path) -> dict:
    """FreeCAD's import of a STEP file: ImportGui under xvfb-run where there is one (names, colours),
    else headless ``freecadcmd`` (names); skipped without FreeCAD."""
    import shutil
    import subprocess

    script, out = tmp / "fc_import.py", tmp / "fc_out.json"
    script.write_text(_FREECAD_SCRIPT)
    env = {
        "HOME": str(tmp),
        "PATH": "/usr/bin:/bin",
        "LANG": "C.UTF-8",
        "QTWEBENGINE_DISABLE_SANDBOX": "1",
        "FREESEG_STEP": str(path),
        "FREESEG_OUT": str(out),
    }
    if shutil.which("freecad") and shutil.which("xvfb-run"):
        cmd = ["xvfb-run", "-a", "freecad", str(script)]
    elif shutil.which("freecadcmd"):
        cmd = ["freecadcmd", str(script)]
    else:
        pytest.skip("FreeCAD is not installed (Debian: apt-get install freecad xvfb)")
    p = subprocess.run(cmd, env=env, cwd=tmp, capture_output=True, text=True, timeout=300)
    assert out.is_file(), f"FreeCAD wrote nothing ({p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}"
    import json

    return json.loads(out.read_text())


@pytest.mark.freecad
def test_freecad_shows_one_named_coloured_object_per_region(tmp_path, faces, surface):
    path = tmp_path / "assembly.step"
    parts = _parts(faces)
    write_assembly_step(path, parts, solid=("workpiece", _block_with_split_top(surface, faces), SOLID_COLOUR))
    got = _freecad(path, tmp_path)
    import shutil

    assert got["gui"] == bool(shutil.which("freecad") and shutil.which("xvfb-run"))
    by = {o["label"]: o for o in got["objects"]}
    assert set(by) == {"freeseg", "workpiece", "R01", "R02", "R03", "R04"}, list(by)
    assert by["workpiece"]["shape"] == "Solid" and by["workpiece"]["valid"]
    for p in parts:
        o = by[p.name]
        assert o["parents"] == ["freeseg"] and o["shape"] == "Shell" and o["faces"] == 1 and o["valid"]
        # FreeCAD's Shape.Area is OpenCascade's default integration: ~1e-6 from the precise one
        assert o["area"] == pytest.approx(face_area(p.face), rel=1e-5)
        if got["gui"]:
            assert o["colours"] is not None and len(o["colours"]) == 1
            assert o["colours"][0] == pytest.approx(p.rgb, abs=2e-3), p.name
