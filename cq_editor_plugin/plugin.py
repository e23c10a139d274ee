"""The CadQuery Workplane method and the CQ-editor display helper.

``register()`` attaches :func:`freeseg_segment` to ``cadquery.Workplane`` (the CadQuery plugin
convention: a plain function with ``self`` first that returns ``self.newObject([...])``).
:func:`show_segmentation` hands every region face to CQ-editor's ``show_object`` in its kind's
colour, named by its id. Nothing here needs Qt: ``show_object`` is whatever callable the host
provides (CQ-editor injects one into every script it runs).

Meshing for display. CQ-editor 0.7 shows a cadquery object as an ``AIS_Shape`` whose mesh comes
from its viewer's deviation (preference "Deviation" 1e-5 of the object's size, "Angular deviation"
0.1 rad, ``AIS_InteractiveContext::SetDeviationCoefficient``): on the fitted B-spline faces that is
seconds to minutes (a 2 mm thickened region of the 40 mm ``paper`` part did not finish in 90 s),
with CQ-editor's window frozen meanwhile. Its ``show_object`` options (``color``, ``alpha``,
``rgba``, ``edgecolor``) cannot change that, but it displays an ``AIS_InteractiveObject`` as it is
(``cq_utils.make_AIS``): :func:`display_object` makes one whose drawer has its own absolute
deflection fitting the part (:func:`display_deflection_mm`), meshed once beforehand with
``BRepMesh_IncrementalMesh`` on all cores, and :func:`show_segmentation` shows those.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable

__all__ = [
    "METHOD_NAME",
    "MARKER",
    "freeseg_segment",
    "register",
    "unregister",
    "is_ours",
    "show_segmentation",
    "cloud_compound",
    "colour_of",
    "srgb_to_linear",
    "display_object",
    "display_deflection_mm",
    "DISPLAY_DEFLECTION",
    "DISPLAY_ANGLE_RAD",
]

#: Name of the method on ``cadquery.Workplane``.
METHOD_NAME = "freeseg_segment"
#: Attribute that marks a function as this plugin's (checked by name, so a copy of the function
#: from a re-imported module is recognised as ours too).
MARKER = "__freeseg_cad_plugin__"

_DEFAULT_EDGE_COLOUR = "#1a1a1a"
_CLOUD_COLOUR = (0.02, 0.02, 0.02)  # linear RGB: a dark grey
_CLOUD_POINTS = 2000

#: Chordal deflection of the display mesh as a share of the object's largest extent (0.04 mm on a
#: 40 mm part, 0.1 mm on a 100 mm part: under a pixel at a full-screen view).
DISPLAY_DEFLECTION = 1e-3
#: Angular deflection of the display mesh (20 degrees between neighbouring facet normals at most).
DISPLAY_ANGLE_RAD = 0.35


def _collect_modules() -> None:
    """Let the module keeper (CQ-editor only) note the libraries loaded so far."""
    from .keep import installed_keeper

    keeper = installed_keeper()
    if keeper is not None:
        keeper.collect()


def _result(cloud_or_path, options: dict):
    """A SegmentationResult: the given one, or :func:`freeseg_cad.segment` of a cloud."""
    if hasattr(cloud_or_path, "regions") and hasattr(cloud_or_path, "surface"):
        if options:
            raise TypeError(
                f"freeseg_segment: options {sorted(options)} apply when segmenting a cloud, "
                "not to a SegmentationResult that is already segmented"
            )
        return cloud_or_path
    import freeseg_cad  # at call time: the copy in sys.modules (CQ-editor reloads it per render)

    return freeseg_cad.segment(cloud_or_path, **options)


def freeseg_segment(self, cloud_or_path, **options):
    """Segment a measured free-form surface; put its region faces on the stack.

    The CadQuery plugin convention: ``cq.Workplane().freeseg_segment("part.txt")`` returns a new
    Workplane (``self.newObject``) whose stack holds one trimmed ``cadquery.Face`` per region, in
    the regions' order (R01, R02, ...), so the chain continues (``.faces(...)``, ``.vals()``,
    ``.each(...)``, ...). The faces lie where the cloud's points are (machine coordinates, mm); they
    are not moved onto the workplane's plane.

    Parameters
    ----------
    cloud_or_path : path, (n, 3) array, PointCloud or SegmentationResult
        A cloud to segment (x, y, z in mm), or a result of :func:`freeseg_cad.segment` whose
        regions to put on the stack as they are (then no options may be given).
    **options
        Keyword options of :func:`freeseg_cad.segment` (``clusters``, ``boundary``,
        ``scallop_mm``, ``tools``, ``machine``, ``toolpaths``, ``seed``, ...).

    Returns
    -------
    cadquery.Workplane
        With the region faces on the stack; its attribute ``freeseg_result`` holds the
        :class:`freeseg_cad.SegmentationResult` (the next Workplane of the chain does not carry it).

    Raises
    ------
    freeseg_cad.InputError
        An unreadable cloud or a bad option value.
    TypeError
        An unknown option, or options given with a SegmentationResult.
    """
    res = _result(cloud_or_path, options)
    out = self.newObject([r.face for r in res.regions])
    out.freeseg_result = res
    _collect_modules()
    return out


setattr(freeseg_segment, MARKER, True)


def is_ours(obj) -> bool:
    """True when ``obj`` is this plugin's Workplane method (from any import of this module)."""
    return bool(getattr(obj, MARKER, False))


