"""Voronoi partition of the parameter domain into regions (paper, section 5.3), numpy/scipy only.

The diagram of the sites is built with ``scipy.spatial.Voronoi`` on the sites and their mirror
images across the four sides of the domain rectangle: the bisector of a site and its mirror is the
side itself, so every cell of an original site comes out bounded and clipped to the rectangle
exactly, with no rays to cut (:func:`voronoi_graph`). Sites on or outside the boundary are pulled
``1e-6`` of the domain size inside first, and coincident sites are merged.

A partition (:class:`Partition`) is a planar straight-line graph of the regions, each a union of
cells: every edge is stored once with the region on its left and on its right (-1 outside the
domain), interior edges have a region on both sides, the domain sides are split where ridges end,
and each region lists its boundary loops as signed edge references (``e`` forward, ``~e``
reversed), the outer loop counter-clockwise first and its holes clockwise after. The trimmer builds
every edge once from this and hands it reversed to the neighbour.

Numerical hygiene: vertices within ``tol = 1e-9 * domain size`` of a side are snapped onto it,
vertices closer than ``tol`` to one another are merged, and the ridges that collapse to a point are
dropped. Consecutive collinear edges between the same two regions are joined (the domain sides
mostly), so a region's stretch of a side is one edge.

Refined mode (beyond the paper): :func:`refined_sites` places sites in mirrored pairs across the
boundaries between kinds, plus a coarse :func:`lattice_sites` fill, and :func:`region_components`
merges the cells of one kind that touch (connected components of the cell adjacency restricted to
equal labels); see :mod:`freeseg_cad.regions`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .pslg import face_loops, ring_area, ring_centroid

__all__ = [
    "VoronoiGraph",
    "Partition",
    "voronoi_graph",
    "lattice_sites",
    "region_components",
    "partition",
    "ring_area",
    "ring_centroid",
    "RefinedSites",
    "refined_sites",
]


def _check_domain(domain) -> tuple[float, float, float, float]:
    u0, u1, v0, v1 = (float(x) for x in domain)
    if not (np.isfinite([u0, u1, v0, v1]).all() and u1 > u0 and v1 > v0):
        raise ValueError(f"domain must be (u0, u1, v0, v1) with u1 > u0 and v1 > v0, got {domain}")
    return u0, u1, v0, v1


@dataclass(frozen=True, eq=False)
class VoronoiGraph:
    """The Voronoi diagram of sites clipped to the domain rectangle.

    Attributes
    ----------
    domain : (u0, u1, v0, v1)
    sites_uv : (s, 2) float
        The distinct sites (after clamping into the domain and merging coincident ones), mm.
    site_cell : (m,) int
        For each input site, its index among ``sites_uv``.
    vertices : (nv, 2) float
        Cell corners, mm; those on the domain sides lie on them exactly.
    ridge_sites : (nr, 2) int
        ``(a, b)``: the sites either side of each ridge; ``b = -1`` for a piece of domain side.
    ridge_verts : (nr, 2) int
        The ridge's end vertices, ordered so that site ``a`` is on the left.
    tol : float
        Vertex merge tolerance, mm.
    """

    domain: tuple
    sites_uv: np.ndarray
    site_cell: np.ndarray
    vertices: np.ndarray
    ridge_sites: np.ndarray
    ridge_verts: np.ndarray
    tol: float

    @property
    def n_sites(self) -> int:
        return len(self.sites_uv)

    def ridge_lengths(self) -> np.ndarray:
        """Length of every ridge, (nr,) mm."""
        p = self.vertices[self.ridge_verts]
        return np.hypot(*(p[:, 1] - p[:, 0]).T)

    def cell_areas(self) -> np.ndarray:
        """Area of every cell, (s,) mm² (triangles site-ridge, all cells are convex)."""
        p = self.vertices[self.ridge_verts[:, 0]]
        q = self.vertices[self.ridge_verts[:, 1]]
        s = self.sites_uv[self.ridge_sites[:, 0]]
        tri = 0.5 * ((p[:, 0] - s[:, 0]) * (q[:, 1] - s[:, 1]) - (q[:, 0] - s[:, 0]) * (p[:, 1] - s[:, 1]))
        out = np.bincount(self.ridge_sites[:, 0], tri, minlength=self.n_sites)
        inner = self.ridge_sites[:, 1] >= 0
        s2 = self.sites_uv[self.ridge_sites[inner, 1]]
        p2, q2 = q[inner], p[inner]  # the neighbour sees the ridge reversed
        tri2 = 0.5 * (
            (p2[:, 0] - s2[:, 0]) * (q2[:, 1] - s2[:, 1]) - (q2[:, 0] - s2[:, 0]) * (p2[:, 1] - s2[:, 1])
        )
        return out + np.bincount(self.ridge_sites[inner, 1], tri2, minlength=self.n_sites)

    def adjacency(self) -> np.ndarray:
        """Pairs of sites whose cells share a ridge of positive length, (k, 2) int."""
        return self.ridge_sites[self.ridge_sites[:, 1] >= 0]


def _merge_sites(sites: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(sites).query_pairs(tol, output_type="ndarray")
    if len(pairs) == 0:
        return sites, np.arange(len(sites))
    n = len(sites)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    # keep the first site of every group, in input order
    first = np.full(lab.max() + 1, -1)
    for i in range(n - 1, -1, -1):
        first[lab[i]] = i
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return sites[first[order]], rank[lab]


def voronoi_graph(sites_uv, domain, *, tol_rel: float = 1e-9) -> VoronoiGraph:
    """The Voronoi diagram of ``sites_uv`` clipped to the domain rectangle.

    Parameters
    ----------
    sites_uv : (m, 2) float
        Sites, mm (m >= 1). Sites outside the domain or on its boundary are moved just inside.
    domain : (u0, u1, v0, v1)
    tol_rel : float
        Vertex snap/merge tolerance as a fraction of the longer domain side.

    Returns
    -------
    VoronoiGraph

    Raises
    ------
    ValueError
        Empty or non-finite sites, a degenerate domain, or a diagram Qhull cannot build.
    """
    from scipy.spatial import QhullError, Voronoi

    u0, u1, v0, v1 = _check_domain(domain)
    sites = np.asarray(sites_uv, float).reshape(-1, 2)
    if len(sites) == 0 or not np.isfinite(sites).all():
        raise ValueError("need at least one finite site")
    size = max(u1 - u0, v1 - v0)
    tol = tol_rel * size
    eps = 1e-6 * size
    sites = np.column_stack(
        [np.clip(sites[:, 0], u0 + eps, u1 - eps), np.clip(sites[:, 1], v0 + eps, v1 - eps)]
    )
    uniq, site_cell = _merge_sites(sites, 10 * tol)
    s = len(uniq)
    x, y = uniq[:, 0], uniq[:, 1]
    pts = np.vstack(
        [
            uniq,
            np.column_stack([2 * u0 - x, y]),
            np.column_stack([2 * u1 - x, y]),
            np.column_stack([x, 2 * v0 - y]),
            np.column_stack([x, 2 * v1 - y]),
        ]
    )
    try:
        vor = Voronoi(pts)
    except QhullError as exc:  # pragma: no cover - mirrors make the input full-dimensional
        raise ValueError(f"Qhull could not build the Voronoi diagram of {s} sites: {exc}") from exc
    rp = np.asarray(vor.ridge_points)
    rv = np.asarray(vor.ridge_vertices)
    keep = (rp < s).any(axis=1)
    rp, rv = rp[keep], rv[keep]
    if (rv < 0).any():  # pragma: no cover - cells of original sites are bounded by their mirrors
        raise ValueError("unbounded Voronoi cell of an original site")
    # a is the original site; b the neighbour, -1 when it is a mirror image (the domain side)
    swap = rp[:, 0] >= s
    a = np.where(swap, rp[:, 1], rp[:, 0])
    b = np.where(swap, rp[:, 0], rp[:, 1])
    b = np.where(b >= s, -1, b)

    V = np.array(vor.vertices, float)
    for col, lo, hi in ((0, u0, u1), (1, v0, v1)):
        V[np.abs(V[:, col] - lo) <= tol, col] = lo
        V[np.abs(V[:, col] - hi) <= tol, col] = hi
    used = np.unique(rv)
    V_used, vmap = _merge_sites(V[used], tol)
    remap = np.full(len(V), -1)
    remap[used] = vmap
    rv = remap[rv]
    # snapping may have moved a merged vertex off a side: re-snap the representatives
    for col, lo, hi in ((0, u0, u1), (1, v0, v1)):
        V_used[np.abs(V_used[:, col] - lo) <= tol, col] = lo
        V_used[np.abs(V_used[:, col] - hi) <= tol, col] = hi
    nondeg = rv[:, 0] != rv[:, 1]
    a, b, rv = a[nondeg], b[nondeg], rv[nondeg]
    # orient each ridge so that site a is on its left
    p, q = V_used[rv[:, 0]], V_used[rv[:, 1]]
    sa = uniq[a]
    cross = (q[:, 0] - p[:, 0]) * (sa[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (sa[:, 0] - p[:, 0])
    rv = np.where((cross < 0)[:, None], rv[:, ::-1], rv)
    # each interior ridge appears once in Qhull's list; boundary ridges pair a site with its mirror
    return VoronoiGraph(
        domain=(u0, u1, v0, v1),
        sites_uv=uniq,
        site_cell=site_cell,
        vertices=V_used,
        ridge_sites=np.column_stack([a, b]).astype(np.int64),
        ridge_verts=rv.astype(np.int64),
        tol=tol,
    )


def lattice_sites(domain, n_sites: int) -> np.ndarray:
    """About ``n_sites`` sites on a near-regular triangular lattice over the domain.

    The cells of such sites are hexagons of nearly equal size. Rows run along u; odd rows are
    shifted by half a spacing; every site is strictly inside the domain.

    Parameters
    ----------
    domain : (u0, u1, v0, v1)
    n_sites : int

    Returns
    -------
    (m, 2) float
        mm, row by row (v rising), u rising in a row.
    """
    u0, u1, v0, v1 = _check_domain(domain)
    w, h = u1 - u0, v1 - v0
    n_sites = max(1, int(n_sites))
    spacing = np.sqrt(w * h * 2.0 / (np.sqrt(3.0) * n_sites))
    nx = max(1, int(round(w / spacing)))
    ny = max(1, int(round(h / (spacing * np.sqrt(3.0) / 2.0))))
    dx, dy = w / nx, h / ny
    rows = []
    for j in range(ny):
        if j % 2 == 0 or nx == 1:
            u = u0 + dx * (np.arange(nx) + 0.5)
        else:
            u = u0 + dx * np.arange(1, nx)
        rows.append(np.column_stack([u, np.full(len(u), v0 + dy * (j + 0.5))]))
    return np.vstack(rows)


def region_components(n_sites: int, pairs: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Connected components of the cell adjacency restricted to cells with equal labels.

    Parameters
    ----------
    n_sites : int
    pairs : (k, 2) int
        Adjacent cells (:meth:`VoronoiGraph.adjacency`).
    labels : (n_sites,) int

    Returns
    -------
    (n_sites,) int
        Component id of each cell, numbered in order of first appearance.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    labels = np.asarray(labels)
    same = labels[pairs[:, 0]] == labels[pairs[:, 1]]
    e = pairs[same]
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_sites, n_sites))
    _, comp = connected_components(g, directed=False)
    # renumber in order of first appearance (deterministic and independent of scipy's numbering)
    _, first = np.unique(comp, return_index=True)
    order = np.argsort(first)
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    return rank[comp]


@dataclass(frozen=True, eq=False)
class Partition:
    """Regions of the domain as a planar straight-line graph with shared vertices and edges.

    Attributes
    ----------
    domain : (u0, u1, v0, v1)
    vertices : (nv, 2) float
        mm.
    edges : (ne, 2) int
        Start and end vertex of every edge (each stored once).
    edge_regions : (ne, 2) int
        Region on the left and on the right of every edge (-1: outside the domain).
    loops : tuple of tuple of (k,) int arrays
        Per region, its boundary loops as signed edge references: ``e`` walks edge e forwards,
        ``~e`` (= -e - 1) backwards. The first loop is the outer one (counter-clockwise), the
        others are holes (clockwise); the region lies on the left of every loop.
    """

    domain: tuple
    vertices: np.ndarray
    edges: np.ndarray
    edge_regions: np.ndarray
    loops: tuple

    @property
    def n_regions(self) -> int:
        return len(self.loops)

    def loop_vertices(self, loop: np.ndarray) -> np.ndarray:
        """Vertex indices of a loop, in walking order, (k,) int."""
        loop = np.asarray(loop)
        fwd = loop >= 0
        e = np.where(fwd, loop, ~loop)
        return np.where(fwd, self.edges[e, 0], self.edges[e, 1])

    def rings(self, region: int) -> list[np.ndarray]:
        """The region's loops as polygons in uv, outer first: list of (k, 2) float, mm."""
        return [self.vertices[self.loop_vertices(lp)] for lp in self.loops[region]]

    def areas(self) -> np.ndarray:
        """Area of every region in the parameter plane, (r,) mm²."""
        return np.array([sum(ring_area(r) for r in self.rings(i)) for i in range(self.n_regions)])

    def centroids(self) -> np.ndarray:
        """Area centroid of every region in uv, (r, 2) mm."""
        out = np.empty((self.n_regions, 2))
        for i in range(self.n_regions):
            acc, tot = np.zeros(2), 0.0
            for ring in self.rings(i):
                a, c = ring_centroid(ring)
                acc += a * c
                tot += a
            out[i] = acc / tot if tot else self.rings(i)[0].mean(axis=0)
        return out


