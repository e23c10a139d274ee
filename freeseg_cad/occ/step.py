"""STEP files of the regions: names, colours and CAx-IF user-defined attributes.

A region file holds one product named after the region (``R01``) whose shape is an open shell with
one face, that face named the same and coloured by kind, and on the product one user-defined
attribute per key in the structure of the CAx-IF recommended practice, the one OpenCascade 8's
``STEPCAFControl_Writer`` writes and 7.9's ``STEPCAFControl_Reader`` reads in metadata mode into
``TDataStd_NamedData`` on the product's label (``STEPCAFControl_Reader::ReadMetadata`` /
``fillAttributes``; ``STEPCAFControl_Writer::writeMetadataRepresentationItem`` in OCC 8)::

    #31 = PROPERTY_DEFINITION('feed_mm_min','user defined attribute',#5);
    #32 = GENERAL_PROPERTY('','feed_mm_min','');
    #33 = GENERAL_PROPERTY_ASSOCIATION('','',#32,#31);
    #34 = PROPERTY_DEFINITION_REPRESENTATION(#31,#35);
    #35 = REPRESENTATION('feed_mm_min',(#36),#292);
    #36 = REAL_REPRESENTATION_ITEM('feed_mm_min',1250.5);

(``#5`` the PRODUCT_DEFINITION, ``#292`` the geometric context of the shape representation). The
7.9 reader keys the value by the PROPERTY_DEFINITION's name and reads REAL_, INTEGER_ and
DESCRIPTIVE_REPRESENTATION_ITEMs as reals, integers and strings. OCP 7.9's writer has no
metadata mode, so the entities are appended to the DATA section of the file the XCAF writer made,
all at once, with fresh entity ids: ~1.5 ms to parse and rewrite a region file plus ~10 µs per
attribute (1000 attributes in ~13 ms), against ~20 ms per attribute through the OCP binding
(DESIGN.md). Reals are written from ``repr`` (the shortest string that reads back as
the same double); strings are escaped per ISO 10303-21 (``''`` for a quote, ``\\\\`` for a
backslash, ``\\X2\\...\\X0\\`` / ``\\X4\\...\\X0\\`` for anything outside printable ASCII).

Colours are sRGB values in 0..1 as they appear in the file's COLOUR_RGB (OpenCascade's
``Quantity_Color`` is linear RGB internally; the conversion is done here both ways).

The assembly (:func:`write_assembly_step`) keeps the region faces in one topology (shared edges
are written once) and names and colours them as sub-shapes; with a workpiece solid they are the
solid's own top faces. docs/step.md has the layout and the colours.
"""

from __future__ import annotations

import math
import numbers
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..constants import KIND_COLOURS, SOLID_COLOUR, TOL
from ..errors import ExportError

__all__ = [
    "KIND_COLOURS",
    "SOLID_COLOUR",
    "StepMetadata",
    "write_region_step",
    "add_attributes",
    "write_assembly_step",
    "read_step_metadata",
    "step_string",
    "step_real",
]

_SCHEMA = "AP242DIS"  # REAL_/INTEGER_REPRESENTATION_ITEM are AP242 entities
_INT32 = 2**31 - 1


# ------------------------------------------------------------------------------------------------
# Part 21 text (no OCP)
# ------------------------------------------------------------------------------------------------
_NON_PRINTABLE = re.compile(r"[^\x20-\x7e]+")  # escaped in strings we write
_NON_ASCII = re.compile(r"[^\x00-\x7f]+")  # escaped in the file OpenCascade wrote


def _escape_run(match: re.Match) -> str:
    run = match.group(0)
    if all(ord(c) <= 0xFFFF for c in run):
        return "\\X2\\" + "".join(f"{ord(c):04X}" for c in run) + "\\X0\\"
    return "\\X4\\" + "".join(f"{ord(c):08X}" for c in run) + "\\X0\\"


