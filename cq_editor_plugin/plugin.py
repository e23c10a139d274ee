"""The CadQuery Workplane method and the CQ-editor display helper.

``register()`` attaches :func:`freeseg_segment` to ``cadquery.Workplane`` (the CadQuery plugin
convention: a plain function with ``self`` first that returns ``self.newObject([...])``).
:func:`show_segmentation` hands every region face to CQ-editor's ``show_object`` in its kind's
colour, named by its id. Nothing here needs Qt: ``show_object`` is whatever callable the host
provides (CQ-editor injects one into every script it runs).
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
]

#: Name of the method on ``cadquery.Workplane``.
METHOD_NAME = "freeseg_segment"
#: Attribute that marks a function as this plugin's (checked by name, so a copy of the function
#: from a re-imported module is recognised as ours too).
MARKER = "__freeseg_cad_plugin__"

_DEFAULT_EDGE_COLOUR = "#1a1a1a"
_CLOUD_COLOUR = (0.02, 0.02, 0.02)  # linear RGB: a dark grey
_CLOUD_POINTS = 2000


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
    """sRGB (0..1) to linear RGB (0..1), the IEC 61966-2-1 transfer function OpenCascade uses."""
    return tuple(float(c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4) for c in rgb[:3])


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

    Returns
    -------
    dict
        ``name -> (shape, options)`` for everything shown, in the order shown.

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

    def show(obj, name: str, options: dict) -> None:
        show_object(obj, name=name, options=options)
        shown[name] = (obj, options)

    for r in regions:
        opts = {"color": colour_of(r.kind), "alpha": float(alpha)}
        if edges is not None:
            opts["edgecolor"] = edges
        show(r.face, f"{prefix}{r.id}", opts)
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

        block = block_solid(result.surface, [r.face for r in regions])
        show(
            block,
            f"{prefix}workpiece",
            {"color": srgb_to_linear(SOLID_COLOUR), "alpha": float(workpiece_alpha)},
        )
    _collect_modules()
    return shown
