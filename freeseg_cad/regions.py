"""The partition stage: clusters -> Voronoi boundaries -> regions in uv (paper, section 5).

:func:`partition_surface` glues :mod:`freeseg_cad.cluster` (fuzzy c-means per kind) and
:mod:`freeseg_cad.boundary` (the partition of the parameter domain): uv polygons per region, their
areas and what their points say, with no OpenCascade. :func:`build_faces` is the next, independent
stage: one trimmed face per region on the fitted surface (:mod:`freeseg_cad.occ.trim`);
:func:`segment_surface` is the two in one call.

Boundary modes
--------------
``"paper"``
    The paper's construction: the Voronoi diagram of all cluster centres, clipped to the domain;
    every cell is one region of its site's kind. Cells cut straight across the kind boundaries,
    so a "convex" region holds many concave points (purity ~0.5-0.7 on the four workpieces).
``"refined"`` (default)
    Keeps the Voronoi construction but with sites placed in mirrored pairs across the boundaries
    between kinds (:func:`freeseg_cad.boundary.refined_sites`), plus interior fill sites; the
    cells of one kind that touch are merged into one region (connected components of the cell
    adjacency restricted to equal kind), so a region may be non-convex and have holes. Regions
    holding almost no points (fewer than ``min_region_points`` points or under
    ``min_region_share`` of the domain) are merged into the neighbour they share the longest
    boundary with (preferring a neighbour of the same kind), and so are small, gently curved,
    impure regions (under ``harmless_share``, 1 %, of the domain, minimum concave radius over a
    quarter of the part, purity under 0.9) next to a neighbour that already needs about as small a
    tool (its minimum concave radius would shrink by 20 % at most): specks of a kind flickering on
    measurement noise where the curvatures are small go (a 40 mm ``bumps`` cloud at 0.4 mm pitch:
    23 regions -> 9), a small sharp pit or a clean small patch stays. Merged points count as
    impure.
    Purity ~0.985-0.999 on the four workpieces. The fuzzy c-means clustering still runs and is
    reported (``cluster_report``, ``cluster_sites_uv``) but does not move the boundaries: merging
    same-kind cells is what the machining wants (one tool and path set per connected patch of a
    kind); ``clusters`` therefore changes only the paper mode's regions.

Every region's points are those nearest to one of its sites (the Voronoi property), so
``point_region == site_region[nearest site]`` and :meth:`Segmentation.locate` answers the same
for any (u, v).

Areas
-----
By Green's theorem over the straight boundary edges (:mod:`freeseg_cad.areas`), not OpenCascade's
``BRepGProp`` (far slower for the thousand-odd edges of a refined segmentation).

Timings
-------
``Segmentation.timings_s`` has ``cluster``, ``sites``, ``locate`` (Voronoi diagram and the
nearest site of every point), ``boundary`` (regions and their loops) and ``areas``;
``benchmarks/bench_segmentation.py`` prints them (docs/benchmarks.md).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .areas import partition_areas, surface_area
from .boundary import Partition, partition, refined_sites, region_components, voronoi_graph
from .cluster import cluster_kinds
from .constants import KINDS
from .locate import Locator
from .region_merge import absorb_small
from .surface import BSplineSurface

__all__ = [
    "Region",
    "Segmentation",
    "partition_surface",
    "build_faces",
    "segment_surface",
    "partition_areas",
    "surface_area",
]

BOUNDARY_MODES = ("refined", "paper")

#: Curvatures (1/mm) at or under this count as flat for the minimum radius: radii beyond 1e9 mm
#: are round-off of a plane (a fitted flat plate gives k1 ~ 1e-15), not concave curvature.
FLAT_K = 1e-9

#: Refined mode: a small region counts as gently curved (mergeable when harmless) where its
#: minimum concave radius is at least this times the longer side of the domain.
GENTLE_RADIUS_FACTOR = 0.25

#: Refined mode: the clustering is reported but does not shape the regions, so it runs on at most
#: this many points per kind.
REPORT_SAMPLES = 4000


@dataclass(frozen=True, eq=False)
class Region:
    """One machining region: a trimmed face on the fitted surface and what its points say.

    Attributes
    ----------
    id : str
        ``"R01"``, ``"R02"``, ... in order of kind (convex, concave, saddle), then of the centroid's
        v, then u.
    kind : str
        ``"convex"`` (incl. planar), ``"concave"`` or ``"saddle"``.
    area_mm2 : float
        Surface area of the face.
    points : int
        Input points inside the region.
    purity : float
        Share of the region's points whose own kind is the region's kind; 1.0 for a region with
        no points (nothing contradicts its kind; ``points == 0`` tells the case apart).
    min_radius_of_curvature_mm : float or None
        ``1 / max k1`` over all its points where some ``k1 > FLAT_K`` (concave curvature: the
        largest ball that does not gouge there), whatever their kind; ``None`` where no point
        curves concavely.
    site_indices : (s,) int
        Indices into :attr:`Segmentation.sites_uv` of the sites whose cells form the region.
    centroid_uv : (2,) float
        Area centroid in the parameter domain, mm.
    shape : TopoDS_Face or None
        The trimmed face, on the fitted ``Geom_BSplineSurface`` restricted (exactly) to the
        region's uv box; neighbours share their edges. None until the faces are built
        (:func:`build_faces`). :attr:`face` is the same as a ``cadquery.Face``.
    """

    id: str
    kind: str
    area_mm2: float
    points: int
    purity: float
    min_radius_of_curvature_mm: float | None
    site_indices: np.ndarray
    centroid_uv: np.ndarray
    shape: object | None = None

    @functools.cached_property
    def face(self):
        """The trimmed face as a ``cadquery.Face`` (cadquery is imported on first use)."""
        if self.shape is None:
            raise ValueError(f"region {self.id} has no face yet: build the faces (build_faces)")
        from .occ import cq_face

        return cq_face(self.shape)

    @property
    def kind_code(self) -> int:
        return KINDS.index(self.kind)


@dataclass(frozen=True, eq=False)
class Segmentation:
    """The result of :func:`partition_surface` (and, with its faces, of :func:`segment_surface`).

    Attributes
    ----------
    regions : tuple of Region
    sites_uv : (m, 2) float
        All Voronoi sites, mm.
    site_kind : (m,) int8
        Kind code of each site (equal to its region's kind).
    site_region : (m,) int
        Region index of each site.
    point_region : (n,) int
        Region index of each input point (``site_region`` of its nearest site).
    cluster_report : tuple of dict
        Per kind present, JSON-ready: ``kind``, ``points``, ``samples`` (clustered sub-sample),
        ``patches`` (separate patches on the raster), ``clusters``, ``validity_index``
        (``"xie-beni"``), ``validity`` (``{c: XB}`` for every count tried; empty when the count
        was given), ``iterations``, ``converged``, ``fpc``, ``centres_uv``, ``added_sites`` (sites
        added for patches without one).
    cluster_fits : tuple of freeseg_cad.cluster.KindClusters
        The same with the arrays: centres, memberships ``(samples, c)`` and sample indices.
    cluster_sites_uv : (c, 2) float
        The fuzzy c-means centres (plus patch sites) of all kinds, mm; the sites themselves in the
        paper mode.
    cluster_site_kind : (c,) int8
    boundary_mode : str
        ``"refined"`` or ``"paper"``.
    parent_area_mm2 : float
        Surface area of all regions together (the part), mm².
    partition : freeseg_cad.boundary.Partition
        Vertices, edges and loops of the regions in uv.
    purity : float
        Point-weighted purity over all regions (share of all points whose region has their kind).
    merged_regions : int
        Tiny regions merged into a neighbour (refined mode).
    timings_s : dict
        Seconds per stage: ``cluster``, ``sites``, ``boundary``, ``locate``, ``areas``.
    parent_shape : TopoDS_Face or None
        The parent face the regions tile (:attr:`parent_face`: the same as a ``cadquery.Face``);
        None until the faces are built.
    outline : freeseg_cad.outline.Outline or None
        The part's outline the regions were clipped to (None: they cover the domain box).
    parent_loops : tuple of (k,) int or None
        With an outline: the parent face's wires as signed references to the partition's edges.
    """

    regions: tuple
    sites_uv: np.ndarray
    site_kind: np.ndarray
    site_region: np.ndarray
    point_region: np.ndarray
    cluster_report: tuple
    cluster_fits: tuple
    cluster_sites_uv: np.ndarray
    cluster_site_kind: np.ndarray
    boundary_mode: str
    parent_area_mm2: float
    partition: Partition
    purity: float
    merged_regions: int
    timings_s: dict = field(default_factory=dict)
    parent_shape: object | None = None
    outline: object | None = None
    parent_loops: tuple | None = None
    locator_: Locator | None = field(default=None, repr=False)

    @functools.cached_property
    def parent_face(self):
        """The parent face as a ``cadquery.Face``."""
        if self.parent_shape is None:
            raise ValueError("the faces are not built yet: build_faces(surface, segmentation)")
        from .occ import cq_face

        return cq_face(self.parent_shape)

    @property
    def locator(self) -> Locator:
        """The picklable :class:`~freeseg_cad.locate.Locator` of the regions (what :meth:`locate` uses):
        -1 outside the outline."""
        return self.locator_ if self.locator_ is not None else _plain_locator(self)

    @property
    def has_faces(self) -> bool:
        return self.parent_shape is not None

    def with_faces(self, faces) -> Segmentation:
        """The same segmentation with its trimmed faces (a :class:`freeseg_cad.occ.trim.TrimmedFaces`)."""
        if len(faces.shapes) != len(self.regions):
            raise ValueError(f"{len(faces.shapes)} faces for {len(self.regions)} regions")
        pairs = zip(self.regions, faces.shapes, strict=True)
        regions = tuple(dataclasses.replace(r, shape=f) for r, f in pairs)
        return dataclasses.replace(self, regions=regions, parent_shape=faces.parent_shape)

    @property
    def cells(self) -> tuple:
        """Per region, ``(outer, holes)``: the outer ring (k, 2) and a tuple of hole rings, in uv."""
        out = []
        for r in range(len(self.regions)):
            rings = self.partition.rings(r)
            out.append((rings[0], tuple(rings[1:])))
        return tuple(out)

    @property
    def memberships(self) -> dict:
        """Per kind: ``(sample_index (s,), memberships (s, c))`` of the fuzzy c-means fit."""
        return {kc.kind: (kc.sample_index, kc.memberships) for kc in self.cluster_fits}

    def locate(self, xy) -> np.ndarray:
        """Region index of arbitrary parameter points (the region of the nearest site).

        Parameters
        ----------
        xy : (k, 2) float
            (u, v) = (x, y), mm.

        Returns
        -------
        (k,) int
        """
        return self.locator(xy)


def _plain_locator(seg) -> Locator:
    loc = seg.__dict__.get("_plain_locator")
    if loc is None:
        loc = Locator(seg.sites_uv, seg.site_region)
        seg.__dict__["_plain_locator"] = loc
    return loc


# -- the stage ------------------------------------------------------------------------------------


def _cluster_summary(kc) -> dict:
    return {
        "kind": kc.kind,
        "points": int(kc.n_points),
        "samples": int(kc.n_samples),
        "patches": int(kc.n_patches),
        "clusters": int(kc.clusters),
        "validity_index": "xie-beni",
        "validity": {int(c): float(v) for c, v in kc.validity.items()},
        "iterations": int(kc.iterations),
        "converged": bool(kc.converged),
        "fpc": float(kc.fpc),
        "centres_uv": kc.centres_uv.tolist(),
        "added_sites": int(len(kc.added_uv)),
    }


def _check_inputs(surface, uv, kinds, k1):
    from .errors import InputError

    if not isinstance(surface, BSplineSurface):
        raise TypeError(f"surface must be a BSplineSurface, got {type(surface).__name__}")
    uv = np.asarray(uv, float)
    kinds = np.asarray(kinds)
    k1 = np.asarray(k1, float)
    n = len(uv)
    if uv.ndim != 2 or uv.shape[1] != 2 or kinds.shape != (n,) or k1.shape != (n,):
        raise ValueError(f"uv must be (n, 2), kinds and k1 (n,): got {uv.shape}, {kinds.shape}, {k1.shape}")
    if n == 0:
        raise InputError("segmentation: no points to segment; give a cloud with points")
    if not (np.isfinite(uv).all() and np.isfinite(k1).all()):
        raise ValueError("uv and k1 must be finite")
    if not np.isin(kinds, np.arange(len(KINDS))).all():
        raise ValueError(f"kinds must be codes 0..{len(KINDS) - 1}")
    u0, u1, v0, v1 = surface.domain
    size = max(u1 - u0, v1 - v0)
    slack = 1e-6 * size
    if (
        (uv[:, 0] < u0 - slack).any()
        or (uv[:, 0] > u1 + slack).any()
        or (uv[:, 1] < v0 - slack).any()
        or (uv[:, 1] > v1 + slack).any()
    ):
        raise ValueError("uv lies outside the surface's domain")
    return uv, kinds.astype(np.int8), k1


@dataclass(frozen=True)
class _Layout:
    """The regions of a partition in their stable order (kind, then centroid v, then u)."""

    part: Partition
    site_region: np.ndarray  # (m,) region of every distinct site
    region_kind: np.ndarray  # (r,) kind code
    centroids: np.ndarray  # (r, 2) uv


def _sites_for(uv, kinds, domain, cs, *, boundary: str, spacing_mm: float | None):
    """The Voronoi sites and their kinds: the cluster centres (paper) or the refined sites."""
    if boundary == "paper":
        return cs.sites_uv, cs.site_kind
    u0, u1, v0, v1 = domain
    size = max(u1 - u0, v1 - v0)
    raster = max(1.5 * np.sqrt((u1 - u0) * (v1 - v0) / len(uv)), size / 1000.0)
    spacing = spacing_mm if spacing_mm is not None else max(size / 100.0, 2.0 * raster)
    rs = refined_sites(uv, kinds, domain, spacing_mm=spacing, raster_mm=raster)
    return rs.sites_uv, rs.site_kind


def _cell_areas_inside(graph, outline) -> np.ndarray:
    """The area of each (convex) Voronoi cell inside the outline, (s,) mm²."""
    import shapely

    verts: list[list[int]] = [[] for _ in range(graph.n_sites)]
    for (a, b), (p, q) in zip(graph.ridge_sites.tolist(), graph.ridge_verts.tolist(), strict=True):
        verts[a] += (p, q)
        if b >= 0:
            verts[b] += (p, q)
    polys = []
    for s, vs in enumerate(verts):
        pts = graph.vertices[np.unique(vs)]
        d = pts - graph.sites_uv[s]
        pts = pts[np.argsort(np.arctan2(d[:, 1], d[:, 0]))]
        polys.append(shapely.Polygon(pts) if len(pts) >= 3 else shapely.Polygon())
    poly = getattr(outline, "polygon", outline)
    return shapely.area(shapely.intersection(np.array(polys, dtype=object), poly))


def _components(graph, skind, point_site, kinds, k1, domain, *, boundary: str, opts: dict):
    """Cells -> regions: one per cell (paper), or same-kind components with small ones absorbed."""
    if boundary == "paper":
        return np.arange(graph.n_sites), skind.copy(), 0
    u0, u1, v0, v1 = domain
    area = (u1 - u0) * (v1 - v0)
    comp = region_components(graph.n_sites, graph.adjacency(), skind)
    comp_kind = np.zeros(comp.max() + 1, np.int64)
    comp_kind[comp] = skind
    return absorb_small(
        graph,
        comp,
        comp_kind,
        point_site,
        kinds,
        np.where(k1 > FLAT_K, k1, 0.0),
        min_points=opts["min_region_points"],
        min_area=opts["min_region_share"] * area,
        harmless_area=opts["harmless_share"] * area,
        gentle_k=1.0 / (GENTLE_RADIUS_FACTOR * max(u1 - u0, v1 - v0)),
        cell_area=None if opts.get("outline") is None else _cell_areas_inside(graph, opts["outline"]),
    )


def _ordered(graph, comp, comp_kind) -> _Layout:
    """The partition of the labelled cells with its regions renumbered in the stable order."""
    part0 = partition(graph, comp)
    cen = part0.centroids()
    order = np.lexsort((np.round(cen[:, 0], 9), np.round(cen[:, 1], 9), comp_kind))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    part = Partition(
        domain=part0.domain,
        vertices=part0.vertices,
        edges=part0.edges,
        edge_regions=np.where(part0.edge_regions >= 0, rank[np.maximum(part0.edge_regions, 0)], -1),
        loops=tuple(part0.loops[i] for i in order),
    )
    return _Layout(part, rank[comp], comp_kind[order], cen[order])


def _clipped(lay0: _Layout, outline, sites_uv: np.ndarray) -> tuple[_Layout, Locator, tuple]:
    """The regions clipped to the part's outline, renumbered in the stable order.

    Returns the clipped layout, its :class:`Locator` (-1 outside the outline) and the parent face's
    loops (:func:`freeseg_cad.clip.clip_partition`).
    """
    import shapely

    from .clip import clip_partition

    cp = clip_partition(lay0.part, outline)
    p = cp.partition
    kind = lay0.region_kind[cp.parent]
    cen = p.centroids()
    order = np.lexsort((np.round(cen[:, 0], 9), np.round(cen[:, 1], 9), kind))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    part = Partition(
        domain=p.domain,
        vertices=p.vertices,
        edges=p.edges,
        edge_regions=np.where(p.edge_regions >= 0, rank[np.maximum(p.edge_regions, 0)], -1),
        loops=tuple(p.loops[i] for i in order),
    )
    # what each unclipped region became: one region, pieces, or nothing
    code = np.full(lay0.part.n_regions, -1, np.int64)
    pieces, display = [], np.full(lay0.part.n_regions, -1, np.int64)
    for old in np.unique(cp.parent):
        new = rank[np.flatnonzero(cp.parent == old)]
        display[old] = new.min()
        if len(new) == 1:
            code[old] = new[0]
        else:
            code[old] = -2 - len(pieces)
            pieces.append((np.sort(new), tuple(shapely.Polygon(*_rings_of(part, r)) for r in np.sort(new))))
    loc = Locator(sites_uv, code[lay0.site_region], outline=cp.outline, pieces=tuple(pieces))
    site_region = loc(sites_uv)  # a split region's site belongs to the piece it lies in
    site_region = np.where(site_region >= 0, site_region, display[lay0.site_region])
    return _Layout(part, site_region, kind[order], cen[order]), loc, cp.boundary_loops


def _is_box(outline, domain, rel: float = 1e-12) -> bool:
    """True where the outline is the domain rectangle itself (nothing to clip)."""
    import shapely

    u0, u1, v0, v1 = domain
    box = shapely.box(u0, v0, u1, v1)
    poly = getattr(outline, "polygon", outline)
    same_area = abs(poly.area - box.area) <= rel * box.area
    return not poly.interiors and same_area and poly.difference(box).is_empty


def _rings_of(part: Partition, region: int) -> tuple:
    rings = part.rings(region)
    return rings[0], rings[1:]


def _assign_strays(uv: np.ndarray, point_region: np.ndarray, part: Partition) -> np.ndarray:
    """Points the outline test put outside (within rounding of its edge): the nearest region's."""
    bad = np.flatnonzero(point_region < 0)
    if not len(bad):
        return point_region
    import shapely

    pts = shapely.points(uv[bad])
    polys = [shapely.Polygon(*_rings_of(part, r)) for r in range(part.n_regions)]
    dist = np.stack([shapely.distance(poly, pts) for poly in polys])
    out = point_region.copy()
    out[bad] = np.argmin(dist, axis=0)
    return out


def _regions_of(lay: _Layout, areas, point_region, kinds, k1) -> tuple[tuple, np.ndarray]:
    """The :class:`Region` records (without faces) and the count of points of their own kind."""
    n_reg = lay.part.n_regions
    counts = np.bincount(point_region, minlength=n_reg)
    good = np.bincount(point_region, (kinds == lay.region_kind[point_region]).astype(float), minlength=n_reg)
    kmax = np.zeros(n_reg)
    np.maximum.at(kmax, point_region, np.where(k1 > FLAT_K, k1, 0.0))
    width = max(2, len(str(n_reg)))
    site_ids = np.arange(len(lay.site_region))
    regions = tuple(
        Region(
            id=f"R{r + 1:0{width}d}",
            kind=KINDS[int(lay.region_kind[r])],
            area_mm2=float(areas[r]),
            points=int(counts[r]),
            purity=float(good[r] / counts[r]) if counts[r] else 1.0,
            min_radius_of_curvature_mm=float(1.0 / kmax[r]) if kmax[r] > 0 else None,
            site_indices=site_ids[lay.site_region == r],
            centroid_uv=lay.centroids[r],
        )
        for r in range(n_reg)
    )
    return regions, good


def _layout(uv, kinds, k1, domain, cs, *, boundary, spacing_mm, outline, opts, timings):
    """Sites, their Voronoi graph, the regions as components of same-kind cells, ordered and clipped
    to the outline: (graph, layout, locator or None, parent loops or None, point sites, merged)."""
    t = time.perf_counter()
    sites, site_kind_in = _sites_for(uv, kinds, domain, cs, boundary=boundary, spacing_mm=spacing_mm)
    timings["sites"] = time.perf_counter() - t
    t = time.perf_counter()
    graph = voronoi_graph(sites, domain)
    skind = np.zeros(graph.n_sites, np.int64)
    skind[graph.site_cell] = site_kind_in  # duplicates: the last one's kind (they coincide)
    locator0 = Locator(graph.sites_uv, np.arange(graph.n_sites))
    point_site = locator0(uv)
    timings["locate"] = time.perf_counter() - t
    t = time.perf_counter()
    clip = outline is not None and not _is_box(outline, domain)
    opts = dict(opts, outline=outline if clip else None)
    comp, comp_kind, merged = _components(
        graph, skind, point_site, kinds, k1, domain, boundary=boundary, opts=opts
    )
    lay = _ordered(graph, comp, comp_kind)
    loc, parent_loops = None, None
    if clip:
        lay, loc, parent_loops = _clipped(lay, outline, graph.sites_uv)
    timings["boundary"] = time.perf_counter() - t
    return graph, lay, loc, parent_loops, point_site, merged


def partition_surface(
    surface: BSplineSurface,
    uv,
    kinds,
    k1,
    *,
    clusters: str | int = "auto",
    boundary: str = "refined",
    seed: int = 0,
    max_samples: int = 20000,
    progress: Callable[[str], None] | None = None,
    spacing_mm: float | None = None,
    min_region_points: int = 10,
    min_region_share: float = 5e-4,
    harmless_share: float = 0.01,
    outline=None,
) -> Segmentation:
    """Partition the fitted surface's domain into regions of one kind each (no faces yet).

    Parameters
    ----------
    surface : BSplineSurface
        The fitted graph surface (u = x, v = y, mm); only its domain and areas are used.
    uv : (n, 2) float
        Parameters of the input points, inside ``surface.domain``.
    kinds : (n,) int
        Kind codes (0 convex incl. planar, 1 concave, 2 saddle).
    k1 : (n,) float
        Larger principal curvature, 1/mm (positive = concave).
    clusters : "auto" or int
        Fuzzy c-means clusters per kind (:func:`freeseg_cad.cluster.cluster_kinds`).
    boundary : "refined" or "paper"
        See the module docstring.
    seed : int
        Seeds the sub-sampling and the FCM initialisation: equal seeds, equal results.
    max_samples : int
        Most points clustered per kind (refined mode: at most :data:`REPORT_SAMPLES`, since its
        clusters are only reported).
    progress : callable, optional
        ``progress(message)`` at the start of each stage (:mod:`freeseg_cad.progress`).
    spacing_mm : float, optional
        Refined mode: spacing of the boundary samples (default: the longer domain side / 100, at
        least twice the raster cell, which is ~1.5 point spacings).
    min_region_points, min_region_share : int, float
        Refined mode: regions with fewer points or a smaller share of the domain's (u, v) area
        (5e-4: 5 mm² of a 100 mm part) are merged into a neighbour.
    harmless_share : float
        Refined mode: gently curved (minimum concave radius at least
        :data:`GENTLE_RADIUS_FACTOR` times the longer domain side, or none), impure (purity under
        0.9) regions under this share of the domain's (u, v) area are merged into a neighbour whose
        minimum concave radius shrinks by 20 % at most
        (:func:`freeseg_cad.region_merge.absorb_small`). 0 turns it off.
    outline : freeseg_cad.outline.Outline, optional
        The part's outline: the regions are clipped to it (:func:`freeseg_cad.clip.clip_partition`;
        a region it cuts in pieces becomes one region per piece) and tile it. None: the regions
        tile the domain box.

    Returns
    -------
    Segmentation
        Without faces (``parent_shape`` None); :func:`build_faces` adds them.

    Raises
    ------
    InputError
        No points.
    ValueError
        Bad shapes, codes, options, or points outside the domain.
    """
    if boundary not in BOUNDARY_MODES:
        raise ValueError(f"boundary must be one of {BOUNDARY_MODES}, got {boundary!r}")
    if spacing_mm is not None and not (np.isfinite(spacing_mm) and spacing_mm > 0):
        raise ValueError(f"spacing_mm must be a positive length, got {spacing_mm!r}")
    uv, kinds, k1 = _check_inputs(surface, uv, kinds, k1)
    domain = surface.domain
    timings: dict[str, float] = {}
    say = progress or (lambda message: None)
    paper = boundary == "paper"

    t = time.perf_counter()
    say("segmentation: fuzzy c-means per kind")
    cs = cluster_kinds(
        uv,
        kinds,
        domain,
        clusters=clusters,
        seed=seed,
        cover_patches=paper,
        max_samples=max_samples if paper else min(max_samples, REPORT_SAMPLES),
    )
    timings["cluster"] = time.perf_counter() - t

    say(f"segmentation: {boundary} Voronoi boundaries")
    graph, lay, loc, parent_loops, point_site, merged = _layout(
        uv,
        kinds,
        k1,
        domain,
        cs,
        boundary=boundary,
        spacing_mm=spacing_mm,
        outline=outline,
        opts={
            "min_region_points": min_region_points,
            "min_region_share": min_region_share,
            "harmless_share": harmless_share,
        },
        timings=timings,
    )
    clip = loc is not None
    t = time.perf_counter()
    areas, total = partition_areas(surface, lay.part)
    if clip:
        total = float(np.sum(areas))  # the part, not the domain box
    timings["areas"] = time.perf_counter() - t
    if loc is None:
        point_region = lay.site_region[point_site]
    else:
        point_region = _assign_strays(uv, loc(uv), lay.part)
    regions, good = _regions_of(lay, areas, point_region, kinds, k1)
    return Segmentation(
        regions=regions,
        sites_uv=graph.sites_uv,
        site_kind=lay.region_kind[lay.site_region].astype(np.int8),
        site_region=lay.site_region,
        point_region=point_region,
        cluster_report=tuple(_cluster_summary(kc) for kc in cs.report),
        cluster_fits=cs.report,
        cluster_sites_uv=cs.sites_uv,
        cluster_site_kind=cs.site_kind,
        boundary_mode=boundary,
        parent_area_mm2=float(total),
        partition=lay.part,
        purity=float(good.sum() / len(uv)),
        merged_regions=int(merged),
        timings_s=timings,
        outline=outline,
        parent_loops=parent_loops,
        locator_=loc,
    )


def build_faces(surface: BSplineSurface, segmentation: Segmentation, *, check: bool | str = True):
    """The trimmed faces of a partition: one per region, neighbours sharing their edges.

    Parameters
    ----------
    surface : BSplineSurface
        The surface the segmentation partitions.
    segmentation : Segmentation
    check : bool or "full"
        Check every face (:func:`freeseg_cad.occ.trim.build_trimmed_faces`): ``True`` the
        analyzer's wire and face checks plus every edge's curve check, ``"full"``
        ``BRepCheck_Analyzer`` itself.

    Returns
    -------
    freeseg_cad.occ.trim.TrimmedFaces
        In the segmentation's region order; ``segmentation.with_faces(faces)`` attaches them.

    Raises
    ------
    TrimError
        OpenCascade could not build valid faces.
    """
    from .occ.trim import build_trimmed_faces

    part = segmentation.partition
    return build_trimmed_faces(
        surface,
        part.vertices,
        part.edges,
        part.loops,
        areas=False,
        check=check,
        parent_loops=segmentation.parent_loops,
    )


def segment_surface(
    surface: BSplineSurface, uv, kinds, k1, *, check_faces: bool | str = True, **options
) -> Segmentation:
    """:func:`partition_surface` then :func:`build_faces`: the regions with their trimmed faces.

    ``options`` are :func:`partition_surface`'s; ``check_faces`` is :func:`build_faces`'s ``check``;
    ``timings_s`` gains ``trim`` (the faces).
    Raises what either raises (:class:`~freeseg_cad.errors.TrimError` for invalid faces).
    """
    seg = partition_surface(surface, uv, kinds, k1, **options)
    t = time.perf_counter()
    faced = seg.with_faces(build_faces(surface, seg, check=check_faces))
    return dataclasses.replace(faced, timings_s={**seg.timings_s, "trim": time.perf_counter() - t})
