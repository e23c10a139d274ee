"""STEP files of the regions: named products, kind colours, CAx-IF attributes and boundary wires.

Three writers, all AP242 in mm through OpenCascade's XCAF writer (names, colours), with the
user-defined attributes appended to the written text (:mod:`freeseg_cad.occ.part21`; OCP 7.9's
writer has no metadata mode):

* :func:`write_region_step` -- ``regions/Rxx.step``: one product ``Rxx`` whose shape is an open
  shell with the region's face (named ``Rxx``, in its kind's colour), the face's outer wire named
  ``Rxx_boundary`` and its inner wires ``Rxx_boundary_hole1``, ... (EDGE_LOOPs on the surface),
  and the region's attributes on the product.
* :func:`write_assembly_step` -- ``assembly.step``: an assembly ``freeseg`` with one component
  (product and instance) per region, each like its region file (face, colour, named wires,
  attributes), and with ``solid`` the workpiece block as one more component product.
* :func:`write_boundaries_step` -- ``boundaries.step``: an assembly with one product per region,
  ``Rxx_boundary``, whose shape is the face's wires as free 3D curves (a GEOMETRIC_CURVE_SET), for
  CAM systems that contain an operation by a boundary curve.

:func:`read_step_metadata` reads any of them back (``freeseg check`` reads the files with it). Colours
are sRGB values in 0..1 as they appear in the files' COLOUR_RGB (OpenCascade's ``Quantity_Color`` holds
linear RGB; it converts itself with ``Quantity_TOC_sRGB``). docs/step.md has the layout and the colours.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..constants import KIND_COLOURS, SOLID_COLOUR, TOL
from ..errors import ExportError
from .part21 import attribute_rows, escape_non_ascii, finish, step_real, step_string
from .step_read import StepMetadata, read_step_metadata

__all__ = [
    "KIND_COLOURS",
    "SOLID_COLOUR",
    "INTEGER_KEYS",
    "AssemblyPart",
    "StepMetadata",
    "region_attributes",
    "boundary_names",
    "write_region_step",
    "add_attributes",
    "write_assembly_step",
    "write_boundaries_step",
    "read_step_metadata",
    "step_string",
    "step_real",
]

_SCHEMA = "AP242DIS"  # REAL_/INTEGER_REPRESENTATION_ITEM are AP242 entities

#: Attribute keys that are whole numbers by meaning: an integral float given for one of them is
#: written as an INTEGER (the CAM plan held ``flutes`` and ``tool_number`` as floats).
INTEGER_KEYS = frozenset({"flutes", "tool_number", "points"})


def region_attributes(region_id: str, kind: str, cam: Mapping[str, object] | None = None) -> dict:
    """The user-defined attributes of a region's STEP product: ``region_id``, ``kind``, then ``cam``.

    The one place that decides what a region carries, so its region file and its component of
    assembly.step hold the same attributes, and they equal the manifest's values:

    * str, int and float values are kept as they are (numpy scalars too);
    * a key of :data:`INTEGER_KEYS` holding an integral float becomes an int;
    * a bool becomes the int 0 or 1;
    * ``None`` (a value that does not apply, JSON ``null``) becomes the text ``"None"``: STEP has no
      null, and every ``cam`` key is present on the product, so a reader sees that the key applies
      to the region and has no value (the manifest keeps ``null``);
    * non-scalars (lists, dicts) are left out (the manifest keeps them).

    Parameters
    ----------
    region_id : str
        ``"R01"``.
    kind : str
        ``"convex"``, ``"concave"`` or ``"saddle"``.
    cam : mapping, optional
        The region's ``cam`` entry of the manifest.

    Returns
    -------
    dict
        In the order region_id, kind, then ``cam``'s order.

    Raises
    ------
    ValueError
        A key of :data:`INTEGER_KEYS` with a fractional value.
    """
    out: dict[str, str | int | float] = {"region_id": str(region_id), "kind": str(kind)}
    for key, value in (cam or {}).items():
        if value is None:
            out[key] = "None"
        elif isinstance(value, bool):
            out[key] = int(value)
        elif isinstance(value, str):
            out[key] = value
        elif isinstance(value, numbers.Integral):
            out[key] = int(value)
        elif isinstance(value, numbers.Real):
            x = float(value)
            if key in INTEGER_KEYS:
                if not x.is_integer():
                    raise ValueError(f"region {region_id}: {key} = {value!r} should be a whole number")
                out[key] = int(x)
            else:
                out[key] = x
    return out


def boundary_names(region_id: str, n_wires: int) -> list[str]:
    """Names of a region's boundary wires: the outer ``R01_boundary``, then ``R01_boundary_hole1``, ...

    >>> boundary_names("R01", 3)
    ['R01_boundary', 'R01_boundary_hole1', 'R01_boundary_hole2']
    """
    if n_wires < 1:
        return []
    return [f"{region_id}_boundary"] + [f"{region_id}_boundary_hole{k}" for k in range(1, n_wires)]


class AssemblyPart(NamedTuple):
    """One region of :func:`write_assembly_step` / :func:`write_boundaries_step`.

    Attributes
    ----------
    name : str
        ``"R01"``: the product, its instance and its face.
    face : cadquery.Face or TopoDS_Face
        The trimmed region face, mm.
    rgb : (3,) float
        sRGB colour in 0..1 (:data:`KIND_COLOURS`).
    attributes : mapping of str -> str | int | float
        User-defined attributes on the product (:func:`region_attributes`); empty for none.
    """

    name: str
    face: object
    rgb: tuple[float, float, float]
    attributes: Mapping[str, str | int | float] = {}


def add_attributes(text: str, attributes_by_product: Mapping[str, Mapping[str, str | float | int]]) -> str:
    """A Part 21 text with user-defined attributes on its named products (CAx-IF practice).

    The same entities :func:`write_region_step` and :func:`write_assembly_step` write for their
    attributes: a text operation, no OpenCascade, so a file translated elsewhere (a worker) gets
    its attributes where they are known. ``attributes_by_product`` maps a product name (``"R01"``)
    to its attributes (:func:`region_attributes`). Raises as :func:`write_region_step` for bad
    attributes, :class:`ExportError` for a product the file does not have.
    """
    from .part21 import append_attributes

    return append_attributes(text, {k: attribute_rows(v) for k, v in attributes_by_product.items()})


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


def _wires(face) -> list:
    """The face's wires, the outer one first (``BRepTools::OuterWire``), then the holes in order."""
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_WIRE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    outer = BRepTools.OuterWire_s(face)
    rest = []
    ex = TopExp_Explorer(face, TopAbs_WIRE)
    while ex.More():
        w = TopoDS.Wire_s(ex.Current())
        if outer.IsNull() or not w.IsSame(outer):
            rest.append(w)
        ex.Next()
    return ([] if outer.IsNull() else [outer]) + rest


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
        self.rows: dict[str, list[tuple[str, str, str]]] = {}

    def name(self, label, name: str) -> None:
        from OCP.TCollection import TCollection_ExtendedString
        from OCP.TDataStd import TDataStd_Name

        TDataStd_Name.Set_s(label, TCollection_ExtendedString(name, True))

    def colour(self, label, rgb, *, curve: bool = False) -> None:
        from OCP.Quantity import Quantity_Color, Quantity_TOC_sRGB
        from OCP.XCAFDoc import XCAFDoc_ColorCurv, XCAFDoc_ColorSurf

        self.colours.SetColor(
            label, Quantity_Color(*rgb, Quantity_TOC_sRGB), XCAFDoc_ColorCurv if curve else XCAFDoc_ColorSurf
        )

    def sub_shape(self, parent, shape, name: str, rgb=None):
        sub = self.shapes.AddSubShape(parent, shape)
        if sub.IsNull():
            raise ExportError(f"{name!r} is not a sub-shape of its part (internal error)")
        self.name(sub, name)
        if rgb is not None:
            self.colour(sub, rgb)
        return sub

    def region(self, name: str, face, rgb, attributes: Mapping | None = None):
        """A part label: the shell of the face, the face and its wires named, the face coloured."""
        lab = self.shapes.AddShape(_shell([face]), False, False)
        self.name(lab, name)
        self.sub_shape(lab, face, name, rgb)
        for wire, wire_name in zip(wires := _wires(face), boundary_names(name, len(wires)), strict=True):
            self.sub_shape(lab, wire, wire_name)
        self.attributes(name, attributes)
        return lab

    def attributes(self, product: str, attributes: Mapping | None) -> None:
        if attributes:
            if product in self.rows:
                raise ValueError(f"two products named {product!r} carry attributes")
            self.rows[product] = attribute_rows(attributes)

    def component(self, assembly, part, name: str) -> None:
        from OCP.TopLoc import TopLoc_Location

        self.name(self.shapes.AddComponent(assembly, part, TopLoc_Location()), name)

    def write(self, path: Path) -> None:
        """Write the document as STEP (AP242, mm) to ``path``, with the attributes of :meth:`attributes`."""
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
            tmp.write_bytes(finish(escape_non_ascii(tmp.read_bytes()), self.rows).encode("ascii"))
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
    """Write one region as a STEP file: one product, one named and coloured face, named wires, attributes.

    Parameters
    ----------
    path : path-like
        The file to write (replaced if it exists; written through a temporary file beside it).
    face : cadquery.Face or TopoDS_Face
        The trimmed region face, mm. Missing 3D edge curves are built in place at
        ``TOL.edge_tol_mm``.
    name : str
        Name of the product and of the face (``"R01"``); the face's wires are named
        :func:`boundary_names` (``R01_boundary``, ``R01_boundary_hole1``, ...).
    rgb : (3,) float
        sRGB colour of the face, each in 0..1 (see :data:`KIND_COLOURS`).
    attributes : mapping of str -> str | int | float
        User-defined attributes on the product, in the given order (:func:`region_attributes`
        makes them from a manifest entry): floats become REAL_REPRESENTATION_ITEMs (read back as
        the same double), ints (32-bit) INTEGER_REPRESENTATION_ITEMs and strings
        DESCRIPTIVE_REPRESENTATION_ITEMs.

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
    f = _as_face(face)
    d = _Doc()
    d.attributes(name, attributes)  # checked before anything is built
    _ensure_curves3d(f)
    d.region(name, f, rgb)
    d.write(path)


def _face_key(face):
    """Area (mm²) and centroid of a face, for matching copies of a face (slow on big B-splines: an
    area integration per face; the last resort of :func:`_match_faces`)."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    g = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, g, 1e-9)
    c = g.CentreOfMass()
    return g.Mass(), (c.X(), c.Y(), c.Z())


