"""The part's outline from its samples: the xy polygon (outer ring and holes) the regions tile.

A measured part is rarely its bounding square: a round mirror, an L-shaped plate, a plate with a
through-hole. :func:`find_outline` finds the outline from the (x, y) of the samples alone, at the
scale of their local spacing, with shapely 2 (GEOS) and scipy's Delaunay triangulation:

1. **Sites.** Clouds of more than ``max_sites`` (30 000) points are binned on a square grid
   first: a first pass on the bins' sample centroids finds the bins at the edge; the second
   pass uses the centroids of the other bins (weighted by their counts) and, in the bins at the
   edge, the samples extreme in x, y, x + y and x - y, so the outline still passes through the
   outermost samples. Smaller clouds use every sample (weight 1).
2. **Local spacing** ``s`` of every site: ``sqrt(pi / k) * r_k``, with ``r_k`` the distance to
   its ``k = 12``-th nearest site (the side of the square each site would own at that density),
   capped at three times the median (a stray cluster must not bridge the gap to the part).
3. **Alpha shape.** The Delaunay triangles whose circumradius is at most ``alpha_factor`` (3)
   times the median local spacing of their corners are the part; the union of them is the
   sampled area. A gap is a hole when no such triangle spans it (a circle of about three local
   spacings fits in it, four at the edge of a hole). Triangles spanning two measuring lines
   (0.5 mm apart, 0.05 mm along) have a circumradius of a quarter millimetre, well under the
   limit; reflex (inward) corners of the part are cut at about that scale too.
4. **Where the edge lies.** The samples stop short of the real edge: a 1 mm grid clipped to a
   disc loses ~1.4 % of its area if its outermost samples are taken as the edge, rings whose
   outer circle is half a spacing inside the edge 1 %, scattered samples 1.2-2 %. Every sample
   stands for the same area ``1 / rho`` about it, ``rho`` the density well inside the part (the
   weight of the sites 1.5 spacings or more inside the alpha shape over their thirds of their
   triangles), so the outline must enclose ``sum(weights) / rho`` (the *target*). The alpha
   shape's boundary is pushed out by a distance that varies along it: per boundary site, the
   area it is short of (its ``1 / rho`` less its thirds of its triangles) over its share of the
   boundary, averaged within three spacings; that is half the line spacing beyond the first and
   last measuring lines and half the spacing along them beyond their ends. The push is then
   scaled (two or three secant steps) until the area meets the target. So the edge lies half a
   local spacing beyond the outermost samples where they sit in rows (grids, rings, lines),
   and where the samples say it is on average when they are scattered.
5. **Bounding box.** The fitted surface exists only over the samples' bounding box, so the
   outline is clipped to it (``clip_box``), and gaps thinner than half a spacing between the
   outline and the box's sides are filled (the outline reaches the side there). A grid that
   covers its rectangle gives exactly that rectangle; where the first and last rows of samples
   lie half a spacing inside the real edge, the outline stops at them (0.5 % of a 100 mm square
   measured in lines 0.5 mm apart).
6. **Tidy.** Holes smaller than a circle of 1.5 spacings are filled (gaps of a random pattern),
   the largest piece is kept when the samples fall apart, the rings are simplified within
   ``simplify_fraction`` (5 %) of the spacing, then grown by the few hundredths of a spacing
   that take back in the samples the simplification cut off, and oriented: outer
   counter-clockwise, holes clockwise.

Measured (``tests/test_outline.py``, ``benchmarks/bench_outline.py``): the area within 1 % of the
exact part's (most within 0.3 %) for grid, ring, line and scattered samples of square, disc,
L-shaped and holed parts at the densities of issue 12, the same holes, no sample outside.

Notices (:class:`freeseg_cad.notices.Notice`) say where the outline looks suspicious: several
pieces, stray samples, many holes, small holes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .notices import Notice

__all__ = ["Outline", "find_outline", "box_outline", "outline_from_json", "ALPHA_FACTOR"]

#: A Delaunay triangle belongs to the part when its circumradius is at most this many local spacings.
ALPHA_FACTOR = 3.0
#: Clouds of more points are binned to about this many sites.
MAX_SITES = 30_000
#: Neighbours counted for the local spacing.
SPACING_NEIGHBOURS = 12
#: The local spacing is capped at this many times the median one.
SPACING_CAP = 3.0
#: Holes whose area is under that of a circle of this many spacings (radius) are filled.
HOLE_FILL_SPACINGS = 1.5
#: Holes under a circle of this many spacings (radius), just over what makes a hole, get a notice.
SMALL_HOLE_SPACINGS = 1.5 * ALPHA_FACTOR
#: More holes than this get a notice.
MANY_HOLES = 4
#: The density of the samples is counted this many spacings inside the alpha shape.
DEEP_SPACINGS = 1.5
#: The push-out distance is averaged over the boundary within this many spacings.
PUSH_SMOOTHING = 3.0


@dataclass(frozen=True, eq=False)
class Outline:
    """The part's xy outline.

    Attributes
    ----------
    outer : (k, 2) float
        The outer ring, counter-clockwise, mm (the first vertex not repeated).
    holes : tuple of (h, 2) float
        The holes, clockwise, mm.
    area_xy_mm2 : float
        The enclosed plan area (holes excluded), mm².
    spacing_mm : float
        The median local sample spacing the outline was found at (0 for a box), mm.
    polygon : shapely.Polygon
        The same outline as a shapely polygon (oriented as the rings).
    notices : tuple of Notice
        Where the outline looks suspicious (empty for a clean part).
    """

    outer: np.ndarray
    holes: tuple
    area_xy_mm2: float
    spacing_mm: float
    polygon: object
    notices: tuple = ()

    @classmethod
    def from_polygon(cls, polygon, *, spacing_mm: float = 0.0, notices: tuple = ()) -> Outline:
        """An outline from a shapely Polygon (oriented here: outer CCW, holes CW)."""
        import shapely

        if polygon.geom_type != "Polygon" or polygon.is_empty or not polygon.is_valid:
            raise ValueError(f"an outline must be one valid Polygon, got {polygon.geom_type}")
        poly = shapely.orient_polygons(polygon, exterior_cw=False)
        outer = np.asarray(poly.exterior.coords, float)[:-1]
        holes = tuple(np.asarray(r.coords, float)[:-1] for r in poly.interiors)
        return cls(outer, holes, float(poly.area), float(spacing_mm), poly, tuple(notices))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x0, x1, y0, y1)`` of the outer ring, mm (the order of a partition's domain)."""
        x0, y0, x1, y1 = self.polygon.bounds
        return (x0, x1, y0, y1)

    def contains(self, xy) -> np.ndarray:
        """True for the (k, 2) points (mm) inside the outline or on it, (k,) bool."""
        import shapely

        xy = np.asarray(xy, float).reshape(-1, 2)
        return shapely.intersects_xy(self.polygon, xy[:, 0], xy[:, 1])

    def to_json(self) -> dict:
        """The manifest's ``outline``: ``{"outer": [[x, y], ...], "holes": [[[x, y], ...], ...],
        "area_xy_mm2": ...}`` (mm, mm²)."""
        return {
            "outer": self.outer.tolist(),
            "holes": [h.tolist() for h in self.holes],
            "area_xy_mm2": self.area_xy_mm2,
        }