def _join_collinear(vertices, edges, regs, tol):
    """Remove degree-2 vertices between collinear edges with the same regions on the same sides."""
    alive = np.ones(len(edges), bool)
    edges = edges.copy()
    while True:
        ev = edges[alive]
        idx = np.flatnonzero(alive)
        deg = np.bincount(ev.ravel(), minlength=len(vertices))
        cand = np.flatnonzero(deg == 2)
        if len(cand) == 0:
            return edges[alive], regs[alive]
        inc: dict[int, list[int]] = {int(v): [] for v in cand}
        for k, (p, q) in zip(idx, ev, strict=True):
            if p in inc:
                inc[int(p)].append(int(k))
            if q in inc:
                inc[int(q)].append(int(k))
        changed = False
        for v, (e1, e2) in inc.items():
            if not (alive[e1] and alive[e2]) or e1 == e2:
                continue
            # orient e1 to end at v and e2 to start at v, with their regions
            p1, q1 = edges[e1]
            l1, r1 = regs[e1]
            if q1 != v:
                p1, q1, l1, r1 = q1, p1, r1, l1
            p2, q2 = edges[e2]
            l2, r2 = regs[e2]
            if p2 != v:
                p2, q2, l2, r2 = q2, p2, r2, l2
            if (l1, r1) != (l2, r2) or p1 == q2:
                continue
            a, b, c = vertices[p1], vertices[v], vertices[q2]
            d1, d2 = b - a, c - b
            cross = d1[0] * d2[1] - d1[1] * d2[0]
            if abs(cross) > tol * (np.hypot(*d1) + np.hypot(*d2)) or np.dot(d1, d2) <= 0:
                continue
            edges[e1] = (p1, q2)
            regs[e1] = (l1, r1)
            alive[e2] = False
            changed = True
        if not changed:
            return edges[alive], regs[alive]


