"""The regions' xy shapes, membership tests that pickle, and boundary contour passes.

The planner needs each region's shape twice: for the exact extent of its raster (so the first and
last pass lie on the region's extremes) and for a *contour pass*, the tool centre along the region's
boundary. A raster's passes end on a boundary that crosses them obliquely; between two pass ends
the ball then leaves a wedge whose cusp grows as ``h / sin^2(angle)``, up to four times the target
along boundaries nearly parallel to the passes, and a thin arm of the region that runs between two
passes keeps its material. A contour along every boundary piece that meets the passes at less than
:data:`PERPENDICULAR_DEG` covers both; pieces that lie on a pass are left out. The part's own edges
are region boundaries too, so the tool centre reaches them.

Shapes come, in this order of preference, from the regions themselves (a ``polygon`` attribute:
shapely geometry in xy), from a :class:`~freeseg_cad.locate.Locator` (the union of its sites'
Voronoi cells, exactly the nearest-site rule it applies), or from tracing any ``locate`` callable
on a fine grid (contourpy), then inset a little so the traced boundary lies inside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .raster import rotate, unrotate

__all__ = [
    "PERPENDICULAR_DEG",
    "INSET_MM",
    "InRegion",
    "InShape",
    "InAll",
    "region_shapes",
    "part_shape",
    "extent_of",
    "contour_polylines",
    "dense_rings",
]

#: Boundary pieces that meet the passes at this angle or more get no contour: there the passes'
#: own ends hold the cusp within ``h / sin^2`` (1.09 h at 73 degrees).
PERPENDICULAR_DEG = 73.0
#: How far inside its region a contour (and an extreme pass) runs, mm: a few written units, so that
#: rounded coordinates stay inside.
INSET_MM = 5e-4


@dataclass(frozen=True)
class InRegion:
    """``(n, 2) xy -> (n,) bool``: the points ``locate`` puts in region ``index`` (picklable when
    ``locate`` is)."""

    locate: object
    index: int

    def __call__(self, xy) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.asarray(self.locate(xy)) == self.index


@dataclass(frozen=True)
class InShape:
    """``(n, 2) xy -> (n,) bool``: inside the domain box and, when given, a shapely geometry."""

    domain: tuple[float, float, float, float]
    shape: object | None = None

    def __call__(self, xy) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        x0, x1, y0, y1 = self.domain
        ok = (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
        if self.shape is not None and len(xy):
            import shapely

            ok &= shapely.intersects_xy(self.shape, xy[:, 0], xy[:, 1])
        return ok


@dataclass(frozen=True)
class InAll:
    """``(n, 2) xy -> (n,) bool``: inside every one of ``tests`` (picklable when they are)."""

    tests: tuple

    def __call__(self, xy) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        ok = np.ones(len(xy), bool)
        for t in self.tests:
            ok &= np.asarray(t(xy), bool)
        return ok


def part_shape(domain: tuple[float, float, float, float], outline=None):
    """The part in xy: the outline (shapely) clipped to the domain box, or the box."""
    import shapely

    box = shapely.box(domain[0], domain[2], domain[1], domain[3])
    return box if outline is None else shapely.intersection(box, outline)


def _voronoi_shapes(locator, n_regions: int, part) -> list:
    import shapely

    sites = np.asarray(locator.sites_uv, float)
    x0, y0, x1, y1 = part.bounds
    pad = 10.0 * max(x1 - x0, y1 - y0, 1.0)
    frame = shapely.box(x0 - pad, y0 - pad, x1 + pad, y1 + pad)
    cells = list(shapely.voronoi_polygons(shapely.multipoints(sites), extend_to=frame, ordered=True).geoms)
    # GEOS can return a bow-tie cell where four or more sites are (nearly) cocircular: made valid, its
    # two lobes are the same cell
    cells = [c if c.is_valid else shapely.make_valid(c) for c in cells]
    if len(cells) != len(sites):  # repeated sites: map each cell to a site it holds
        owner = np.full(len(cells), -1)
        for i, c in enumerate(cells):
            hit = np.flatnonzero(shapely.intersects_xy(c, sites[:, 0], sites[:, 1]))
            owner[i] = hit[0] if len(hit) else -1
        region_of_cell = np.where(owner >= 0, np.asarray(locator.site_region)[np.maximum(owner, 0)], -1)
    else:
        region_of_cell = np.asarray(locator.site_region)
    out = []
    for k in range(n_regions):
        mine = [c for c, r in zip(cells, region_of_cell, strict=True) if r == k]
        out.append(shapely.intersection(_union(mine), part) if mine else shapely.Polygon())
    return out


def _union(polys: list):
    """The union of many Voronoi cells (a floating overlay that failed on near-degenerate cells is
    redone snapped to 1e-7 mm)."""
    import shapely

    try:
        return shapely.union_all(polys)
    except shapely.errors.GEOSException:
        return shapely.union_all(polys, grid_size=1e-7)


def _traced_shapes(locate, n_regions: int, part, pitch_mm: float) -> list:
    """Regions traced on a grid: the faces of the label boundaries (contourpy) that hold each label."""
    import contourpy
    import shapely

    x0, y0, x1, y1 = part.bounds
    nx = max(8, int(math.ceil((x1 - x0) / pitch_mm)))
    ny = max(8, int(math.ceil((y1 - y0) / pitch_mm)))
    xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    X, Y = np.meshgrid(xs, ys, indexing="xy")
    lab = np.asarray(locate(np.column_stack([X.ravel(), Y.ravel()]))).reshape(ny, nx)
    # padded by one ring of "outside" so that every boundary line closes
    xp = np.concatenate([[xs[0] - 1.0], xs, [xs[-1] + 1.0]])
    yp = np.concatenate([[ys[0] - 1.0], ys, [ys[-1] + 1.0]])
    out = []
    for k in range(n_regions):
        m = np.zeros((ny + 2, nx + 2))
        m[1:-1, 1:-1] = lab == k
        if not m.any():
            out.append(shapely.Polygon())
            continue
        lines = contourpy.contour_generator(xp, yp, m).lines(0.5)
        faces = shapely.get_parts(shapely.polygonize([shapely.LineString(ln) for ln in lines if len(ln) > 2]))
        pts = shapely.get_coordinates(shapely.point_on_surface(faces))
        keep = np.asarray(locate(pts)) == k if len(pts) else np.zeros(0, bool)
        region = shapely.union_all(faces[keep]) if keep.any() else shapely.Polygon()
        out.append(shapely.intersection(region.buffer(-0.5 * pitch_mm, join_style="mitre"), part))
    return out


def region_shapes(regions, locate, *, domain, outline=None, pitch_mm: float = 0.1) -> list:
    """Each region's xy shape (shapely Polygon or MultiPolygon, possibly empty), in region order.

    Parameters
    ----------
    regions : sequence
        With an optional ``polygon`` attribute each (shapely, xy).
    locate : callable
        ``(n, 2) -> (n,)`` region index (-1 outside the part).
    domain : (x0, x1, y0, y1)
    outline : shapely geometry, optional
        The part's outline; None: the domain box.
    pitch_mm : float
        Grid of the tracing fallback (its shapes lie up to this inside the true ones).
    """
    part = part_shape(domain, outline)
    if regions and all(getattr(r, "polygon", None) is not None for r in regions):
        import shapely

        return [shapely.intersection(r.polygon, part) for r in regions]
    if hasattr(locate, "sites_uv") and hasattr(locate, "site_region"):
        return _voronoi_shapes(locate, len(regions), part)
    return _traced_shapes(locate, len(regions), part, pitch_mm)


def extent_of(shape, angle_deg: float, *, inset_mm: float = INSET_MM) -> tuple[float, float, float, float]:
    """``(a0, a1, c0, c1)`` of a shape in rotated coordinates (a along, c across the passes), the c
    range inset so that the extreme passes run just inside."""
    import shapely

    pts = shapely.get_coordinates(shape)
    ac = rotate(pts, angle_deg)
    c0, c1 = ac[:, 1].min() + inset_mm, ac[:, 1].max() - inset_mm
    if c1 < c0:
        c0 = c1 = 0.5 * (c0 + c1)
    return float(ac[:, 0].min()), float(ac[:, 0].max()), float(c0), float(c1)


def _rings(shape) -> list[np.ndarray]:
    import shapely

    rings = []
    for poly in shapely.get_parts(shape):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        rings.append(np.asarray(poly.exterior.coords))
        rings += [np.asarray(r.coords) for r in poly.interiors]
    return rings


def _on_pass(ac0, ac1, sin_to_pass, pass_offsets, on_pass_mm, shape, angle_deg) -> np.ndarray:
    """Edges parallel to the passes along which a pass runs inside the shape (within ``on_pass_mm``)."""
    import shapely

    mid = 0.5 * (ac0 + ac1)
    k = np.abs(mid[:, 1][:, None] - pass_offsets[None, :]).argmin(axis=1)
    near = np.abs(mid[:, 1] - pass_offsets[k]) < on_pass_mm
    cand = (sin_to_pass < 0.02) & near
    if not cand.any():
        return cand
    # the pass must run on the shape's side of the edge (not just beyond it, in a hole)
    q = unrotate(np.column_stack([mid[cand, 0], pass_offsets[k[cand]]]), angle_deg)
    cand[cand] = shapely.intersects_xy(shape, q[:, 0], q[:, 1])
    return cand


def _pieces(
    ring: np.ndarray, angle_deg: float, pass_offsets: np.ndarray, on_pass_mm: float, shape
) -> list[np.ndarray]:
    """Maximal runs of a closed ring's edges that need a contour (not ~perpendicular, not on a pass)."""
    d = np.diff(ring, axis=0)
    length = np.linalg.norm(d, axis=1)
    ac0, ac1 = rotate(ring[:-1], angle_deg), rotate(ring[1:], angle_deg)
    with np.errstate(invalid="ignore", divide="ignore"):
        sin_to_pass = np.abs(ac1[:, 1] - ac0[:, 1]) / length
    need = (length > 1e-9) & (sin_to_pass < math.sin(math.radians(PERPENDICULAR_DEG)))
    if len(pass_offsets):
        need &= ~_on_pass(ac0, ac1, sin_to_pass, pass_offsets, on_pass_mm, shape, angle_deg)
    if not need.any():
        return []
    if need.all():
        return [ring]
    # rotate the ring so that it starts at an edge that is not needed, then cut it into runs
    n = len(need)
    s = int(np.flatnonzero(~need)[0])
    idx = (np.arange(n) + s) % n
    out, run = [], []
    for e in idx:
        if need[e]:
            run.append(e)
            continue
        if run:
            out.append(np.concatenate([ring[run], ring[[run[-1] + 1]]]))
            run = []
    if run:
        out.append(np.concatenate([ring[run], ring[[run[-1] + 1]]]))
    return out


