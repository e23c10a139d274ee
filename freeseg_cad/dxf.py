"""Containment boundaries as DXF: a region's xy outline and holes as closed LWPOLYLINEs (ezdxf).

NX, PowerMill, Mastercam and Fusion contain a finishing operation by a boundary curve; a DXF of
closed polylines in the machine's xy plane is the form they all import. One file per region,
``boundaries/R01.dxf``:

* DXF R2010, ``$INSUNITS = 4`` (millimetres) and ``$MEASUREMENT = 1`` (metric);
* one layer named after the region (``R01``), in the region's colour when given (a true colour);
* the outer ring as one closed LWPOLYLINE, counter-clockwise, and every hole as one closed
  LWPOLYLINE, clockwise, at elevation 0, all on that layer; the rings' first point is not repeated
  (the polyline's closed flag closes them);
* coordinates are written as the shortest decimal that reads back as the same double, so the area of
  the polygons read from the file is the area :func:`write_region_dxf` returns, to rounding (~1e-15).

No OpenCascade here: the rings are the partition's polygons (u = x, v = y), the same the faces are
trimmed along. Polygons are checked and oriented with shapely.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ExportError

__all__ = ["RegionOutline", "write_region_dxf", "read_region_dxf", "ring_array"]

_DXF_VERSION = "R2010"
_MM = 4  # $INSUNITS: millimetres


@dataclass(frozen=True)
class RegionOutline:
    """A region's boundary as read from its DXF (:func:`read_region_dxf`).

    Attributes
    ----------
    layer : str
        The layer the polylines lie on (the region id).
    outer : (k, 2) float
        The outer ring, mm, counter-clockwise, first point not repeated.
    holes : tuple of (m, 2) float
        The holes, clockwise.
    units : int
        The file's ``$INSUNITS`` (4: mm).
    closed : bool
        Every polyline has its closed flag set.
    area_xy_mm2 : float
        Outer area minus the holes' (shapely).
    """

    layer: str
    outer: np.ndarray
    holes: tuple
    units: int
    closed: bool
    area_xy_mm2: float


def ring_array(ring, *, what: str = "ring") -> np.ndarray:
    """A ring as an (k, 2) float array without a repeated closing point.

    Raises
    ------
    ValueError
        Not (k, 2) (extra columns, e.g. z, are refused), non-finite values, fewer than three
        distinct points.
    """
    a = np.asarray(ring, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{what}: expected (k, 2) xy points in mm, got an array of shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{what}: has non-finite coordinates")
    if len(a) > 1 and np.array_equal(a[0], a[-1]):
        a = a[:-1]
    keep = np.r_[True, np.any(np.diff(a, axis=0) != 0.0, axis=1)]  # consecutive repeats
    a = a[keep]
    if len(np.unique(a, axis=0)) < 3:
        raise ValueError(f"{what}: needs at least three distinct points, got {len(a)}")
    return a


def _oriented(region_id: str, outer, holes):
    """The polygon checked by shapely, outer ring counter-clockwise and holes clockwise."""
    from shapely.geometry import Polygon
    from shapely.geometry.polygon import orient
    from shapely.validation import explain_validity

    shell = ring_array(outer, what=f"{region_id} outer ring")
    inner = [ring_array(h, what=f"{region_id} hole {k + 1}") for k, h in enumerate(holes)]
    poly = Polygon(shell, inner)
    if not poly.is_valid:
        raise ValueError(f"{region_id}: the outline is not a valid polygon ({explain_validity(poly)})")
    poly = orient(poly, sign=1.0)
    rings = [np.asarray(poly.exterior.coords)[:-1]] + [np.asarray(r.coords)[:-1] for r in poly.interiors]
    return poly, rings


def region_dxf_bytes(
    region_id: str,
    outer,
    holes: Sequence = (),
    *,
    rgb: tuple[float, float, float] | None = None,
) -> tuple[bytes, float]:
    """A region's xy outline and holes as closed LWPOLYLINEs on a layer named after it: the DXF
    file's bytes (ASCII DXF R2010) and the polygon's area.

    Parameters
    ----------
    region_id : str
        ``"R01"``: the layer's name (a valid DXF table name: no ``<>/\\":;?*|=`` characters).
    outer : (k, 2) float
        The outer ring in xy, mm, either orientation, closed or not (a repeated last point is
        dropped).
    holes : sequence of (m, 2) float
        The holes, inside ``outer``.
    rgb : (3,) float, optional
        sRGB colour of the layer, 0..1 (``KIND_COLOURS[kind]``); default: DXF colour 7.

    Returns
    -------
    bytes
        The file's content.
    float
        The polygon's area in mm², outer minus holes, as computed (shapely) from the coordinates
        written: the manifest's ``area_xy_mm2``.

    Raises
    ------
    ValueError
        A ring that is not (k, 2) finite points, has fewer than three distinct points, or a
        polygon that is not valid (self-intersecting, a hole outside the outer ring, ...); a
        region id that cannot name a layer.
    """
    import ezdxf
    from ezdxf import colors
    from ezdxf.lldxf.validator import is_valid_layer_name

    if not isinstance(region_id, str) or not region_id or not is_valid_layer_name(region_id):
        raise ValueError(f"{region_id!r} cannot name a DXF layer")
    poly, rings = _oriented(region_id, outer, holes)
    doc = ezdxf.new(_DXF_VERSION, setup=False, units=_MM)
    doc.header["$MEASUREMENT"] = 1
    layer = doc.layers.add(region_id)
    if rgb is not None:
        layer.rgb = tuple(int(round(255 * float(c))) for c in rgb)
    msp = doc.modelspace()
    for ring in rings:
        msp.add_lwpolyline(
            ring.tolist(), format="xy", close=True, dxfattribs={"layer": region_id, "color": colors.BYLAYER}
        )
    text = io.StringIO()
    doc.write(text)  # what Drawing.saveas writes, in its encoding and error handler
    return text.getvalue().encode(doc.output_encoding, errors="dxfreplace"), float(poly.area)


def write_region_dxf(
    path: str | os.PathLike,
    region_id: str,
    outer,
    holes: Sequence = (),
    *,
    rgb: tuple[float, float, float] | None = None,
) -> float:
    """Write :func:`region_dxf_bytes` to ``path`` (replaced if it exists; written through a temporary
    file beside it); the polygon's area in mm².

    Raises
    ------
    ValueError
        As :func:`region_dxf_bytes`.
    ExportError
        The file cannot be written.
    """
    data, area = region_dxf_bytes(region_id, outer, holes, rgb=rgb)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as exc:
        raise ExportError(f"cannot write {path}: {exc}") from exc
    finally:
        if tmp.exists():
            tmp.unlink()
    return area


def read_region_dxf(path: str | os.PathLike) -> RegionOutline:
    """Read a boundary written by :func:`write_region_dxf` (or any DXF of one region's closed
    LWPOLYLINEs on one layer): the ring with the largest area is the outer one.

    Raises
    ------
    ExportError
        The file is missing, not a DXF, holds no LWPOLYLINE or polylines on several layers.
    """
    import ezdxf
    from shapely.geometry import Polygon

    path = Path(path)
    try:
        doc = ezdxf.readfile(path)
    except (OSError, ezdxf.DXFError) as exc:
        raise ExportError(f"{path}: not a readable DXF file ({exc})") from exc
    lines = list(doc.modelspace().query("LWPOLYLINE"))
    if not lines:
        raise ExportError(f"{path}: holds no LWPOLYLINE")
    layers = {e.dxf.layer for e in lines}
    if len(layers) != 1:
        raise ExportError(f"{path}: polylines on {len(layers)} layers {sorted(layers)}, expected one")
    rings = [np.array([(x, y) for x, y in e.get_points("xy")], float) for e in lines]
    rings.sort(key=lambda r: -abs(Polygon(r).area))
    outer, holes = rings[0], tuple(rings[1:])
    units = int(doc.header.get("$INSUNITS", 0))
    return RegionOutline(
        layer=layers.pop(),
        outer=outer,
        holes=holes,
        units=units,
        closed=all(e.closed for e in lines),
        area_xy_mm2=float(Polygon(outer, holes).area),
    )