def step_string(text: str) -> str:
    """``text`` as a quoted ISO 10303-21 string literal.

    ``'`` becomes ``''``, ``\\`` becomes ``\\\\``; characters outside printable ASCII (32-126)
    are written as ``\\X2\\hhhh...\\X0\\`` (UCS-2) or ``\\X4\\hhhhhhhh...\\X0\\`` (beyond the BMP).

    >>> step_string("it's Ø 3")
    "'it''s \\\\X2\\\\00D8\\\\X0\\\\ 3'"
    """
    quoted = text.replace("\\", "\\\\").replace("'", "''")
    return "'" + _NON_PRINTABLE.sub(_escape_run, quoted) + "'"


def step_real(value: float) -> str:
    """A finite float as a Part 21 REAL that parses back to the same double.

    ``repr`` gives the shortest round-trip digits; Part 21 wants a decimal point in the mantissa
    and an upper-case ``E``.

    >>> step_real(1e-05), step_real(1250.5), step_real(-3.0)
    ('1.E-05', '1250.5', '-3.')
    """
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"STEP cannot hold the real {value!r}")
    r = repr(x)
    mant, _, exp = r.partition("e")
    if "." not in mant:
        mant += "."
    elif mant.endswith(".0"):
        mant = mant[:-1]
    return mant + ("E" + exp if exp else "")


def _check_attributes(attributes: Mapping[str, object]) -> list[tuple[str, str, str]]:
    """``(key, entity type, value literal)`` per attribute, or a ValueError/TypeError."""
    rows = []
    for key, value in attributes.items():
        if not isinstance(key, str) or not key:
            raise ValueError(f"attribute keys must be non-empty strings, got {key!r}")
        if isinstance(value, bool) or not isinstance(value, (str, numbers.Real)):
            raise TypeError(f"attribute {key!r}: {type(value).__name__} is not a str, int or float")
        if isinstance(value, str):
            rows.append((key, "DESCRIPTIVE_REPRESENTATION_ITEM", step_string(value)))
        elif isinstance(value, numbers.Integral):
            if abs(int(value)) > _INT32:
                raise ValueError(f"attribute {key!r}: {value} does not fit STEP's 32-bit INTEGER")
            rows.append((key, "INTEGER_REPRESENTATION_ITEM", str(int(value))))
        else:
            if not math.isfinite(float(value)):
                raise ValueError(f"attribute {key!r}: {value!r} is not finite")
            rows.append((key, "REAL_REPRESENTATION_ITEM", step_real(value)))
    return rows


def _attribute_entities(rows: list[tuple[str, str, str]], pd_id: int, ctx_id: int, first_id: int) -> str:
    """The CAx-IF entities of all attributes as DATA-section lines, ids from ``first_id``."""
    lines = []
    n = first_id
    for key, item, literal in rows:
        k = step_string(key)
        pd, gp, gpa, pdr, rep, it = range(n, n + 6)
        n += 6
        lines += [
            f"#{pd} = PROPERTY_DEFINITION({k},'user defined attribute',#{pd_id});",
            f"#{gp} = GENERAL_PROPERTY('',{k},'');",
            f"#{gpa} = GENERAL_PROPERTY_ASSOCIATION('','',#{gp},#{pd});",
            f"#{pdr} = PROPERTY_DEFINITION_REPRESENTATION(#{pd},#{rep});",
            f"#{rep} = REPRESENTATION({k},(#{it}),#{ctx_id});",
            f"#{it} = {item}({k},{literal});",
        ]
    return "\n".join(lines) + "\n"


# An entity instance of the DATA section: "#id = body;" where body may hold quoted strings with ';'.
_ENTITY = re.compile(r"#(\d+)\s*=\s*((?:[^;']|'(?:[^']|'')*')*);")
_QUOTED = re.compile(r"'(?:[^']|'')*'")
_REF = re.compile(r"#(\d+)")