def contour_polylines(
    shape,
    *,
    angle_deg: float,
    pass_offsets=(),
    inset_mm: float = INSET_MM,
    on_pass_mm: float = 2e-3,
    min_length_mm: float = 0.05,
) -> list[np.ndarray]:
    """Boundary pieces of a region that need a contour pass, as xy polylines just inside it.

    Parameters
    ----------
    shape : shapely geometry
    angle_deg : float
        Pass direction of the region's raster.
    pass_offsets : (k,) float
        ``c`` of the raster's passes: a piece parallel to the passes that lies on one is covered.
    inset_mm : float
        The contour runs this far inside the boundary.

    Returns
    -------
    list of (m, 2) float
        Polylines (closed ones repeat their first point), each at least ``min_length_mm`` long.
    """
    if shape is None or shape.is_empty:
        return []
    inner = shape.buffer(-inset_mm, join_style="mitre")
    offsets = np.asarray(pass_offsets, float)
    out = []
    for ring in _rings(inner):
        for piece in _pieces(ring, angle_deg, offsets, on_pass_mm, shape):
            if np.linalg.norm(np.diff(piece, axis=0), axis=1).sum() >= min_length_mm:
                out.append(piece)
    return out


def dense_rings(shape, *, step_mm: float = 0.5) -> list[np.ndarray]:
    """Every ring of a shape (exteriors and holes) with points at most ``step_mm`` apart, closed."""
    out = []
    for ring in _rings(shape):
        seg = np.linalg.norm(np.diff(ring, axis=0), axis=1)
        k = np.maximum(1, np.ceil(seg / step_mm).astype(int))
        t = np.concatenate([np.arange(n) / n for n in k])
        i = np.repeat(np.arange(len(seg)), k)
        pts = ring[i] + (ring[i + 1] - ring[i]) * t[:, None]
        out.append(np.concatenate([pts, ring[-1:]]))
    return out