def outline_from_json(d: dict, *, spacing_mm: float = 0.0) -> Outline:
    """The :class:`Outline` a manifest's ``outline`` entry describes (see :meth:`Outline.to_json`)."""
    from shapely.geometry import Polygon

    try:
        poly = Polygon(d["outer"], d.get("holes") or [])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"manifest outline: {exc}; it needs 'outer' [[x, y], ...] and 'holes'") from exc
    if not poly.is_valid or poly.area <= 0:
        raise InputError("manifest outline: the rings do not make a valid polygon")
    return Outline.from_polygon(poly, spacing_mm=spacing_mm)


def box_outline(x0: float, x1: float, y0: float, y1: float) -> Outline:
    """The rectangle ``[x0, x1] x [y0, y1]`` (mm) as an outline (``--outline box``)."""
    from shapely.geometry import box

    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"an outline box needs x1 > x0 and y1 > y0, got {(x0, x1, y0, y1)}")
    return Outline.from_polygon(box(x0, y0, x1, y1))


def find_outline(
    xy,
    *,
    clip_box: tuple[float, float, float, float] | None = None,
    max_sites: int = MAX_SITES,
    alpha_factor: float = ALPHA_FACTOR,
    simplify_fraction: float = 0.05,
) -> Outline:
    """The outline of the part the samples ``xy`` measure (see the module's description).

    Parameters
    ----------
    xy : (n, 2) float
        The samples' (x, y), mm (any order; z is not needed). n >= 3, not all on a line.
    clip_box : (x0, x1, y0, y1), optional
        The outline is clipped to it and filled out to its sides where it comes within half a
        spacing of them; default the samples' bounding box (the fitted surface's domain).
    max_sites : int
        Larger clouds are binned to about this many sites first.
    alpha_factor : float
        The alpha shape's circumradius limit in local spacings (gaps wider than about twice
        this become holes or bays).
    simplify_fraction : float
        The rings are simplified within this fraction of the median spacing.

    Returns
    -------
    Outline
        With ``notices`` where it looks suspicious.

    Raises
    ------
    InputError
        Fewer than 3 distinct samples, non-finite coordinates, or samples all on a line.
    """
    xy = _check_xy(xy)
    if clip_box is None:
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        clip_box = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    sites, weight, bins = _bin(xy, max_sites)
    check = None
    if bins is not None:
        sites, weight, check = _edge_sites(xy, bins)
    spacing = _local_spacing(sites)
    s_med = float(np.median(spacing))
    tri, keep = _alpha_triangles(sites, spacing, alpha_factor)
    alpha, notes = _alpha_shape(sites, tri[keep], weight, s_med)
    kept = tri[keep]
    target = _target_area(sites, weight, kept, alpha, s_med)
    grown = _grow_to_area(sites, kept, weight, spacing, alpha, target)
    poly = _tidy(grown, clip_box, s_med, simplify_fraction)
    poly = _cover_samples(poly, xy if check is None else xy[check], clip_box, s_med)
    notes += _hole_notices(poly, s_med)
    return Outline.from_polygon(poly, spacing_mm=s_med, notices=tuple(notes))