def _data_section(text: str) -> tuple[int, int]:
    """Start and end (the index of its ``ENDSEC;``) of the DATA section."""
    start = text.find("\nDATA;")
    if start < 0:
        raise ExportError("the STEP writer made a file without a DATA section")
    end = text.find("ENDSEC;", start)
    if end < 0:
        raise ExportError("the STEP writer made a file whose DATA section is not closed")
    return start, end


_ID = re.compile(r"^#(\d+)\s*=", re.MULTILINE)
_KEYED = re.compile(r"^#(\d+)\s*=\s*(PRODUCT_DEFINITION|SHAPE_DEFINITION_REPRESENTATION)\s*\(", re.MULTILINE)


def _max_entity_id(text: str, start: int, end: int) -> int:
    """The largest entity id of the DATA section ``text[start:end]``.

    OpenCascade numbers the entities 1..N in order: when the last entity's id equals the number of
    entity starts (a plain count, no regex), that is the answer; otherwise every id is read.
    """
    last = _LAST_ID.search(text, max(start, end - 4096), end)
    count = text.count("\n#", start, end)
    if last is not None and int(last.group(1)) == count:
        return count
    ids = _ID.findall(text, start, end)
    if not ids:
        raise ExportError("the STEP writer made an empty DATA section")
    return max(map(int, ids))


_LAST_ID = re.compile(r"\n#(\d+)\s*=(?![\s\S]*\n#\d+\s*=)")


def _append_attributes(text: str, rows: list[tuple[str, str, str]]) -> str:
    """``text`` (a one-product Part 21 file) with the attribute entities added to its DATA section.

    Only the few entities needed are parsed (the product definition, the shape definition
    representations and what they point at), each found by a compiled search over the DATA
    section: a region file holds tens of thousands of entities (its surface's poles), and even
    touching every entity from Python took ~0.3 s a file.
    """
    start, end = _data_section(text)
    max_id = _max_entity_id(text, start, end)
    keyed: dict[str, list[int]] = {"PRODUCT_DEFINITION": [], "SHAPE_DEFINITION_REPRESENTATION": []}
    for m in _KEYED.finditer(text, start, end):
        keyed[m.group(2)].append(int(m.group(1)))

    def body(i: int) -> str:
        m = re.compile(rf"^#{i}\s*=", re.MULTILINE).search(text, start, end)
        if m is None:
            return ""
        e = _ENTITY.match(text, m.start())
        return e.group(2) if e else ""

    def refs(b: str) -> list[int]:
        return [int(r) for r in _REF.findall(_QUOTED.sub("''", b))]

    pds = keyed["PRODUCT_DEFINITION"]
    if len(pds) != 1:
        raise ExportError(f"expected one PRODUCT_DEFINITION in the written file, found {len(pds)}")
    pd_id = pds[0]
    ctx_id = None
    for i in keyed["SHAPE_DEFINITION_REPRESENTATION"]:
        pds_id, rep_id = refs(body(i))[:2]
        if pd_id in refs(body(pds_id)):
            rep = body(rep_id)
            if rep:
                ctx_id = refs(rep)[-1]
                break
    if ctx_id is None or not body(ctx_id):
        raise ExportError("no shape representation context found for the product in the written file")
    block = _attribute_entities(rows, pd_id, ctx_id, max_id + 1)
    return text[:end] + block + text[end:]


def add_attributes(text: str, attributes: Mapping[str, str | float | int]) -> str:
    """A one-product Part 21 text with user-defined attributes on its product (CAx-IF practice).

    The same entities :func:`write_region_step` writes for its ``attributes``: a text operation,
    no OpenCascade, so a file translated elsewhere (a worker) gets its attributes where they are
    known. Raises as :func:`write_region_step` for bad attributes.
    """
    rows = _check_attributes(attributes)
    return _append_attributes(text, rows) if rows else text


# ------------------------------------------------------------------------------------------------
# OCP
# ------------------------------------------------------------------------------------------------
def _topods(shape):
    return getattr(shape, "wrapped", shape)


