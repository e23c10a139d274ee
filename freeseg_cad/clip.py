"""The partition clipped to the part's outline (numpy, scipy and shapely; no OpenCascade).

A :class:`freeseg_cad.boundary.Partition` covers the domain box. :func:`clip_partition` intersects
it with the outline (outer ring and holes, :class:`freeseg_cad.outline.Outline` or a shapely
Polygon) and keeps every invariant of a partition, so that the trimmer builds valid faces that
share their edges:

- every edge of the partition is cut to the outline (shapely: segment ∩ polygon); its pieces
  keep the regions on their two sides, except where a piece runs along the outline (a side of
  the domain box that is the outline's edge too), where the side outside becomes -1;
- the outline's rings are split at every point where an edge meets them; the stretches no edge
  runs along become new edges, with the region they cross on the left (the outline's outer ring
  counter-clockwise, its holes clockwise: the part on the left) and -1 on the right;
- vertices closer than ``tol_rel`` (1e-9) of the domain size are merged, edges that collapse
  are dropped, so neighbours share their edges exactly and no near-duplicate vertices remain;
- each region's loops are walked again (:func:`freeseg_cad.pslg.face_loops`).

**A region the outline cuts into pieces is split**: each piece becomes a region of its own (one
outer loop per region, as the trimmer builds one face per region), and
:attr:`ClippedPartition.parent` says which input region each came from (its kind, cluster and
CAM plan are the parent's). Regions wholly outside the outline are dropped
(:attr:`ClippedPartition.dropped`), and so are slivers under ``tol_rel^2`` of the domain's
area that the cut leaves. The clipped regions tile the outline: their areas sum to its area.
:attr:`ClippedPartition.boundary_loops` are the outline as signed references to the
partition's boundary edges: the wires of the parent face (:func:`freeseg_cad.occ.trim.build_trimmed_faces`
``parent_loops``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .boundary import Partition
from .pslg import face_loops

__all__ = ["ClippedPartition", "clip_partition", "boundary_loops"]


@dataclass(frozen=True, eq=False)
class ClippedPartition:
    """A partition clipped to an outline.

    Attributes
    ----------
    partition : Partition
        The clipped regions (same domain as the input).
    parent : (r,) int
        For every clipped region, the index of the input region it is (a piece of).
    dropped : tuple of int
        Input regions wholly outside the outline (or left as slivers), in increasing order.
    outline : shapely.Polygon
        The outline used: the given one within the domain box, outer CCW, holes CW.
    boundary_loops : tuple of (k,) int
        The clipped partition's outer boundary as loops of signed edge references (the outer
        loop counter-clockwise first, then the holes clockwise): the parent face's wires.
    """

    partition: Partition
    parent: np.ndarray
    dropped: tuple
    outline: object
    boundary_loops: tuple

    @functools.cached_property
    def _pieces(self) -> dict:
        """Per input region split into several clipped ones: their indices and polygons."""

        out = {}
        for old in np.unique(self.parent):
            idx = np.flatnonzero(self.parent == old)
            if len(idx) > 1:
                polys = [_polygon(self.partition, i) for i in idx]
                out[int(old)] = (idx, polys)
        return out

    def region_of(self, xy, input_region) -> np.ndarray:
        """The clipped region of points whose region in the input partition is known.

        Parameters
        ----------
        xy : (k, 2) float
            Points, mm.
        input_region : (k,) int
            Their regions in the input partition (e.g. :class:`freeseg_cad.locate.Locator`).

        Returns
        -------
        (k,) int
            The clipped region, -1 outside the outline (or in a dropped region).
        """
        import shapely

        xy = np.asarray(xy, float).reshape(-1, 2)
        old = np.asarray(input_region, np.int64).reshape(-1)
        n_old = int(max(self.parent.max(initial=-1), old.max(initial=-1))) + 1
        lookup = np.full(n_old + 1, -1, np.int64)
        lookup[self.parent] = np.arange(len(self.parent))
        out = np.where(old >= 0, lookup[np.where(old >= 0, old, n_old)], -1)
        for o, (idx, polys) in self._pieces.items():
            sel = np.flatnonzero(old == o)
            out[sel] = -1
            for i, poly in zip(idx, polys, strict=True):
                hit = shapely.intersects_xy(poly, xy[sel, 0], xy[sel, 1]) & (out[sel] < 0)
                out[sel[hit]] = i
        inside = shapely.intersects_xy(self.outline, xy[:, 0], xy[:, 1])
        return np.where(inside, out, -1)


def boundary_loops(part: Partition) -> tuple:
    """The outer boundary of the union of a partition's regions, as loops of signed references to
    its edges (those with -1 on the right): the outer loop counter-clockwise first, then the holes
    clockwise (the union on the left of every loop)."""
    regs = np.where(part.edge_regions >= 0, 0, -1)
    regs[regs[:, 0] == regs[:, 1]] = -1  # interior edges belong to no loop of the union
    loops = face_loops(part.vertices, part.edges, regs, 1)[0]
    outer = sorted((lp for lp in loops if lp[0] > 0), key=lambda lp: -lp[0])
    holes = sorted((lp for lp in loops if lp[0] <= 0), key=lambda lp: lp[0])
    return tuple(lp[1] for lp in outer + holes)


def clip_partition(part: Partition, outline, *, tol_rel: float = 1e-9) -> ClippedPartition:
    """``part`` intersected with ``outline`` (see the module's description).

    Parameters
    ----------
    part : Partition
        Regions covering the domain box.
    outline : Outline or shapely.Polygon
        The part's outline, mm; only its part within the domain box counts.
    tol_rel : float
        Vertices closer than ``tol_rel`` times the domain's longer side are one vertex.

    Returns
    -------
    ClippedPartition

    Raises
    ------
    ValueError
        The outline misses the domain, or the clipped regions do not close into loops.
    """
    u0, u1, v0, v1 = part.domain
    tol = tol_rel * max(u1 - u0, v1 - v0)
    poly = _outline_in_box(getattr(outline, "polygon", outline), part.domain)
    pieces, on_ring = _edge_pieces(part, poly, tol)
    ring_edges = _ring_edges(part, poly, on_ring, pieces, tol)
    segs = np.concatenate([pieces[0], ring_edges[0]])
    V, E, R = _merge(segs, np.concatenate([pieces[1], ring_edges[1]]), tol)
    loops = face_loops(V, E, R, part.n_regions)
    tiny = [r for r, lps in enumerate(loops) if sum(a for a, _ in lps) <= tol * tol]
    if tiny:  # slivers the cut leaves: outside now
        R = np.where(np.isin(R, tiny), -1, R)
        keep = (R >= 0).any(axis=1)
        E, R = E[keep], R[keep]
        loops = face_loops(V, E, R, part.n_regions)
    new_loops, parent = _split_pieces(V, E, loops, min_area=(1e3 * tol) ** 2)
    E, R = _relabel(E, new_loops)
    keep = (R >= 0).any(axis=1)  # the edges of sliver pieces left out
    E, R = E[keep], R[keep]
    remap = np.cumsum(keep) - 1
    new_loops = [
        tuple(
            np.where(lp >= 0, remap[np.where(lp >= 0, lp, 0)], ~remap[np.where(lp < 0, ~lp, 0)])
            for lp in map(np.asarray, lps)
        )
        for lps in new_loops
    ]
    used, inv = np.unique(E.ravel(), return_inverse=True)
    V, E = V[used], inv.reshape(-1, 2)
    clipped = Partition(domain=part.domain, vertices=V, edges=E, edge_regions=R, loops=tuple(new_loops))
    dropped = tuple(int(r) for r in np.setdiff1d(np.arange(part.n_regions), parent))
    return ClippedPartition(clipped, np.asarray(parent, np.int64), dropped, poly, boundary_loops(clipped))


def _polygon(part: Partition, region: int):
    import shapely

    rings = part.rings(region)
    return shapely.Polygon(rings[0], rings[1:])


def _outline_in_box(polygon, domain):
    import shapely

    u0, u1, v0, v1 = domain
    if polygon is None or polygon.is_empty:
        raise ValueError("the outline is empty")
    clipped = polygon.intersection(shapely.box(u0, v0, u1, v1))
    parts = [g for g in shapely.get_parts(clipped) if g.geom_type == "Polygon" and g.area > 0]
    if not parts:
        raise ValueError(f"the outline does not overlap the partition's domain {domain}")
    return shapely.orient_polygons(max(parts, key=lambda g: g.area), exterior_cw=False)


def _edge_pieces(part: Partition, poly, tol: float):
    """The pieces of the partition's edges inside the outline: ``(segments (p, 2, 2), regions
    (p, 2))``, and the points where edges meet the outline's boundary (q, 2)."""
    import shapely

    V, E = part.vertices, part.edges
    P, Q = V[E[:, 0]], V[E[:, 1]]
    hits = shapely.intersection(shapely.linestrings(np.stack([P, Q], axis=1)), poly)
    ring = poly.boundary
    shapely.prepare(ring)
    segs, regs, touch = [], [], []
    for e in np.flatnonzero(~shapely.is_empty(hits)):
        d = Q[e] - P[e]
        L2 = float(d @ d)
        for g in shapely.get_parts(hits[e]):
            if g.geom_type == "Point":
                touch.append(shapely.get_coordinates(g)[0])
                continue
            c = shapely.get_coordinates(g)
            a, b = c[0], c[-1]
            if ((b - a) @ d) < 0:
                a, b = b, a
            if np.hypot(*(b - a)) <= tol:
                continue
            # end points on the edge's own vertices stay exact
            a = P[e] if np.hypot(*(a - P[e])) <= tol else Q[e] if np.hypot(*(a - Q[e])) <= tol else a
            b = Q[e] if np.hypot(*(b - Q[e])) <= tol else P[e] if np.hypot(*(b - P[e])) <= tol else b
            left, right = part.edge_regions[e]
            mid = 0.5 * (a + b)
            if shapely.distance(ring, shapely.Point(mid)) <= tol:  # along the outline
                n = np.array([-d[1], d[0]]) / np.sqrt(L2)
                if shapely.intersects_xy(poly, *(mid + 1e3 * tol * n)):
                    left_in, right_in = True, False
                else:
                    left_in, right_in = False, True
                left, right = (left if left_in else -1), (right if right_in else -1)
            if left < 0 and right < 0:
                continue
            segs.append((a, b))
            regs.append((left, right))
            touch += [p for p in (a, b) if shapely.distance(ring, shapely.Point(p)) <= tol]
    segs = np.asarray(segs, float).reshape(-1, 2, 2)
    regs = np.asarray(regs, np.int64).reshape(-1, 2)
    return (segs, regs), np.asarray(touch, float).reshape(-1, 2)