def _corners(face) -> np.ndarray:
    """The face's vertices, (k, 3) mm, sorted: the same for a face and its sewn or split copy."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_VERTEX
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    m = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(face, TopAbs_VERTEX, m)
    pts = [BRep_Tool.Pnt_s(TopoDS.Vertex_s(m.FindKey(i))) for i in range(1, m.Extent() + 1)]
    a = np.array([(p.X(), p.Y(), p.Z()) for p in pts], float).reshape(-1, 3)
    return a[np.lexsort(a.T[::-1])]


def _match_faces(solid, faces, *, tol_mm: float = 1e-4) -> list:
    """For each face, the solid's face that is it or its copy; None where there is none.

    In order of cost: the same face (shared TShape); the one face of the solid with the same
    vertices (within ``tol_mm``: sewing and splitting keep them); and only for faces still without
    a match, a copy with the same area (1e-7 relative) and centroid (within ``tol_mm``), by precise
    integration.
    """
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    own = []
    ex = TopExp_Explorer(solid, TopAbs_FACE)
    while ex.More():
        own.append(TopoDS.Face_s(ex.Current()))
        ex.Next()
    used: set[int] = set()
    out: list = [None] * len(faces)
    corners = None
    for k, f in enumerate(faces):
        hit = next((i for i, g in enumerate(own) if i not in used and g.IsSame(f)), None)
        if hit is None:
            corners = corners if corners is not None else [_corners(g) for g in own]
            c = _corners(f)
            same = [
                i
                for i, g in enumerate(corners)
                if i not in used
                and g.shape == c.shape
                and (len(c) == 0 or float(np.abs(g - c).max()) <= tol_mm)
            ]
            hit = same[0] if len(same) == 1 and len(c) > 0 else None
        if hit is not None:
            used.add(hit)
            out[k] = own[hit]
    keys = None
    for k, f in enumerate(faces):
        if out[k] is not None:
            continue
        keys = keys if keys is not None else {i: _face_key(g) for i, g in enumerate(own) if i not in used}
        a, c = _face_key(f)
        hit = next(
            (
                i
                for i, (ag, cg) in keys.items()
                if i not in used and abs(ag - a) <= 1e-7 * max(a, 1.0) and math.dist(c, cg) <= tol_mm
            ),
            None,
        )
        if hit is not None:
            used.add(hit)
            out[k] = own[hit]
    return out


def _parts(parts) -> list[AssemblyPart]:
    """Checked parts: names, faces, colours; names unique."""
    if not parts:
        raise ValueError("an assembly needs at least one region face")
    items = []
    for p in parts:
        n, f, c, *a = p
        items.append(AssemblyPart(_check_name(n), _as_face(f), _check_rgb(c), (a[0] if a else None) or {}))
    names = [p.name for p in items]
    if len(set(names)) != len(names):
        raise ValueError(f"region names repeat: {sorted({n for n in names if names.count(n) > 1})}")
    return items


def write_assembly_step(
    path: str | os.PathLike,
    parts: Sequence[AssemblyPart | tuple],
    *,
    solid: tuple[str, object, tuple[float, float, float]] | None = None,
    name: str = "freeseg",
) -> None:
    """Write the regions as an assembly: one named, coloured component with attributes per region.

    The top product ``name`` is an assembly; every region is a component: a product and an
    instance named after it (``R01``), whose shape is an open shell with the region's face (named
    and coloured like the product), the face's wires named :func:`boundary_names`, and the
    region's attributes on the product, as in its region file. OpenCascade's XCAF reader (and
    FreeCAD) show one object per region.

    With ``solid``, the workpiece block is one more component, a product named ``solid[0]`` in
    ``solid[2]``; those of its faces that are region faces (the same face, or a copy: same area
    within 1e-7 relative and centroid within 1e-4 mm, e.g. the block's top split along the
    regions) are named and coloured as their regions too, for CAM users who pick faces on the block.

    Parameters
    ----------
    path : path-like
    parts : sequence of AssemblyPart or (name, face, rgb[, attributes])
        The regions, in order.
    solid : (name, shape, rgb), optional
        The workpiece (``cadquery.Solid`` / ``TopoDS_Shape``), mm.
    name : str
        Name of the top product (no region may take it).

    Raises
    ------
    TypeError, ValueError
        As :func:`write_region_step` (bad faces, names, colours or attributes); repeated names.
    ExportError
        OpenCascade could not translate or write the file.
    """
    path = Path(path)
    name = _check_name(name)
    items = _parts(parts)
    others = [name] + ([_check_name(solid[0])] if solid is not None else [])
    names = [p.name for p in items] + others
    if len(set(names)) != len(names):
        raise ValueError(f"names repeat: {sorted({n for n in names if names.count(n) > 1})}")
    d = _Doc()
    for p in items:
        d.attributes(p.name, p.attributes)
    asm = d.shapes.NewShape()
    d.name(asm, name)
    if solid is not None:
        s_name, s_shape, s_rgb = solid
        s_rgb = _check_rgb(s_rgb)
        shape = _topods(s_shape)
        if shape is None or shape.IsNull():
            raise TypeError("the solid is an empty shape")
        _ensure_curves3d(shape)
        matched = _match_faces(shape, [p.face for p in items])
        # the block's own faces (new TShapes, the same geometry): a face shared with a region
        # component took that component's colour in OpenCascade's writer (FreeCAD showed it grey)
        from OCP.BRepBuilderAPI import BRepBuilderAPI_Copy

        copier = BRepBuilderAPI_Copy(shape, False, False)
        block = d.shapes.AddShape(copier.Shape(), False, False)
        d.name(block, s_name)
        d.colour(block, s_rgb)
        for p, own in zip(items, matched, strict=True):
            if own is not None:
                d.sub_shape(block, copier.ModifiedShape(own), p.name, p.rgb)
        d.component(asm, block, s_name)
    for p in items:
        _ensure_curves3d(p.face)
        d.component(asm, d.region(p.name, p.face, p.rgb), p.name)
    d.shapes.UpdateAssemblies()
    d.write(path)


def _compound(shapes):
    """The shapes in one compound (free wires: written as one GEOMETRIC_CURVE_SET of 3D curves each)."""
    from OCP.BRep import BRep_Builder
    from OCP.TopoDS import TopoDS_Compound

    b = BRep_Builder()
    comp = TopoDS_Compound()
    b.MakeCompound(comp)
    for w in shapes:
        b.Add(comp, w)
    return comp


def write_boundaries_step(
    path: str | os.PathLike,
    parts: Sequence[AssemblyPart | tuple],
    *,
    name: str = "boundaries",
) -> None:
    """Write every region's boundary as a named set of 3D curves on the surface: ``boundaries.step``.

    An assembly ``name`` with one component per region, a product and an instance named
    ``R01_boundary`` (:func:`boundary_names`), whose shape is the outer and inner wires of the
    region's face as free curves (the edges' 3D curves, on the surface within ``TOL.edge_tol_mm``;
    STEP: a GEOMETRIC_CURVE_SET of TRIMMED_CURVEs), coloured in the region's colour (a curve colour),
    with the part's attributes (e.g. ``region_id``, ``kind``) on the product. For CAM systems that
    contain a finishing operation by boundary curves.

    Parameters
    ----------
    path : path-like
    parts : sequence of AssemblyPart or (name, face, rgb[, attributes])
        The regions (their names ``R01``..., their faces).
    name : str
        The top product.

    Raises
    ------
    TypeError, ValueError, ExportError
        As :func:`write_assembly_step`.
    """
    path = Path(path)
    name = _check_name(name)
    items = _parts(parts)
    d = _Doc()
    products = [boundary_names(p.name, 1)[0] for p in items]
    if name in products:
        raise ValueError(f"the top product {name!r} repeats a boundary's name")
    for p, prod in zip(items, products, strict=True):
        d.attributes(prod, p.attributes)
    asm = d.shapes.NewShape()
    d.name(asm, name)
    for p, prod in zip(items, products, strict=True):
        _ensure_curves3d(p.face)
        wires = _wires(p.face)
        lab = d.shapes.AddShape(_compound(wires), False, False)
        d.name(lab, prod)
        d.colour(lab, p.rgb, curve=True)
        for wire, wire_name in zip(wires, boundary_names(p.name, len(wires)), strict=True):
            # named and coloured: the writer names and styles the wire's GEOMETRIC_CURVE_SET
            d.colour(d.sub_shape(lab, wire, wire_name), p.rgb, curve=True)
        d.component(asm, lab, prod)
    d.shapes.UpdateAssemblies()
    d.write(path)