def _as_face(face):
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopoDS import TopoDS

    f = _topods(face)
    if f is None or f.IsNull() or f.ShapeType() != TopAbs_FACE:
        raise TypeError(f"expected a cadquery.Face or TopoDS_Face, got {type(face).__name__}")
    return TopoDS.Face_s(f)


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not name:
        raise ValueError(f"a STEP name must be a non-empty string, got {name!r}")
    return name


def _check_rgb(rgb) -> tuple[float, float, float]:
    try:
        r, g, b = (float(c) for c in rgb)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"a colour is three floats in 0..1, got {rgb!r}") from exc
    if not all(0.0 <= c <= 1.0 for c in (r, g, b)):
        raise ValueError(f"colour components must lie in 0..1, got {rgb!r}")
    return r, g, b


def _ensure_curves3d(shape) -> None:
    """Build missing 3D edge curves (at :attr:`Tolerances.edge_tol_mm`): STEP needs them.

    Existing curves are left alone; built ones land on the (shared) edges in place, so faces that
    share an edge keep sharing it.
    """
    from OCP.BRep import BRep_Tool
    from OCP.BRepLib import BRepLib
    from OCP.ShapeAnalysis import ShapeAnalysis_Edge
    from OCP.TopAbs import TopAbs_EDGE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    sae = ShapeAnalysis_Edge()  # BRep_Tool.IsGeometric is also true for a p-curve alone
    ex = TopExp_Explorer(shape, TopAbs_EDGE)
    while ex.More():
        e = TopoDS.Edge_s(ex.Current())
        if not BRep_Tool.Degenerated_s(e) and not sae.HasCurve3d(e):
            BRepLib.BuildCurves3d_s(shape, TOL.edge_tol_mm)
            return
        ex.Next()


def _colour(rgb):
    from OCP.Quantity import Quantity_Color, Quantity_TOC_sRGB

    return Quantity_Color(*rgb, Quantity_TOC_sRGB)


class _Doc:
    """An XCAF document in mm with its shape and colour tools."""

    def __init__(self) -> None:
        from OCP.TCollection import TCollection_ExtendedString
        from OCP.TDocStd import TDocStd_Document
        from OCP.XCAFDoc import XCAFDoc_DocumentTool

        self.doc = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
        XCAFDoc_DocumentTool.SetLengthUnit_s(self.doc, 0.001)
        self.shapes = XCAFDoc_DocumentTool.ShapeTool_s(self.doc.Main())
        self.colours = XCAFDoc_DocumentTool.ColorTool_s(self.doc.Main())

    def name(self, label, name: str) -> None:
        from OCP.TCollection import TCollection_ExtendedString
        from OCP.TDataStd import TDataStd_Name

        TDataStd_Name.Set_s(label, TCollection_ExtendedString(name, True))

    def colour(self, label, rgb) -> None:
        from OCP.XCAFDoc import XCAFDoc_ColorSurf

        self.colours.SetColor(label, _colour(rgb), XCAFDoc_ColorSurf)

    def sub_face(self, parent, face, name: str, rgb) -> None:
        sub = self.shapes.AddSubShape(parent, face)
        if sub.IsNull():
            raise ExportError(f"face {name!r} is not a sub-shape of its part (internal error)")
        self.name(sub, name)
        self.colour(sub, rgb)

    def write(self, path: Path, rows: list[tuple[str, str, str]] | None = None) -> None:
        """Write the document as STEP (AP242, mm) to ``path``, appending attribute entities."""
        from OCP.IFSelect import IFSelect_RetDone
        from OCP.Interface import Interface_Static
        from OCP.STEPCAFControl import STEPCAFControl_Writer
        from OCP.STEPControl import STEPControl_AsIs

        writer = STEPCAFControl_Writer()  # registers the statics; set them after it exists
        saved = {
            "write.step.schema": Interface_Static.CVal_s("write.step.schema"),
            "write.step.unit": Interface_Static.CVal_s("write.step.unit"),
            "write.stepcaf.subshapes.name": Interface_Static.IVal_s("write.stepcaf.subshapes.name"),
        }
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            Interface_Static.SetCVal_s("write.step.schema", _SCHEMA)
            Interface_Static.SetCVal_s("write.step.unit", "MM")
            Interface_Static.SetIVal_s("write.stepcaf.subshapes.name", 1)
            writer.SetNameMode(True)
            writer.SetColorMode(True)
            writer.SetLayerMode(False)
            writer.SetPropsMode(False)
            try:
                ok = writer.Transfer(self.doc, STEPControl_AsIs)
            except Exception as exc:  # OCP raises Standard_Failure subclasses
                raise ExportError(f"OpenCascade could not translate {path.name} to STEP: {exc}") from exc
            if not ok:
                raise ExportError(f"OpenCascade could not translate {path.name} to STEP")
            if writer.Write(str(tmp)) != IFSelect_RetDone:
                raise ExportError(f"OpenCascade could not write {tmp}")
            data = tmp.read_bytes()
            if rows or not data.isascii():
                # OCC 7.9 writes non-ASCII names as raw UTF-8; Part 21 wants \X2\ escapes
                # (they can only stand in strings, where the escape is what they mean)
                text = data.decode("ascii") if data.isascii() else _NON_ASCII.sub(_escape_run, data.decode("utf-8"))
                if rows:
                    text = _append_attributes(text, rows)
                tmp.write_bytes(text.encode("ascii"))
            os.replace(tmp, path)
        except OSError as exc:
            raise ExportError(f"cannot write {path}: {exc}") from exc
        finally:
            for key, val in saved.items():
                if isinstance(val, int):
                    Interface_Static.SetIVal_s(key, val)
                else:
                    Interface_Static.SetCVal_s(key, val)
            if tmp.exists():
                tmp.unlink()