def _ring_edges(part: Partition, poly, on_ring: np.ndarray, pieces, tol: float):
    """The stretches of the outline's rings no partition edge runs along, split where edges meet
    them: ``(segments (s, 2, 2), regions (s, 2))``, the region they cross on the left."""
    import shapely

    segs, regs = pieces
    sides = segs[(regs < 0).any(axis=1)]
    along = shapely.multilinestrings(sides) if len(sides) else None
    if along is not None:
        shapely.prepare(along)
    out = []
    for ring in [poly.exterior, *poly.interiors]:
        c = np.asarray(ring.coords, float)[:-1]
        line = shapely.LinearRing(c)
        s_vert = shapely.line_locate_point(line, shapely.points(c))
        near = on_ring[shapely.distance(line, shapely.points(on_ring)) <= tol] if len(on_ring) else on_ring
        s_cut = shapely.line_locate_point(line, shapely.points(near)) if len(near) else np.zeros(0)
        s_all = np.concatenate([s_vert, s_cut])
        pts = np.concatenate([c, near])
        order = np.argsort(s_all, kind="stable")
        s_all, pts = s_all[order], pts[order]
        keep = np.r_[True, np.diff(s_all) > tol]
        s_all, pts = s_all[keep], pts[keep]
        a, b = pts, np.roll(pts, -1, axis=0)
        ok = np.hypot(*(b - a).T) > tol
        out += [(p, q) for p, q in zip(a[ok], b[ok], strict=True)]
    segs_r = np.asarray(out, float).reshape(-1, 2, 2)
    if along is not None and len(segs_r):
        mids = shapely.points(segs_r.mean(axis=1))
        segs_r = segs_r[shapely.distance(along, mids) > tol]
    left = _locate(part, segs_r, tol)
    ok = left >= 0
    return segs_r[ok], np.column_stack([left[ok], np.full(int(ok.sum()), -1)])