def _check_xy(xy) -> np.ndarray:
    a = np.asarray(xy, dtype=float)
    if a.ndim != 2 or a.shape[1] < 2:
        raise InputError(f"the outline needs (n, 2) sample positions, got shape {a.shape}")
    a = a[:, :2]
    if not np.isfinite(a).all():
        raise InputError("the outline needs finite sample positions: some x or y are NaN or infinite")
    if len(a) < 3 or not (np.ptp(a[:, 0]) > 0 and np.ptp(a[:, 1]) > 0):
        raise InputError("the outline needs at least 3 samples that span an area, not a line or a point")
    ev = np.linalg.eigvalsh(np.cov(a.T))
    if ev[0] <= 1e-18 * ev[1]:
        raise InputError("the samples lie on a line: they measure no area, so there is no outline")
    return a


def _bin(xy: np.ndarray, max_sites: int):
    """Sites (m, 2), their weights (m,) and the bins: every sample (bins None), or one site per
    occupied bin of a square grid (the samples' centroid, weighted by their count). The bins are
    made twice as wide (up to three times) while over a third of them lie at the edge (an
    empty neighbour): bins narrower than the gap between measuring lines leave empty rows."""
    n = len(xy)
    if n <= max_sites:
        return xy, np.ones(n), None
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    cell = float(np.sqrt(np.prod(np.maximum(hi - lo, 1e-12)) / max_sites))
    for _ in range(4):
        ij = np.floor((xy - lo) / cell).astype(np.int64)
        ny = int(ij[:, 1].max()) + 3
        key = (ij[:, 0] + 1) * ny + ij[:, 1] + 1  # a margin of one bin keeps the neighbours' keys apart
        keys, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        ring = np.array([d * ny + e for d in (-1, 0, 1) for e in (-1, 0, 1) if d or e])
        edge = ~np.isin(keys[:, None] + ring, keys).all(axis=1)
        if edge.mean() <= 1 / 3:
            break
        cell *= 2.0
    cx = np.bincount(inv, xy[:, 0]) / cnt
    cy = np.bincount(inv, xy[:, 1]) / cnt
    return np.column_stack([cx, cy]), cnt.astype(float), (keys, inv, ny, np.flatnonzero(edge))