def partition(graph: VoronoiGraph, site_region) -> Partition:
    """The regions formed by the cells of ``graph`` labelled ``site_region``.

    Parameters
    ----------
    graph : VoronoiGraph
    site_region : (graph.n_sites,) int
        Region index of every distinct site, ``0 .. r - 1``; each region must be a connected
        union of cells (:func:`region_components`); in the paper's mode every cell is a region.

    Returns
    -------
    Partition

    Raises
    ------
    ValueError
        A region that is not one connected face (more than one outer loop) or a label missing.
    """
    lab = np.asarray(site_region, np.int64)
    if lab.shape != (graph.n_sites,):
        raise ValueError(f"site_region must have shape ({graph.n_sites},), got {lab.shape}")
    n_reg = int(lab.max()) + 1
    if set(np.unique(lab)) != set(range(n_reg)):
        raise ValueError("site_region must use every region index 0 .. r-1")
    a, b = graph.ridge_sites[:, 0], graph.ridge_sites[:, 1]
    left = lab[a]
    right = np.where(b >= 0, lab[np.maximum(b, 0)], -1)
    keep = left != right
    edges = graph.ridge_verts[keep]
    regs = np.column_stack([left[keep], right[keep]])
    edges, regs = _join_collinear(graph.vertices, edges, regs, graph.tol)
    # keep the convention: a region on the left of every edge (the outside only on the right)
    flip = regs[:, 0] < 0
    edges[flip] = edges[flip][:, ::-1]
    regs[flip] = regs[flip][:, ::-1]
    # compact the vertices
    used, inv = np.unique(edges.ravel(), return_inverse=True)
    V = graph.vertices[used]
    edges = inv.reshape(-1, 2)
    loops = face_loops(V, edges, regs, n_reg)  # (signed area, refs) per loop, per region
    out_loops = []
    for r, lps in enumerate(loops):
        outer = [lp for lp in lps if lp[0] > 0]
        if len(outer) != 1:
            raise ValueError(f"region {r} has {len(outer)} outer boundaries; regions must be connected")
        holes = sorted((lp for lp in lps if lp[0] <= 0), key=lambda lp: lp[0])
        out_loops.append(tuple([outer[0][1]] + [lp[1] for lp in holes]))
    return Partition(domain=graph.domain, vertices=V, edges=edges, edge_regions=regs, loops=tuple(out_loops))