def register(*, name: str = METHOD_NAME) -> bool:
    """Attach :func:`freeseg_segment` to ``cadquery.Workplane`` as ``name``.

    Harmless when called again (also from a re-imported copy of this module: the newest function
    replaces ours). A foreign attribute of that name is never overwritten.

    Returns
    -------
    bool
        True when the method is ours now, False when a foreign attribute was left in place (with
        a ``RuntimeWarning``).
    """
    import cadquery as cq

    current = getattr(cq.Workplane, name, None)
    if current is not None and not is_ours(current):
        warnings.warn(
            f"cadquery.Workplane.{name} already exists and is not freeseg_cad's; left it as it is "
            f"(call cq_editor_plugin.register(name=...) to attach the method under another name)",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    setattr(cq.Workplane, name, freeseg_segment)
    return True


def unregister(*, name: str = METHOD_NAME) -> bool:
    """Remove the method if it is ours; a foreign attribute is left alone. True if removed."""
    cq = sys.modules.get("cadquery")
    if cq is None:
        return False
    current = cq.Workplane.__dict__.get(name)
    if current is None or not is_ours(current):
        return False
    delattr(cq.Workplane, name)
    return True


# ------------------------------------------------------------------------------------------------
# display
# ------------------------------------------------------------------------------------------------
def srgb_to_linear(rgb) -> tuple[float, float, float]:
    """sRGB (0..1) to linear RGB (0..1), converted by OpenCascade's ``Quantity_Color``.

    >>> [round(c, 3) for c in srgb_to_linear((0.0, 0.447, 0.698))]
    [0.0, 0.168, 0.445]
    """
    from OCP.Quantity import Quantity_Color, Quantity_TOC_RGB, Quantity_TOC_sRGB

    r, g, b = (float(c) for c in rgb[:3])
    return tuple(float(c) for c in Quantity_Color(r, g, b, Quantity_TOC_sRGB).Values(Quantity_TOC_RGB))


def colour_of(kind: str) -> tuple[float, float, float]:
    """The kind's colour as CQ-editor's ``color`` option wants it: three floats in 0..1, linear RGB.

    The kind colours (:data:`freeseg_cad.occ.step.KIND_COLOURS`) are sRGB, as written in the STEP
    files. CQ-editor 0.7 turns the option into ``Quantity_Color(r, g, b, Quantity_TOC_RGB)``,
    which OpenCascade (7.5 and later) takes as *linear* RGB, so the sRGB values are converted here
    and the viewer shows the same colour as a STEP viewer shows for assembly.step. (A tuple whose
    first item is an int would be read as 0..255, hence floats.) Unknown kinds get the workpiece
    grey.
    """
    from freeseg_cad.occ.step import KIND_COLOURS, SOLID_COLOUR

    return srgb_to_linear(KIND_COLOURS.get(kind, SOLID_COLOUR))


def cloud_compound(points, *, max_points: int = _CLOUD_POINTS):
    """A sparse sample of a cloud as a ``cadquery.Compound`` of vertices (CQ-editor shows points).

    Parameters
    ----------
    points : (n, 3) float
        mm.
    max_points : int
        At most this many vertices, taken at an even stride through the input order.

    Returns
    -------
    cadquery.Compound
    """
    import cadquery as cq
    import numpy as np

    p = np.asarray(points, float).reshape(-1, 3)
    if len(p) == 0:
        raise ValueError("cloud_compound: the cloud has no points")
    if max_points < 1:
        raise ValueError(f"cloud_compound: max_points must be >= 1, got {max_points}")
    step = max(1, int(np.ceil(len(p) / max_points)))
    return cq.Compound.makeCompound([cq.Vertex.makeVertex(*map(float, q)) for q in p[::step]])


def _compound(obj):
    """``obj`` (a Workplane, a Shape, a TopoDS_Shape or a list of those) as one ``TopoDS_Shape``,
    the way CQ-editor's ``cq_utils.to_compound`` collects what it shows."""
    import cadquery as cq
    from OCP.TopoDS import TopoDS_Shape

    items = obj if isinstance(obj, (list, tuple)) else [obj]
    vals = []
    for it in items:
        if isinstance(it, cq.Workplane):
            vals += [v for v in it.vals() if isinstance(v, cq.Shape)]
        elif isinstance(it, cq.Shape):
            vals.append(it)
        elif isinstance(it, TopoDS_Shape):
            vals.append(cq.Shape.cast(it))
        else:
            raise TypeError(f"display_object: cannot show a {type(it).__name__}")
    if not vals:
        raise ValueError("display_object: nothing to show (no shapes)")
    return vals[0].wrapped if len(vals) == 1 else cq.Compound.makeCompound(vals).wrapped


def display_deflection_mm(obj) -> float:
    """The chordal deflection (mm) that fits ``obj``: :data:`DISPLAY_DEFLECTION` of its largest
    bounding-box extent (at least 1 µm)."""
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib

    box = Bnd_Box()
    BRepBndLib.Add_s(_compound(obj), box, False)
    if box.IsVoid():
        return 1e-3
    x0, y0, z0, x1, y1, z1 = box.Get()
    return max(DISPLAY_DEFLECTION * max(x1 - x0, y1 - y0, z1 - z0), 1e-3)


def display_object(obj, *, deflection_mm: float | None = None, angle_rad: float = DISPLAY_ANGLE_RAD):
    """An ``AIS_Shape`` of ``obj`` that CQ-editor displays without meshing it again.

    CQ-editor's ``show_object`` takes it as it is (its options -- colour, opacity, edge colour --
    still apply). The drawer has its own absolute deflection, so the viewer's deviation
    preference (1e-5 of the size) does not reach it, and the shape is meshed here at that
    deflection with ``BRepMesh_IncrementalMesh`` in parallel: the viewer finds the mesh fine
    enough and keeps it. A mesh the shape already has at a finer deflection is kept too.

    Parameters
    ----------
    obj : cadquery.Workplane, cadquery.Shape, TopoDS_Shape or a list of those
    deflection_mm : float, optional
        Chordal deflection of the display mesh; default :func:`display_deflection_mm`.
    angle_rad : float
        Angular deflection.

    Returns
    -------
    OCP.AIS.AIS_Shape
        In CQ-editor's object tree the item then holds this display object rather than the
        cadquery shape (keep the shape in your script to export it).

    Raises
    ------
    TypeError, ValueError
        Nothing to show, a deflection or angle that is not positive.
    """
    from OCP.AIS import AIS_Shape
    from OCP.Aspect import Aspect_TOD_ABSOLUTE
    from OCP.BRepMesh import BRepMesh_IncrementalMesh

    shape = _compound(obj)
    defl = display_deflection_mm(shape) if deflection_mm is None else float(deflection_mm)
    if not (defl > 0.0 and angle_rad > 0.0):
        raise ValueError(f"display_object: deflection {defl} mm and angle {angle_rad} rad must be positive")
    BRepMesh_IncrementalMesh(shape, defl, False, float(angle_rad), True)
    ais = AIS_Shape(shape)
    drawer = ais.Attributes()
    drawer.SetTypeOfDeflection(Aspect_TOD_ABSOLUTE)
    # the viewer meshes again where a face's mesh is coarser than the drawer's deflection, and
    # BRepMesh records what it reached (a little over the request here and there)
    drawer.SetMaximalChordialDeviation(max(defl, _mesh_deflection(shape)))
    drawer.SetDeviationAngle(float(angle_rad))
    # an own angle that differs from the drawer's "previous" one makes AIS_Shape clear the mesh
    # (StdPrs_ToolTriangulatedShape::ClearOnOwnDeflectionChange): this mesh is made with it
    drawer.UpdatePreviousDeviationAngle()
    return ais


def _mesh_deflection(shape) -> float:
    """The largest deflection recorded on the faces' meshes (0 without faces)."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    worst = 0.0
    ex = TopExp_Explorer(shape, TopAbs_FACE)
    while ex.More():
        tri = BRep_Tool.Triangulation_s(TopoDS.Face_s(ex.Current()), TopLoc_Location())
        if tri is not None:
            worst = max(worst, tri.Deflection())
        ex.Next()
    return worst


def show_segmentation(
    result,
    show_object: Callable,
    *,
    cloud: bool | int = False,
    workpiece: bool = False,
    alpha: float = 1.0,
    workpiece_alpha: float = 0.35,
    edges: str | tuple | None = _DEFAULT_EDGE_COLOUR,
    prefix: str = "",
    mesh: bool | None = None,
    deflection_mm: float | None = None,
) -> dict[str, tuple[object, dict]]:
    """Show every region face in its kind's colour, named by its id, with ``show_object``.

    Parameters
    ----------
    result : freeseg_cad.SegmentationResult
        From :func:`freeseg_cad.segment` (regions with ``.id``, ``.kind``, ``.face``).
    show_object : callable
        CQ-editor's ``show_object(obj, name=..., options=...)`` (any callable with that
        signature).
    cloud : bool or int
        Also show the measured points as vertices: True for up to 2000 of them, an int for at most
        that many.
    workpiece : bool
        Also show the workpiece block (:func:`freeseg_cad.occ.solid.block_solid` on the region
        faces), light grey and see-through.
    alpha : float
        Opacity of the region faces, 0..1 (CQ-editor 0.7's ``alpha`` option is an opacity:
        1 opaque, 0 invisible).
    workpiece_alpha : float
        Opacity of the workpiece block.
    edges : colour or None
        Colour of the face boundaries (CQ-editor's ``edgecolor`` option), so neighbouring regions
        of one kind stay apart; None for CQ-editor's default drawing.
    prefix : str
        Put before every name (to show several results in one script).
    mesh : bool, optional
        Hand ``show_object`` display objects (:func:`display_object`: meshed here at a deflection
        fitting the part, so CQ-editor never meshes the B-spline faces at its own, far finer
        deviation) instead of the cadquery shapes. Default: True for CQ-editor's ``show_object``
        (a function of its ``cq_editor`` package), False for any other (other viewers want
        cadquery objects).
    deflection_mm : float, optional
        Chordal deflection of those meshes; default :func:`display_deflection_mm` of all the
        region faces together (one value for the whole part).

    Returns
    -------
    dict
        ``name -> (shape, options)`` for everything shown, in the order shown: the cadquery
        shapes, also where ``show_object`` was handed their display objects.

    Raises
    ------
    ValueError
        ``result`` has no regions, or an opacity outside 0..1.
    """
    for label, a in (("alpha", alpha), ("workpiece_alpha", workpiece_alpha)):
        if not (0.0 <= float(a) <= 1.0):
            raise ValueError(f"show_segmentation: {label} is an opacity from 0 to 1, got {a}")
    regions = list(getattr(result, "regions", ()))
    if not regions:
        raise ValueError("show_segmentation: the result has no regions (was it made by freeseg_cad.segment?)")
    shown: dict[str, tuple[object, dict]] = {}
    if mesh is None:  # CQ-editor's show_object is a closure of its Debugger
        mesh = str(getattr(show_object, "__module__", "")).startswith("cq_editor")
    faces = [r.face for r in regions]
    if mesh and deflection_mm is None:
        deflection_mm = display_deflection_mm(faces)

    def show(obj, name: str, options: dict) -> None:
        shown_obj = display_object(obj, deflection_mm=deflection_mm) if mesh else obj
        show_object(shown_obj, name=name, options=options)
        shown[name] = (obj, options)

    for r, face in zip(regions, faces, strict=True):
        opts = {"color": colour_of(r.kind), "alpha": float(alpha)}
        if edges is not None:
            opts["edgecolor"] = edges
        show(face, f"{prefix}{r.id}", opts)
    if cloud:
        n = _CLOUD_POINTS if cloud is True else int(cloud)
        show(
            cloud_compound(result.cloud.points, max_points=n),
            f"{prefix}cloud",
            {"color": _CLOUD_COLOUR, "alpha": 1.0},
        )
    if workpiece:
        from freeseg_cad.occ.solid import block_solid
        from freeseg_cad.occ.step import SOLID_COLOUR

        block = block_solid(result.surface, faces)
        show(
            block,
            f"{prefix}workpiece",
            {"color": srgb_to_linear(SOLID_COLOUR), "alpha": float(workpiece_alpha)},
        )
    _collect_modules()
    return shown