def _edge_sites(xy: np.ndarray, bins):
    """Sites of binned samples: the centroids of the inner bins, and in the bins at the edge (with
    an empty neighbour) and their eight neighbours the samples extreme in x, y, x + y and x - y,
    so that the outline passes through the outermost samples, not through centroids. Each bin's
    count is shared among its sites. Also which samples lie in those bins (n,) bool."""
    keys, inv, ny, edge_bins = bins
    near = (keys[edge_bins][:, None] + np.array([d * ny + e for d in (-1, 0, 1) for e in (-1, 0, 1)])).ravel()
    at_edge = np.isin(keys, near)
    cnt = np.bincount(inv, minlength=len(keys)).astype(float)
    inner = np.flatnonzero(~at_edge)
    cx = np.bincount(inv, xy[:, 0], minlength=len(keys)) / np.maximum(cnt, 1)
    cy = np.bincount(inv, xy[:, 1], minlength=len(keys)) / np.maximum(cnt, 1)
    idx = np.flatnonzero(at_edge[inv])
    b = inv[idx]
    pick = []
    for proj in (xy[idx, 0], xy[idx, 1], xy[idx, 0] + xy[idx, 1], xy[idx, 0] - xy[idx, 1]):
        order = np.lexsort((proj, b))
        first = np.flatnonzero(np.r_[True, b[order][1:] != b[order][:-1]])
        last = np.r_[first[1:] - 1, len(order) - 1]
        pick += [idx[order[first]], idx[order[last]]]
    extremes = np.unique(np.concatenate(pick))
    per_bin = np.bincount(inv[extremes], minlength=len(keys))
    sites = np.concatenate([np.column_stack([cx[inner], cy[inner]]), xy[extremes]])
    weight = np.concatenate([cnt[inner], cnt[inv[extremes]] / per_bin[inv[extremes]]])
    return sites, weight, at_edge[inv]


def _local_spacing(sites: np.ndarray) -> np.ndarray:
    """``sqrt(pi / k) * r_k`` per site, (m,) mm (the side of the square a site owns)."""
    from scipy.spatial import cKDTree

    k = min(SPACING_NEIGHBOURS, len(sites) - 1)
    d, _ = cKDTree(sites).query(sites, k + 1)
    s = np.sqrt(np.pi / k) * d[:, -1]
    # a few samples far from the rest (a stray cluster) must not bridge the gap to the part
    return np.minimum(s, SPACING_CAP * np.median(s))


def _alpha_triangles(sites, spacing, alpha_factor) -> tuple[np.ndarray, np.ndarray]:
    """Delaunay triangles (t, 3) and which of them are the part (t,) bool."""
    from scipy.spatial import Delaunay, QhullError

    # a jitter of a thousandth of the spacing keeps qhull off the degenerate (co-circular) case of
    # a regular grid, which costs it 2-3x; the triangles are measured on the exact sites
    rng = np.random.default_rng(0)
    jitter = 1e-3 * float(np.median(spacing)) * rng.uniform(-1.0, 1.0, sites.shape)
    try:
        tri = Delaunay(sites + jitter).simplices
    except QhullError as exc:
        raise InputError("the samples lie on a line: they measure no area, so there is no outline") from exc
    a, b, c = sites[tri[:, 0]], sites[tri[:, 1]], sites[tri[:, 2]]
    la, lb, lc = (np.linalg.norm(p - q, axis=1) for p, q in ((b, c), (c, a), (a, b)))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    radius = la * lb * lc / np.maximum(2.0 * cross, 1e-300)
    st = spacing[tri]
    median = st.sum(axis=1) - st.max(axis=1) - st.min(axis=1)
    keep = (radius <= alpha_factor * median) & (cross > 0)
    if not keep.any():
        raise InputError("the samples are too sparse or too irregular to find the part's outline")
    return tri, keep