# -- refined sites ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class RefinedSites:
    """Sites that make Voronoi ridges follow the kind boundaries (refined mode).

    Attributes
    ----------
    sites_uv : (m, 2) float
        Pair sites first (two per boundary sample, one either side), then interior sites, mm.
    site_kind : (m,) int8
        Kind of the side each site stands on (the smoothed raster kind at its position).
    n_pairs : int
        Boundary samples (``2 * n_pairs`` pair sites).
    raster_mm, spacing_mm : float
        Raster cell size and spacing of the boundary samples.
    """

    sites_uv: np.ndarray
    site_kind: np.ndarray
    n_pairs: int
    raster_mm: float
    spacing_mm: float


def refined_sites(
    uv: np.ndarray,
    kinds: np.ndarray,
    domain,
    *,
    spacing_mm: float,
    raster_mm: float,
    n_kinds: int = 3,
    smooth_cells: float = 1.0,
    interior_factor: float = 3.0,
    max_spacing_factor: float = 4.0,
    chord_tol_factor: float = 0.05,
    chord_normals: bool = True,
) -> RefinedSites:
    """Sites whose Voronoi diagram follows the boundaries between kinds.

    The kinds of the points are rasterised (majority per cell, empty cells from the nearest
    filled one) and smoothed (a Gaussian of ``smooth_cells`` cells on each kind's share), which
    removes single-point flicker. Wherever two neighbouring raster cells differ in kind, the
    boundary is placed where the two kinds' smoothed shares are equal (linear interpolation) with
    its normal from their gradients. These boundary samples are thinned to ``spacing_mm`` apart
    where the boundary bends sharply and up to ``max_spacing_factor`` times that where it is nearly
    straight, the normals are re-estimated from the chord between each kept sample's neighbours
    along the boundary (:func:`_chord_normals`), and each sample gets a *pair* of sites mirrored
    across the boundary at a quarter of its spacing: the bisector of a pair is the boundary's
    tangent there, so the ridges between differently-kinded cells trace the boundary as a polyline
    (the paper's plain Voronoi cuts straight across it). Interior sites on a triangular lattice
    ``interior_factor`` times coarser than ``spacing_mm``, kept only where no boundary sample is
    nearer than its own spacing, fill the rest.

    Parameters
    ----------
    uv : (n, 2) float
        Point parameters, mm.
    kinds : (n,) int
        Kind codes.
    domain : (u0, u1, v0, v1)
    spacing_mm : float
        Finest spacing of the boundary samples; the interior lattice is ``interior_factor`` times
        coarser.
    raster_mm : float
        Raster cell size (about the point spacing or coarser).
    n_kinds : int
    smooth_cells : float
        Gaussian smoothing of the kind shares, in raster cells (0: none).
    interior_factor : float
        Spacing of the interior lattice in units of ``spacing_mm`` (its sites only fill; the cells
        of one kind are merged anyway).
    max_spacing_factor, chord_tol_factor : float
        The samples are ``spacing_mm`` apart where the boundary bends sharply and up to
        ``max_spacing_factor`` times that where it is straight: locally
        ``sqrt(8 R eps)`` for a boundary radius R (:func:`_local_spacing`) and a chord deviation
        ``eps = chord_tol_factor * spacing_mm``.

    Returns
    -------
    RefinedSites
    """
    u0, u1, v0, v1 = _check_domain(domain)
    ras = _kind_raster(
        np.asarray(uv, float),
        np.asarray(kinds).astype(np.int64),
        (u0, u1, v0, v1),
        raster_mm,
        n_kinds,
        smooth_cells,
    )
    X, N, A, B = _boundary_samples(ras)
    spacing = float(spacing_mm)
    s_max = spacing * max(1.0, float(max_spacing_factor))
    local = np.zeros(0)
    pair_uv, pair_kind, n_pairs = np.zeros((0, 2)), np.zeros(0, np.int64), 0
    if len(X):
        # deterministic order: along v then u, so the thinning is reproducible
        order = np.lexsort((X[:, 0], X[:, 1]))
        X, N, A, B = X[order], N[order], A[order], B[order]
        local = _local_spacing(X, N, A, B, spacing, s_max, chord_tol_factor * spacing, ras.cell_mm)
        # sharply curved stretches first, so that small features get their samples
        order = np.argsort(local, kind="stable")
        keep = order[_thin_variable(X[order], local[order], s_max)]
        Xk, Nk, sk = X[keep], N[keep], local[keep]
        if chord_normals:
            Nk = _chord_normals(Xk, Nk, A[keep], B[keep], sk)
        delta = (sk / 4.0)[:, None]
        pair_uv = np.vstack([Xk + delta * Nk, Xk - delta * Nk])
        pair_kind = np.concatenate([A[keep], B[keep]])
        n_pairs = len(keep)
    lat = _interior_sites(ras, X, local, spacing * interior_factor, s_max)
    sites = np.vstack([pair_uv, lat])
    kind = np.concatenate([pair_kind, ras.kind_at(lat)]).astype(np.int8)
    return RefinedSites(sites, kind, int(n_pairs), ras.cell_mm, spacing)