def _shell(faces):
    from OCP.BRep import BRep_Builder
    from OCP.TopoDS import TopoDS_Shell

    b = BRep_Builder()
    sh = TopoDS_Shell()
    b.MakeShell(sh)
    for f in faces:
        b.Add(sh, f)
    return sh


def write_region_step(
    path: str | os.PathLike,
    face,
    *,
    name: str,
    rgb: tuple[float, float, float],
    attributes: Mapping[str, str | float | int],
) -> None:
    """Write one region as a STEP file: one product, one named and coloured face, attributes.

    Parameters
    ----------
    path : path-like
        The file to write (replaced if it exists; written through a temporary file beside it).
    face : cadquery.Face or TopoDS_Face
        The trimmed region face, mm. Missing 3D edge curves are built in place at
        ``TOL.edge_tol_mm``.
    name : str
        Name of the product and of the face (``"R01"``).
    rgb : (3,) float
        sRGB colour of the face, each in 0..1 (see :data:`KIND_COLOURS`).
    attributes : mapping of str -> str | int | float
        User-defined attributes on the product, in the given order: floats become
        REAL_REPRESENTATION_ITEMs (read back as the same double), ints (32-bit)
        INTEGER_REPRESENTATION_ITEMs and strings DESCRIPTIVE_REPRESENTATION_ITEMs.

    Raises
    ------
    TypeError
        ``face`` is not a face, or an attribute value is not a str, int or float (bool is refused).
    ValueError
        An empty name or key, a colour outside 0..1, a non-finite real, an integer beyond 32 bits.
    ExportError
        OpenCascade could not translate or write the file, or the file cannot be written.
    """
    path = Path(path)
    name = _check_name(name)
    rgb = _check_rgb(rgb)
    rows = _check_attributes(attributes)
    f = _as_face(face)
    _ensure_curves3d(f)
    d = _Doc()
    shell = _shell([f])
    lab = d.shapes.AddShape(shell, False, False)
    d.name(lab, name)
    d.sub_face(lab, f, name, rgb)
    d.write(path, rows)