def _alpha_shape(sites, kept, weight, s_med) -> tuple[object, list]:
    """The union of the kept triangles: its largest piece, and notices about the rest."""
    import shapely

    union = shapely.build_area(shapely.multilinestrings(sites[_boundary_edges(kept, len(sites))]))
    pieces = sorted(shapely.get_parts(union), key=lambda g: -g.area)
    notes = []
    main = pieces[0]
    stray = int(round(weight.sum() - weight[np.unique(kept)].sum()))
    if len(pieces) > 1:
        inside = shapely.intersects_xy(main.buffer(1e-6 * s_med), sites[:, 0], sites[:, 1])
        share = float(weight[inside].sum() / weight.sum())
        notes.append(
            Notice(
                "outline_pieces",
                f"the samples fall apart into {len(pieces)} separate pieces; the outline is the largest, "
                f"with {share:.1%} of the samples, and the others are left out: check for stray or "
                "misplaced scans, or give --outline box to keep the whole rectangle",
            )
        )
    if stray:
        notes.append(
            Notice(
                "outline_stray_samples",
                f"{stray} samples lie more than {ALPHA_FACTOR:g} spacings away from any other and "
                "are outside "
                "the outline: they may be spikes or fixture points; remove them or give --outline box",
            )
        )
    return main, notes


def _target_area(sites, weight, kept, alpha, s_med) -> float:
    """The area the samples of the alpha shape stand for: their weight over the density inside
    (the weight of the sites at least ``DEEP_SPACINGS`` spacings inside, over their shares of the
    triangles: counting sites in a region instead would alias with rows of samples)."""
    import shapely

    a, b, c = sites[kept[:, 0]], sites[kept[:, 1]], sites[kept[:, 2]]
    area = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    share = np.bincount(kept.ravel(), np.repeat(area / 3.0, 3), minlength=len(sites))
    on = shapely.intersects_xy(alpha.buffer(1e-6 * s_med), sites[:, 0], sites[:, 1]) & (share > 0)
    deep = alpha.buffer(-DEEP_SPACINGS * s_med)
    if deep.area > 0.05 * alpha.area:
        inner = shapely.contains_xy(deep, sites[:, 0], sites[:, 1])
        if share[inner].sum() > 0:
            return float(weight[on].sum() * share[inner].sum() / weight[inner].sum())
    return float(alpha.area)  # too thin to tell the density: the outermost samples are the edge