@dataclass(frozen=True, eq=False)
class _KindRaster:
    """The points' kinds on a raster: smoothed shares per kind, the majority label, their gradients."""

    domain: tuple
    hu: float
    hv: float
    share: np.ndarray  # (ni, nj, k)
    lab: np.ndarray  # (ni, nj)
    grad: np.ndarray  # (k, 2, ni, nj)

    @property
    def cell_mm(self) -> float:
        return float(max(self.hu, self.hv))

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        u0, _, v0, _ = self.domain
        ni, nj = self.lab.shape
        return u0 + self.hu * (np.arange(ni) + 0.5), v0 + self.hv * (np.arange(nj) + 0.5)

    def kind_at(self, xy: np.ndarray) -> np.ndarray:
        u0, _, v0, _ = self.domain
        ni, nj = self.lab.shape
        i = np.clip(((xy[:, 0] - u0) / self.hu).astype(np.int64), 0, ni - 1)
        j = np.clip(((xy[:, 1] - v0) / self.hv).astype(np.int64), 0, nj - 1)
        return self.lab[i, j]


def _kind_raster(uv, kinds, domain, raster_mm: float, n_kinds: int, smooth_cells: float) -> _KindRaster:
    """Majority kind per cell (empty cells from the nearest filled one), shares smoothed by a Gaussian."""
    from scipy import ndimage

    u0, u1, v0, v1 = domain
    ni = max(2, int(np.ceil((u1 - u0) / raster_mm)))
    nj = max(2, int(np.ceil((v1 - v0) / raster_mm)))
    hu, hv = (u1 - u0) / ni, (v1 - v0) / nj
    i = np.clip(((uv[:, 0] - u0) / hu).astype(np.int64), 0, ni - 1)
    j = np.clip(((uv[:, 1] - v0) / hv).astype(np.int64), 0, nj - 1)
    flat = i * nj + j
    counts = np.bincount(flat * n_kinds + kinds, minlength=ni * nj * n_kinds).reshape(ni, nj, n_kinds)
    total = counts.sum(axis=2)
    share = counts / np.maximum(total, 1)[..., None]
    empty = total == 0
    if empty.all():
        raise ValueError("no points inside the domain")
    if empty.any():
        _, (ii, jj) = ndimage.distance_transform_edt(empty, return_indices=True)
        share = share[ii, jj]
    if smooth_cells > 0:
        share = np.stack(
            [ndimage.gaussian_filter(share[..., k], smooth_cells, mode="nearest") for k in range(n_kinds)],
            axis=2,
        )
    grad = np.stack([np.gradient(share[..., k], hu, hv) for k in range(n_kinds)])  # (k, 2, ni, nj)
    return _KindRaster(tuple(domain), hu, hv, share, share.argmax(axis=2), grad)


