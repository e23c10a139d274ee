"""Reading STEP files back the way OpenCascade's XCAF reader sees them (and ``freeseg check`` with it):
names, colours, CAx-IF user-defined attributes (metadata mode), faces and named sub-shapes.

:func:`read_step_metadata` is re-exported by :mod:`freeseg_cad.occ.step`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..errors import ExportError

__all__ = ["StepMetadata", "read_step_metadata"]


@dataclass(frozen=True)
class StepMetadata:
    """What OpenCascade's XCAF reader (names, colours, metadata modes) sees in a STEP file.

    Attributes
    ----------
    names : list of str
        Every ``TDataStd_Name`` on the shape labels and their children (products, component
        instances, named sub-faces), in a depth-first walk; repeats are kept.
    n_coloured_labels : int
        Labels with a generic, surface or curve colour (what ``freeseg check`` counts).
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
    attributes_by_name : dict of str -> dict
        The user-defined attributes per named label that has any (in an assembly: per component
        product, ``"R01" -> {"region_id": "R01", ...}``).
    shapes_by_name : dict of str -> list of TopoDS_Shape
        The shape of every named label, per name (a region's product, instance and face all take
        its name; its wires ``R01_boundary``, ...), in the walk's order.
    """

    names: list[str] = field(default_factory=list)
    n_coloured_labels: int = 0
    colours: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    attributes: dict[str, str | float | int] = field(default_factory=dict)
    faces: list = field(default_factory=list)
    named_faces: dict = field(default_factory=dict)
    attributes_by_name: dict[str, dict] = field(default_factory=dict)
    shapes_by_name: dict[str, list] = field(default_factory=dict)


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


def _named_data(nd, keys: list[str]) -> dict:
    """The values of ``keys`` a ``TDataStd_NamedData`` holds: strings, reals and integers."""
    from OCP.TCollection import TCollection_ExtendedString

    out: dict[str, str | float | int] = {}
    for k in keys:
        ek = TCollection_ExtendedString(k, True)
        if nd.HasString(ek):
            out[k] = _from_code_units(nd.GetString(ek).ToExtString())
        elif nd.HasReal(ek):
            out[k] = nd.GetReal(ek)
        elif nd.HasInteger(ek):
            out[k] = nd.GetInteger(ek)
    return out


def _read_document(path: Path):
    """The file through ``STEPCAFControl_Reader`` (names, colours, metadata; sub-shape names):
    the XCAF document and the attribute keys of the file."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDocStd import TDocStd_Document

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
    return doc, _attribute_keys(reader.Reader().Model())


def _labels(root_labels):
    """The labels and all their children, depth first (at most a million)."""
    from OCP.TDF import TDF_ChildIterator

    todo = list(reversed(root_labels))
    seen = 0
    while todo and seen < 1_000_000:
        lab = todo.pop()
        seen += 1
        yield lab
        children = []
        it = TDF_ChildIterator(lab, False)
        while it.More():
            children.append(it.Value())
            it.Next()
        todo.extend(reversed(children))


def _colour(lab):
    """The label's generic, surface or curve colour as sRGB, or None."""
    from OCP.Quantity import Quantity_Color, Quantity_TOC_sRGB
    from OCP.XCAFDoc import XCAFDoc_ColorCurv, XCAFDoc_ColorGen, XCAFDoc_ColorSurf, XCAFDoc_ColorTool

    c = Quantity_Color()
    for t in (XCAFDoc_ColorGen, XCAFDoc_ColorSurf, XCAFDoc_ColorCurv):
        if XCAFDoc_ColorTool.GetColor_s(lab, t, c):
            return tuple(float(v) for v in c.Values(Quantity_TOC_sRGB))
    return None


def read_step_metadata(path: str | os.PathLike) -> StepMetadata:
    """Names, colours, user-defined attributes and faces of a STEP file, read by OpenCascade.

    Reads with ``STEPCAFControl_Reader`` in name, colour and metadata modes and
    ``read.stepcaf.subshapes.name = 1``, then walks the shape labels and their children, checking
    ``IsAttribute`` before ``FindAttribute`` (``FindAttribute`` of a missing attribute crashed
    through the OCP binding).

    Raises
    ------
    ExportError
        The file does not exist or OpenCascade refuses it.
    """
    import cadquery as cq
    from OCP.TDataStd import TDataStd_Name, TDataStd_NamedData
    from OCP.TDF import TDF_LabelSequence
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS
    from OCP.XCAFDoc import XCAFDoc_DocumentTool, XCAFDoc_ShapeTool

    doc, keys = _read_document(Path(path))
    st = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    labels = TDF_LabelSequence()
    st.GetShapes(labels)
    m = StepMetadata()
    n_coloured = 0
    for lab in _labels([labels.Value(i) for i in range(1, labels.Length() + 1)]):
        nm = None
        if lab.IsAttribute(TDataStd_Name.GetID_s()):
            a = TDataStd_Name()
            lab.FindAttribute(TDataStd_Name.GetID_s(), a)
            nm = a.Get().ToExtString()
            m.names.append(nm)
            shape = XCAFDoc_ShapeTool.GetShape_s(lab)
            if not shape.IsNull():
                m.shapes_by_name.setdefault(nm, []).append(shape)
                if shape.ShapeType() == TopAbs_FACE:
                    m.named_faces[nm] = cq.Face(TopoDS.Face_s(shape))
        if lab.IsAttribute(TDataStd_NamedData.GetID_s()):
            nd = TDataStd_NamedData()
            lab.FindAttribute(TDataStd_NamedData.GetID_s(), nd)
            own = _named_data(nd, keys)
            m.attributes.update(own)
            if nm is not None and own:
                m.attributes_by_name.setdefault(nm, {}).update(own)
        rgb = _colour(lab)
        if rgb is not None:
            n_coloured += 1
            if nm is not None:
                m.colours[nm] = rgb
    free = TDF_LabelSequence()
    st.GetFreeShapes(free)
    for i in range(1, free.Length() + 1):
        ex = TopExp_Explorer(st.GetShape_s(free.Value(i)), TopAbs_FACE)
        while ex.More():
            m.faces.append(cq.Face(TopoDS.Face_s(ex.Current())))
            ex.Next()
    return replace(m, n_coloured_labels=n_coloured)