def _face_key(face):
    """Area (mm²) and centroid of a face, for matching copies of a face."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    g = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, g, 1e-9)
    c = g.CentreOfMass()
    return g.Mass(), (c.X(), c.Y(), c.Z())


def _match_faces(solid, faces) -> list:
    """For each face, the solid's face that is the same (shared TShape) or its geometric copy
    (area within 1e-7 relative and centroid within 1e-4 mm); None where there is none."""
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    own = []
    ex = TopExp_Explorer(solid, TopAbs_FACE)
    while ex.More():
        own.append(TopoDS.Face_s(ex.Current()))
        ex.Next()
    used: set[int] = set()
    out = []
    keys = None
    for f in faces:
        hit = next((i for i, g in enumerate(own) if i not in used and g.IsSame(f)), None)
        if hit is None:
            if keys is None:
                keys = [_face_key(g) for g in own]
            a, c = _face_key(f)
            for i, (ag, cg) in enumerate(keys):
                if i in used:
                    continue
                if abs(ag - a) <= 1e-7 * max(a, 1.0) and math.dist(c, cg) <= 1e-4:
                    hit = i
                    break
        if hit is not None:
            used.add(hit)
        out.append(None if hit is None else own[hit])
    return out


def write_assembly_step(
    path: str | os.PathLike,
    parts: Sequence[tuple[str, object, tuple[float, float, float]]],
    *,
    solid: tuple[str, object, tuple[float, float, float]] | None = None,
    name: str = "freeseg",
) -> None:
    """Write every region face, named and coloured, into one STEP file (optionally with the solid).

    Without ``solid``: one product ``name`` whose shape is an open shell of all region faces
    (faces that share edges keep sharing them in the file), each face named and coloured.

    With ``solid``: an assembly ``name`` with the solid as a component product (named, coloured
    ``solid_rgb``); each region face that is one of the solid's faces (the same face, or a copy of
    it: same area and centroid) is named and coloured as that sub-face of the solid, for CAM users
    who pick faces by name or colour. Region faces not found on the solid become one extra
    component each (a product with the named, coloured face).

    Parameters
    ----------
    path : path-like
    parts : sequence of (name, face, rgb)
        Region name (``"R01"``), ``cadquery.Face`` / ``TopoDS_Face`` and sRGB colour in 0..1.
    solid : (name, shape, rgb), optional
        The workpiece (``cadquery.Solid`` / ``TopoDS_Shape``), mm.
    name : str
        Name of the top product.

    Raises
    ------
    TypeError, ValueError
        As :func:`write_region_step` (bad faces, names or colours; duplicate names).
    ExportError
        OpenCascade could not translate or write the file.
    """
    path = Path(path)
    name = _check_name(name)
    if not parts:
        raise ValueError("an assembly needs at least one region face")
    items = [(_check_name(n), _as_face(f), _check_rgb(c)) for n, f, c in parts]
    names = [n for n, _, _ in items]
    if len(set(names)) != len(names):
        raise ValueError(f"region names repeat: {sorted({n for n in names if names.count(n) > 1})}")
    d = _Doc()
    if solid is None:
        shell = _shell([f for _, f, _ in items])
        _ensure_curves3d(shell)
        root = d.shapes.AddShape(shell, False, False)
        d.name(root, name)
        for n, f, c in items:
            d.sub_face(root, f, n, c)
        d.write(path)
        return

    s_name, s_shape, s_rgb = solid
    s_name, s_rgb = _check_name(s_name), _check_rgb(s_rgb)
    shape = _topods(s_shape)
    if shape is None or shape.IsNull():
        raise TypeError("the solid is an empty shape")
    _ensure_curves3d(shape)
    from OCP.TopLoc import TopLoc_Location

    asm = d.shapes.NewShape()
    d.name(asm, name)
    part = d.shapes.AddShape(shape, False, False)
    d.name(part, s_name)
    d.colour(part, s_rgb)
    ref = d.shapes.AddComponent(asm, part, TopLoc_Location())
    d.name(ref, s_name)
    matched = _match_faces(shape, [f for _, f, _ in items])
    for (n, f, c), own in zip(items, matched, strict=True):
        if own is not None:
            d.sub_face(part, own, n, c)
            continue
        _ensure_curves3d(f)
        lab = d.shapes.AddShape(_shell([f]), False, False)
        d.name(lab, n)
        d.sub_face(lab, f, n, c)
        d.name(d.shapes.AddComponent(asm, lab, TopLoc_Location()), n)
    d.shapes.UpdateAssemblies()
    d.write(path)


# ------------------------------------------------------------------------------------------------
# Reading
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepMetadata:
    """What OpenCascade's XCAF reader (names, colours, metadata modes) sees in a STEP file.

    Attributes
    ----------
    names : list of str
        Every ``TDataStd_Name`` on the shape labels and their children (products, component
        instances, named sub-faces), in a depth-first walk; repeats are kept.
    n_coloured_labels : int
        Labels with a generic, surface or curve colour (what ``check_outdir.py`` counts).
    colours : dict of str -> (3,) float
        sRGB colour (0..1) per name, for the labels that have both (a face's own colour wins over
        its product's, as the walk visits sub-labels last).
    attributes : dict of str -> str | float | int
        The user-defined attributes (``TDataStd_NamedData``) of all labels: strings, reals and
        integers, keyed as the file's PROPERTY_DEFINITIONs name them.
    faces : list of cadquery.Face
        The faces of the file's free shapes (with their locations).
    named_faces : dict of str -> cadquery.Face
        The faces that carry a name of their own (named sub-shape labels).
    """

    names: list[str] = field(default_factory=list)
    n_coloured_labels: int = 0
    colours: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    attributes: dict[str, str | float | int] = field(default_factory=dict)
    faces: list = field(default_factory=list)
    named_faces: dict = field(default_factory=dict)


def _from_code_units(text: str) -> str:
    """Undo OpenCascade 7.9's widening of UTF-8 bytes to code units in string attributes.

    ``fillAttributes`` stores a DESCRIPTIVE_REPRESENTATION_ITEM's text (UTF-8 after the Part 21
    decoding of ``\\X2\\``) through ``TCollection_ExtendedString(const char*)``, which takes each
    byte as one character: ``"Ø"`` comes back as ``"Ã\\x98"``. Every such string is all code
    units under 256, and re-encoding them as bytes gives the UTF-8 the file meant; a string that
    is not of that form is returned unchanged.
    """
    if text.isascii():
        return text
    try:
        return text.encode("latin-1").decode("utf-8")
    except (UnicodeEncodeError, UnicodeDecodeError):
        return text


def _attribute_keys(model) -> list[str]:
    """Names of the PROPERTY_DEFINITIONs a GENERAL_PROPERTY_ASSOCIATION points at."""
    from OCP.StepBasic import StepBasic_GeneralPropertyAssociation

    keys = []
    for i in range(1, model.NbEntities() + 1):
        ent = model.Value(i)
        if isinstance(ent, StepBasic_GeneralPropertyAssociation):
            pd = ent.PropertyDefinition()
            if pd is not None and pd.Name() is not None:
                keys.append(pd.Name().ToCString())
    return list(dict.fromkeys(keys))


def read_step_metadata(path: str | os.PathLike) -> StepMetadata:
    """Names, colours, user-defined attributes and faces of a STEP file, read by OpenCascade.

    Reads as ``check_outdir.py`` does: ``STEPCAFControl_Reader`` with name, colour and metadata
    modes and ``read.stepcaf.subshapes.name = 1``, then walks the shape labels and their
    children, checking ``IsAttribute`` before ``FindAttribute``.

    Raises
    ------
    ExportError
        The file does not exist or OpenCascade refuses it.
    """
    import cadquery as cq
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.Quantity import Quantity_Color, Quantity_TOC_sRGB
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name, TDataStd_NamedData
    from OCP.TDF import TDF_ChildIterator, TDF_LabelSequence
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS
    from OCP.XCAFDoc import (
        XCAFDoc_ColorCurv,
        XCAFDoc_ColorGen,
        XCAFDoc_ColorSurf,
        XCAFDoc_ColorTool,
        XCAFDoc_DocumentTool,
        XCAFDoc_ShapeTool,
    )

    path = Path(path)
    if not path.is_file():
        raise ExportError(f"{path}: no such STEP file")
    reader = STEPCAFControl_Reader()
    saved = Interface_Static.IVal_s("read.stepcaf.subshapes.name")
    try:
        reader.SetNameMode(True)
        reader.SetColorMode(True)
        reader.SetMetaMode(True)
        Interface_Static.SetIVal_s("read.stepcaf.subshapes.name", 1)
        if reader.ReadFile(str(path)) != IFSelect_RetDone:
            raise ExportError(f"{path}: OpenCascade's STEP reader refused the file")
        doc = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
        if not reader.Transfer(doc):
            raise ExportError(f"{path}: OpenCascade could not transfer the file")
    finally:
        Interface_Static.SetIVal_s("read.stepcaf.subshapes.name", saved)
    keys = _attribute_keys(reader.Reader().Model())
    st = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())

    labels = TDF_LabelSequence()
    st.GetShapes(labels)
    todo = [labels.Value(i) for i in range(labels.Length(), 0, -1)]
    names: list[str] = []
    colours: dict[str, tuple[float, float, float]] = {}
    attributes: dict[str, str | float | int] = {}
    named_faces: dict = {}
    n_coloured = 0
    seen = 0
    while todo and seen < 1_000_000:
        lab = todo.pop()
        seen += 1
        nm = None
        if lab.IsAttribute(TDataStd_Name.GetID_s()):
            a = TDataStd_Name()
            lab.FindAttribute(TDataStd_Name.GetID_s(), a)
            nm = a.Get().ToExtString()
            names.append(nm)
            shape = XCAFDoc_ShapeTool.GetShape_s(lab)
            if not shape.IsNull() and shape.ShapeType() == TopAbs_FACE:
                named_faces[nm] = cq.Face(TopoDS.Face_s(shape))
        if lab.IsAttribute(TDataStd_NamedData.GetID_s()):
            nd = TDataStd_NamedData()
            lab.FindAttribute(TDataStd_NamedData.GetID_s(), nd)
            for k in keys:
                ek = TCollection_ExtendedString(k, True)
                if nd.HasString(ek):
                    attributes[k] = _from_code_units(nd.GetString(ek).ToExtString())
                elif nd.HasReal(ek):
                    attributes[k] = nd.GetReal(ek)
                elif nd.HasInteger(ek):
                    attributes[k] = nd.GetInteger(ek)
        c = Quantity_Color()
        for t in (XCAFDoc_ColorGen, XCAFDoc_ColorSurf, XCAFDoc_ColorCurv):
            if XCAFDoc_ColorTool.GetColor_s(lab, t, c):
                n_coloured += 1
                if nm is not None:
                    colours[nm] = tuple(float(v) for v in c.Values(Quantity_TOC_sRGB))
                break
        children = []
        it = TDF_ChildIterator(lab, False)
        while it.More():
            children.append(it.Value())
            it.Next()
        todo.extend(reversed(children))

    faces = []
    free = TDF_LabelSequence()
    st.GetFreeShapes(free)
    for i in range(1, free.Length() + 1):
        ex = TopExp_Explorer(st.GetShape_s(free.Value(i)), TopAbs_FACE)
        while ex.More():
            faces.append(cq.Face(TopoDS.Face_s(ex.Current())))
            ex.Next()
    return StepMetadata(names, n_coloured, colours, attributes, faces, named_faces)