def _boundary_samples(ras: _KindRaster):
    """Where neighbouring cells differ in kind: the point of equal smoothed shares and the boundary normal.

    Returns ``X (b, 2)``, unit normals ``N (b, 2)`` and the two kinds ``A, B (b,)``.
    """
    share, lab, gi = ras.share, ras.lab, ras.grad
    ni, nj = lab.shape
    cu, cv = ras.centres()
    xs, ns, ka, kb = [], [], [], []
    for axis in (0, 1):
        pa = (slice(0, ni - 1), slice(None)) if axis == 0 else (slice(None), slice(0, nj - 1))
        pb = (slice(1, ni), slice(None)) if axis == 0 else (slice(None), slice(1, nj))
        diff = np.nonzero(lab[pa] != lab[pb])
        if len(diff[0]) == 0:
            continue
        ia, ja = diff[0], diff[1]
        ib, jb = ia + (axis == 0), ja + (axis == 1)
        a, b = lab[ia, ja], lab[ib, jb]
        phi_a = share[ia, ja, a] - share[ia, ja, b]
        phi_b = share[ib, jb, a] - share[ib, jb, b]
        t = np.clip(phi_a / np.where(phi_a - phi_b > 0, phi_a - phi_b, 1.0), 0.0, 1.0)
        pa_xy = np.column_stack([cu[ia], cv[ja]])
        pb_xy = np.column_stack([cu[ib], cv[jb]])
        g = (1 - t)[:, None] * (gi[a, :, ia, ja] - gi[b, :, ia, ja]) + t[:, None] * (
            gi[a, :, ib, jb] - gi[b, :, ib, jb]
        )
        norm = np.hypot(g[:, 0], g[:, 1])
        g = np.where((norm > 1e-12)[:, None], g, pa_xy - pb_xy)
        xs.append(pa_xy + t[:, None] * (pb_xy - pa_xy))
        ns.append(g / np.hypot(g[:, 0], g[:, 1])[:, None])
        ka.append(a)
        kb.append(b)
    if not xs:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.vstack(xs), np.vstack(ns), np.concatenate(ka), np.concatenate(kb)