def _locate(part: Partition, segs: np.ndarray, tol: float) -> np.ndarray:
    """The input region left of the midpoint of every segment (a point just inside), (s,) int."""
    import shapely

    if not len(segs):
        return np.zeros(0, np.int64)
    d = segs[:, 1] - segs[:, 0]
    n = np.column_stack([-d[:, 1], d[:, 0]]) / np.hypot(*d.T)[:, None]
    probe = shapely.points(segs.mean(axis=1) + 1e3 * tol * n)
    polys = [_polygon(part, i) for i in range(part.n_regions)]
    tree = shapely.STRtree(polys)
    pt_idx, poly_idx = tree.query(probe, predicate="intersects")
    out = np.full(len(segs), -1, np.int64)
    out[pt_idx[::-1]] = poly_idx[::-1]  # the first region found wins
    return out


def _merge(segs: np.ndarray, regs: np.ndarray, tol: float):
    """Vertices (nv, 2) of the segments with those closer than ``tol`` merged, edges (ne, 2)
    without collapsed or repeated ones, their regions (ne, 2), a region on the left."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pts = segs.reshape(-1, 2)
    pairs = cKDTree(pts).query_pairs(tol, output_type="ndarray")
    n = len(pts)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    first = np.full(comp.max() + 1, -1)
    first[comp[::-1]] = np.arange(n)[::-1]
    V = pts[first]
    E = comp.reshape(-1, 2)
    ok = E[:, 0] != E[:, 1]
    E, R = E[ok], regs[ok]
    key = np.sort(E, axis=1)
    _, uniq = np.unique(key, axis=0, return_index=True)
    E, R = E[np.sort(uniq)], R[np.sort(uniq)]
    flip = R[:, 0] < 0
    E[flip], R[flip] = E[flip][:, ::-1], R[flip][:, ::-1]
    return V, E, R


def _loop_vertices(E: np.ndarray, refs: np.ndarray) -> np.ndarray:
    refs = np.asarray(refs)
    return np.where(refs >= 0, E[np.where(refs >= 0, refs, 0), 0], E[np.where(refs < 0, ~refs, 0), 1])


def _relabel(E: np.ndarray, loops: list) -> tuple[np.ndarray, np.ndarray]:
    """Edges (a region on the left) and their regions from the regions' loops."""
    R = np.full((len(E), 2), -1, np.int64)
    for r, lps in enumerate(loops):
        for lp in lps:
            lp = np.asarray(lp)
            R[lp[lp >= 0], 0] = r
            R[~lp[lp < 0], 1] = r
    E = E.copy()
    flip = R[:, 0] < 0
    E[flip], R[flip] = E[flip][:, ::-1], R[flip][:, ::-1]
    return E, R


def _split_pieces(V: np.ndarray, E: np.ndarray, loops: list, *, min_area: float):
    """One region per outer loop (with the holes inside it): its loops, and its input region.
    Pieces under ``min_area`` (slivers the cut leaves) are left out."""
    import shapely

    new_loops, parent = [], []
    for r, lps in enumerate(loops):
        outers = sorted((lp for lp in lps if lp[0] > min_area), key=lambda lp: -lp[0])
        holes = [lp for lp in lps if lp[0] <= 0]
        rings = [shapely.Polygon(V[_loop_vertices(E, lp[1])]) for lp in outers]
        mine: list[list] = [[] for _ in outers]
        for h in holes:
            hp = shapely.Polygon(V[_loop_vertices(E, h[1])])
            cand = [i for i, o in enumerate(rings) if o.covers(hp)] or list(range(len(outers)))
            mine[min(cand, key=lambda i: outers[i][0])].append(h)
        for o, hs in zip(outers, mine, strict=True):
            new_loops.append(tuple([o[1]] + [h[1] for h in sorted(hs, key=lambda lp: lp[0])]))
            parent.append(r)
    return new_loops, parent