def _boundary_edges(kept: np.ndarray, n: int) -> np.ndarray:
    """The edges (b, 2) that only one of the triangles ``kept`` has: the alpha shape's boundary."""
    e = np.sort(np.concatenate([kept[:, [0, 1]], kept[:, [1, 2]], kept[:, [2, 0]]]), axis=1).astype(np.int64)
    key, count = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    return np.column_stack([key[count == 1] // n, key[count == 1] % n])


def _boundary(sites, kept, weight, spacing):
    """Boundary edges (b, 2) of the kept triangles and a push-out distance per site (m,), mm."""
    from scipy.spatial import cKDTree

    n = len(sites)
    a, b, c = sites[kept[:, 0]], sites[kept[:, 1]], sites[kept[:, 2]]
    area = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    share = np.bincount(kept.ravel(), np.repeat(area / 3.0, 3), minlength=n)
    edges = _boundary_edges(kept, n)
    bv = np.unique(edges)
    inner = np.setdiff1d(np.unique(kept), bv)
    length = np.linalg.norm(sites[edges[:, 0]] - sites[edges[:, 1]], axis=1)
    ell = np.bincount(edges.ravel(), np.repeat(length / 2.0, 2), minlength=n)[bv]
    if len(inner) >= 4:
        _, j = cKDTree(sites[inner]).query(sites[bv], min(16, len(inner)))
        own = weight[bv] * share[inner][j].sum(axis=1) / weight[inner][j].sum(axis=1)
    else:
        own = share[bv] * 2.0
    short = np.maximum(own - share[bv], 0.0)
    # the push-out varies along the boundary: the area short over the length, within 3 spacings
    tree = cKDTree(sites[bv])
    near = tree.query_ball_point(sites[bv], PUSH_SMOOTHING * spacing[bv])
    counts = np.fromiter((len(k) for k in near), np.int64, len(near))
    flat = np.fromiter((j for k in near for j in k), np.int64, int(counts.sum()))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    tot_short = np.add.reduceat(short[flat], starts)
    tot_len = np.add.reduceat(ell[flat], starts)
    push = np.zeros(n)
    push[bv] = np.minimum(tot_short / np.maximum(tot_len, 1e-300), 2.0 * spacing[bv])
    return edges, push


_ARC = 4  # quarter-circle segments of the discs whose hulls push the boundary out


def _grown(sites, edges, push, scale, alpha):
    """The alpha shape with every boundary edge widened to the hull of discs of ``scale * push``."""
    import shapely

    ang = np.arange(4 * _ARC) * (np.pi / (2 * _ARC))
    circle = np.column_stack([np.cos(ang), np.sin(ang)])
    ra, rb = scale * push[edges[:, 0]], scale * push[edges[:, 1]]
    ok = np.maximum(ra, rb) > 0
    pa = sites[edges[ok, 0]][:, None, :] + ra[ok][:, None, None] * circle
    pb = sites[edges[ok, 1]][:, None, :] + rb[ok][:, None, None] * circle
    hulls = shapely.convex_hull(shapely.multipoints(np.concatenate([pa, pb], axis=1)))
    hulls = hulls[shapely.get_type_id(hulls) == 3]
    grown = shapely.union_all(np.concatenate([[alpha], hulls]))
    parts = sorted(shapely.get_parts(grown), key=lambda g: -g.area)
    return parts[0]


def _grow_to_area(sites, kept, weight, spacing, alpha, target: float):
    """The alpha shape pushed out so that its area meets ``target`` (secant steps on the scale)."""
    edges, push = _boundary(sites, kept, weight, spacing)
    if target <= alpha.area or not push.any():
        return alpha
    c0, a0 = 0.0, alpha.area
    c1 = 1.0
    g1 = _grown(sites, edges, push, c1, alpha)
    for _ in range(3):
        a1 = g1.area
        if abs(a1 - target) <= 1e-4 * target or a1 == a0:
            break
        c2 = float(np.clip(c1 + (target - a1) * (c1 - c0) / (a1 - a0), 0.0, 4.0))
        c0, a0, c1 = c1, a1, c2
        g1 = _grown(sites, edges, push, c1, alpha)
    return g1


def _tidy(poly, clip_box, s_med: float, simplify_fraction: float):
    """Clipped to the box (filled out to it within half a spacing), small holes filled, simplified."""
    import shapely
    from shapely.geometry import Polygon, box

    x0, x1, y0, y1 = clip_box
    frame = box(x0, y0, x1, y1)
    # needles and slits narrower than a fifth of a spacing (where the pushed-out discs of two
    # neighbours barely meet) go: an opening and a closing (mitred: corners stay sharp)
    r = 0.1 * s_med
    for step in (-r, 2 * r, -r):
        poly = poly.buffer(step, join_style="mitre")
    poly = _largest(poly.intersection(frame))
    # gaps thinner than half a spacing between the outline and the box's sides are filled: the
    # outline reaches the side there (scattered samples stop a random distance short of it)
    tol = 0.5 * s_med
    gap = frame.difference(poly)
    thin = gap.difference(gap.buffer(-tol / 2, join_style="mitre").buffer(tol / 2, join_style="mitre"))
    band = frame.difference(frame.buffer(-tol, join_style="mitre"))
    fill = [g for g in shapely.get_parts(thin.intersection(band)) if g.area > 0.01 * tol * tol]
    poly = _largest(shapely.union_all([poly, *fill]).intersection(frame))
    if poly.area >= frame.area * (1.0 - 1e-9):
        return frame
    keep = [r for r in poly.interiors if Polygon(r).area >= np.pi * (HOLE_FILL_SPACINGS * s_med) ** 2]
    poly = Polygon(poly.exterior, keep)
    poly = _largest(shapely.make_valid(poly.simplify(simplify_fraction * s_med, preserve_topology=True)))
    return shapely.orient_polygons(_despike(poly), exterior_cw=False)


def _despike(poly, max_turn_deg: float = 170.0):
    """The polygon without vertices where its ring turns back on itself (a zero-width needle the
    simplification can leave): trimmed faces call such a wire self-intersecting."""
    from shapely.geometry import Polygon

    def clean(ring):
        c = np.asarray(ring.coords, float)[:-1]
        while len(c) > 3:
            d = np.roll(c, -1, axis=0) - c
            dn = np.roll(d, 1, axis=0)  # the segment arriving at each vertex
            cross = dn[:, 0] * d[:, 1] - dn[:, 1] * d[:, 0]
            turn = np.degrees(np.abs(np.arctan2(cross, (dn * d).sum(axis=1))))
            bad = np.flatnonzero(turn > max_turn_deg)
            if not len(bad):
                break
            c = np.delete(c, bad[0], axis=0)
        return c

    out = Polygon(clean(poly.exterior), [clean(r) for r in poly.interiors])
    return out if out.is_valid else poly


def _cover_samples(poly, xy: np.ndarray, clip_box, s_med: float):
    """The outline grown just enough to take in the samples just outside it (within a spacing:
    cut off by the simplification, a few hundredths of a spacing, or between binned sites); stray
    samples farther out stay out."""
    import shapely

    x0, x1, y0, y1 = clip_box
    shapely.prepare(poly)
    inside_box = (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
    out = np.flatnonzero(inside_box & ~shapely.intersects_xy(poly, xy[:, 0], xy[:, 1]))
    if len(out) == 0:
        return poly
    d = shapely.distance(poly, shapely.points(xy[out]))
    d = d[d <= s_med]
    if len(d) == 0:
        return poly
    grown = poly.buffer(float(d.max()) * (1 + 1e-6) + 1e-9 * s_med, join_style="mitre", mitre_limit=2.0)
    grown = _largest(grown.intersection(shapely.box(x0, y0, x1, y1)))
    return shapely.orient_polygons(grown, exterior_cw=False)


def _largest(geom):
    import shapely

    parts = [g for g in shapely.get_parts(geom) if g.geom_type == "Polygon"]
    if not parts:
        raise InputError("the samples' outline vanished when clipped to the fitted surface's domain")
    return max(parts, key=lambda g: g.area)


def _hole_notices(poly, s_med: float) -> list:
    from shapely.geometry import Polygon

    areas = sorted(Polygon(r).area for r in poly.interiors)
    notes = []
    if len(areas) > MANY_HOLES:
        notes.append(
            Notice(
                "outline_many_holes",
                f"the outline has {len(areas)} holes (gaps in the samples wider than about "
                f"{2 * ALPHA_FACTOR:g} spacings): if the part has fewer, the measurement left gaps "
                "(shadowed or missing scan lines) that are now left unsurfaced; remeasure them or give "
                "--outline box",
            )
        )
    small = [a for a in areas if a < np.pi * (SMALL_HOLE_SPACINGS * s_med) ** 2]
    if small:
        notes.append(
            Notice(
                "outline_small_holes",
                f"{len(small)} of the outline's holes are small (the smallest {small[0]:.3g} mm², a few "
                f"spacings of {s_med:.3g} mm across): real holes, or gaps in the measurement? Gaps "
                "are left unsurfaced; remeasure them or give --outline box",
            )
        )
    return notes