def _interior_sites(ras: _KindRaster, X, local, s_int: float, s_max: float) -> np.ndarray:
    """A triangular lattice at ``s_int``, kept only where no boundary sample is nearer than its spacing."""
    from scipy.spatial import cKDTree

    u0, u1, v0, v1 = ras.domain
    n_lat = max(1, int(round((u1 - u0) * (v1 - v0) / (s_int * s_int * np.sqrt(3.0) / 2.0))))
    lat = lattice_sites(ras.domain, n_lat)
    if len(X):
        d, j = cKDTree(X).query(lat, distance_upper_bound=s_max)
        near = np.isfinite(d)
        lat = lat[~near | (d > local[np.minimum(j, len(X) - 1)])]
    return lat


def _chord_normals(X, N, A, B, s) -> np.ndarray:
    """Normals of the boundary at the kept samples from their neighbours along it.

    For each sample, the nearest kept samples of the same boundary (same pair of kinds) ahead of
    and behind it along the tangent, within 2.5 local spacings; the normal is perpendicular to the
    chord between them, oriented like the smoothed-share gradient ``N``. A chord two spacings long
    averages the position errors of the samples, where the gradient is a raster-scale estimate.
    """
    from scipy.spatial import cKDTree

    if len(X) < 2:
        return N
    k = min(9, len(X))
    d, j = cKDTree(X).query(X, k=k, distance_upper_bound=2.5 * s.max())
    valid = np.isfinite(d) & (d > 0) & (d <= 2.5 * s[:, None])
    jj = np.where(valid, j, 0)
    valid &= (A[jj] == A[:, None]) & (B[jj] == B[:, None])
    T = np.column_stack([-N[:, 1], N[:, 0]])
    tau = np.einsum("nkd,nd->nk", X[jj] - X[:, None, :], T)
    big = np.inf
    ahead = np.where(valid & (tau > 0), d, big)
    behind = np.where(valid & (tau < 0), d, big)
    ia, ib = ahead.argmin(axis=1), behind.argmin(axis=1)
    rows = np.arange(len(X))
    has_a = np.isfinite(ahead[rows, ia])
    has_b = np.isfinite(behind[rows, ib])
    pa = np.where(has_a[:, None], X[jj[rows, ia]], X)
    pb = np.where(has_b[:, None], X[jj[rows, ib]], X)
    chord = pa - pb
    length = np.hypot(chord[:, 0], chord[:, 1])
    out = N.copy()
    ok = (has_a | has_b) & (length > 0)
    n = np.column_stack([chord[:, 1], -chord[:, 0]])[ok] / length[ok, None]
    # keep the gradient's side, and fall back to it where the chord turns away by over 45 degrees
    sign = np.sign(np.einsum("nd,nd->n", n, N[ok]))
    n *= np.where(sign == 0, 1.0, sign)[:, None]
    agree = np.einsum("nd,nd->n", n, N[ok]) > np.cos(np.pi / 4)
    idx = np.flatnonzero(ok)[agree]
    out[idx] = n[agree]
    return out


def _local_spacing(X, N, A, B, s_min, s_max, eps, raster) -> np.ndarray:
    """Sample spacing along the boundary from its local curvature.

    The curvature at a sample is the median turn of the normal per unit distance to the samples
    of the same boundary (same pair of kinds, normals within 60 degrees) between 2 and 6 raster
    cells away; the spacing is ``sqrt(8 eps / curvature)`` (chord deviation ``eps`` on a circle),
    clipped to ``[s_min, s_max]``.
    """
    from scipy.spatial import cKDTree

    if len(X) < 3 or s_max <= s_min:
        return np.full(len(X), s_min)
    k = min(24, len(X))
    rho = max(6.0 * raster, s_min)
    d, j = cKDTree(X).query(X, k=k, distance_upper_bound=rho)
    ok = np.isfinite(d) & (d > 2.0 * raster)
    jj = np.where(ok, j, 0)
    dots = np.einsum("nkd,nd->nk", N[jj], N)
    ok &= (A[jj] == A[:, None]) & (B[jj] == B[:, None]) & (dots > 0.5)
    turn = np.arccos(np.clip(dots, -1.0, 1.0)) / np.where(ok, d, 1.0)
    turn = np.where(ok, turn, np.nan)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            kappa = np.nanmedian(turn, axis=1)
    kappa = np.where(np.isfinite(kappa), kappa, 1.0 / s_min)  # no neighbours: be careful
    with np.errstate(divide="ignore"):
        s = np.sqrt(8.0 * eps / np.maximum(kappa, 1e-12))
    return np.clip(s, s_min, s_max)


def _thin_variable(points: np.ndarray, spacing: np.ndarray, s_max: float) -> np.ndarray:
    """Greedy thinning in input order: keep a point when every kept point is at least
    ``0.7 * min(own spacing, its spacing)`` away (greedy leaves neighbours between r and 2r apart
    along a curve, so r = 0.7 s gives a mean spacing near s)."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    cell = 0.7 * s_max
    keys = np.floor(points / cell).astype(np.int64).tolist()
    grid: dict[tuple[int, int], list[int]] = {}
    kept = []
    r = 0.7 * spacing
    for i, (ki, kj) in enumerate(keys):
        p = points[i]
        ok = True
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                for q in grid.get((ki + di, kj + dj), ()):
                    lim = min(r[i], r[q])
                    dx, dy = points[q, 0] - p[0], points[q, 1] - p[1]
                    if dx * dx + dy * dy < lim * lim:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            kept.append(i)
            grid.setdefault((ki, kj), []).append(i)
    return np.asarray(kept, np.int64)
