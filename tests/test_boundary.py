"""Voronoi partition of the parameter domain (freeseg_cad.boundary): numpy/scipy only."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from freeseg_cad.boundary import (
    lattice_sites,
    partition,
    refined_sites,
    region_components,
    ring_area,
    voronoi_graph,
)

D = (0.0, 100.0, -20.0, 30.0)  # 100 x 50 mm, not at the origin
AREA = 100.0 * 50.0


def point_in_rings(pts: np.ndarray, rings: list[np.ndarray]) -> np.ndarray:
    """Even-odd rule over all rings (outer + holes)."""
    inside = np.zeros(len(pts), bool)
    x, y = pts[:, 0], pts[:, 1]
    for ring in rings:
        a, b = ring, np.roll(ring, -1, axis=0)
        for (x1, y1), (x2, y2) in zip(a, b, strict=True):
            crosses = (y1 > y) != (y2 > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                xi = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            inside ^= crosses & (x < xi)
    return inside


def check_partition(part, domain=D):
    """Structural invariants of a partition; returns region areas."""
    u0, u1, v0, v1 = domain
    V, E, R = part.vertices, part.edges, part.edge_regions
    # no zero-length edges, no duplicated vertices
    assert (np.hypot(*(V[E[:, 1]] - V[E[:, 0]]).T) > 1e-9).all()
    assert len(cKDTree(V).query_pairs(1e-9)) == 0
    # edges with nothing on one side lie on the domain sides; interior edges have two regions
    outside = R[:, 1] < 0
    on = lambda p: (p[:, 0] == u0) | (p[:, 0] == u1) | (p[:, 1] == v0) | (p[:, 1] == v1)  # noqa: E731
    assert on(V[E[outside, 0]]).all() and on(V[E[outside, 1]]).all()
    assert (R[:, 0] >= 0).all() and (R[:, 0] != R[:, 1]).all()
    # every edge used once forwards by its left region, once backwards by its right region
    fwd = np.zeros(len(E), int)
    bwd = np.zeros(len(E), int)
    for r, loops in enumerate(part.loops):
        for k, loop in enumerate(loops):
            loop = np.asarray(loop)
            f = loop >= 0
            assert (R[loop[f], 0] == r).all() and (R[~loop[~f], 1] == r).all()
            np.add.at(fwd, loop[f], 1)
            np.add.at(bwd, ~loop[~f], 1)
            # closed: each edge ends where the next begins
            verts = part.loop_vertices(loop)
            ends = np.where(f, E[np.where(f, loop, ~loop), 1], E[np.where(f, loop, ~loop), 0])
            np.testing.assert_array_equal(ends, np.roll(verts, -1))
            a = ring_area(V[verts])
            assert (a > 0) if k == 0 else (a < 0)
    assert (fwd == 1).all()
    np.testing.assert_array_equal(bwd, (R[:, 1] >= 0).astype(int))
    areas = part.areas()
    assert areas.sum() == pytest.approx(AREA if domain == D else (u1 - u0) * (v1 - v0), rel=1e-12)
    assert (areas > 0).all()
    return areas


CASES = {
    "one": [[10.0, 10.0]],
    "two": [[10.0, 10.0], [90.0, 25.0]],
    "collinear": [[10.0, 5.0], [30.0, 5.0], [50.0, 5.0], [90.0, 5.0]],
    "diagonal": [[x, -20 + x / 2] for x in range(5, 100, 10)],
    "on the boundary": [[0.0, -20.0], [100.0, 30.0], [50.0, -20.0], [0.0, 5.0], [50.0, 5.0]],
    "outside": [[-10.0, -40.0], [200.0, 20.0], [50.0, 100.0]],
    "duplicates": [[10.0, 10.0], [10.0, 10.0], [10.0 + 1e-12, 10.0], [60.0, 0.0]],
    "square grid": [[x + 5.0, y - 15.0] for x in range(0, 100, 10) for y in range(0, 50, 10)],
    "random": np.random.default_rng(1).uniform([0, -20], [100, 30], (300, 2)).tolist(),
}


@pytest.mark.parametrize("name", list(CASES))
def test_cells_tile_the_domain(name):
    g = voronoi_graph(CASES[name], D)
    cells = g.cell_areas()
    assert cells.sum() == pytest.approx(AREA, rel=1e-12)
    assert (cells > 0).all()
    part = partition(g, np.arange(g.n_sites))
    areas = check_partition(part)
    np.testing.assert_allclose(areas, cells, rtol=1e-9, atol=1e-9)


def test_degenerate_counts():
    assert voronoi_graph(CASES["one"], D).n_sites == 1
    one = partition(voronoi_graph(CASES["one"], D), [0])
    assert len(one.edges) == 4 and len(one.vertices) == 4  # the domain's sides, joined
    g = voronoi_graph(CASES["duplicates"], D)
    assert g.n_sites == 2
    np.testing.assert_array_equal(g.site_cell, [0, 0, 0, 1])
    # square grid: 4 cells meet at each interior corner; vertices there are merged, not doubled
    grid = partition(voronoi_graph(CASES["square grid"], D), np.arange(50))
    assert len(grid.vertices) == 11 * 6
    assert len(grid.edges) == 9 * 5 + 10 * 4 + 2 * (10 + 5)


def test_voronoi_property():
    sites = np.asarray(CASES["random"])
    g = voronoi_graph(sites, D)
    part = partition(g, np.arange(g.n_sites))
    pts = np.random.default_rng(5).uniform([0, -20], [100, 30], (3000, 2))
    _, near = cKDTree(g.sites_uv).query(pts)
    for r in range(0, part.n_regions, 7):
        inside = point_in_rings(pts, part.rings(r))
        np.testing.assert_array_equal(inside, near == r)


def test_merged_regions_with_holes():
    s = lattice_sites(D, 4000)
    g = voronoi_graph(s, D)
    label = (np.hypot(s[:, 0] - 30, s[:, 1] - 5) < 15).astype(int)
    label[np.hypot(s[:, 0] - 30, s[:, 1] - 5) < 6] = 2  # a disc inside the ring: the ring has a hole
    label[np.hypot(s[:, 0] - 80, s[:, 1] - 5) < 8] = 1  # a second, separate patch of kind 1
    comp = region_components(g.n_sites, g.adjacency(), label)
    assert comp.max() + 1 == 4
    part = partition(g, comp)
    areas = check_partition(part)
    # the background has two holes, the ring one, the discs none
    n_loops = sorted(len(lp) for lp in part.loops)
    assert n_loops == [1, 1, 2, 3]
    cells = g.cell_areas()
    np.testing.assert_allclose(areas, np.bincount(comp, cells), rtol=1e-9)
    # Voronoi property for merged regions: a point is in the region of its nearest site
    pts = np.random.default_rng(0).uniform([0, -20], [100, 30], (4000, 2))
    _, near = cKDTree(g.sites_uv).query(pts)
    for r in range(part.n_regions):
        np.testing.assert_array_equal(point_in_rings(pts, part.rings(r)), comp[near] == r)


def test_region_components_need_equal_labels_and_adjacency():
    pairs = np.array([[0, 1], [1, 2], [2, 3], [4, 5]])
    comp = region_components(6, pairs, np.array([0, 0, 1, 0, 0, 0]))
    # 0-1 joined; 2 alone; 3 alone (its neighbour 2 differs); 4-5 joined
    assert comp[0] == comp[1] and len({comp[2], comp[3], comp[0], comp[4]}) == 4 and comp[4] == comp[5]


def test_lattice_sites():
    s = lattice_sites(D, 2000)
    assert 1700 < len(s) < 2300
    assert (s[:, 0] > 0).all() and (s[:, 0] < 100).all() and (s[:, 1] > -20).all() and (s[:, 1] < 30).all()
    d, _ = cKDTree(s).query(s, k=2)
    nn = d[:, 1]
    assert nn.max() / nn.min() < 1.3  # nearly regular


def test_bad_input():
    with pytest.raises(ValueError):
        voronoi_graph(np.zeros((0, 2)), D)
    with pytest.raises(ValueError):
        voronoi_graph([[np.nan, 0.0]], D)
    with pytest.raises(ValueError):
        voronoi_graph([[1.0, 1.0]], (0, 0, 0, 1))
    g = voronoi_graph(CASES["two"], D)
    with pytest.raises(ValueError):
        partition(g, [0])
    with pytest.raises(ValueError):
        partition(g, [0, 2])


def test_refined_sites_follow_a_circular_boundary():
    # concave disc (kind 1) of radius 12 in a convex plate; 0.5 mm point grid
    g = np.arange(0.25, 100, 0.5)
    X, Y = np.meshgrid(g, np.arange(-19.75, 30, 0.5), indexing="ij")
    uv = np.column_stack([X.ravel(), Y.ravel()])
    r = np.hypot(uv[:, 0] - 40, uv[:, 1] - 5)
    kinds = (r < 12).astype(np.int8)
    rs = refined_sites(uv, kinds, D, spacing_mm=1.5, raster_mm=0.75)
    # samples sqrt(8 R eps) apart on a circle of radius R, eps = 0.05 * spacing: 2.7 mm for R 12
    step = np.sqrt(8 * 12 * 0.05 * 1.5)
    assert 0.75 * 75.4 / step < rs.n_pairs < 1.4 * 75.4 / step
    fixed = refined_sites(uv, kinds, D, spacing_mm=1.5, raster_mm=0.75, max_spacing_factor=1)
    assert 0.75 * 75.4 / 1.5 < fixed.n_pairs < 1.4 * 75.4 / 1.5
    graph = voronoi_graph(rs.sites_uv, D)
    lab = np.zeros(graph.n_sites, int)
    lab[graph.site_cell] = rs.site_kind
    comp = region_components(graph.n_sites, graph.adjacency(), lab)
    part = partition(graph, comp)
    areas = check_partition(part)
    assert part.n_regions == 2
    disc = int(np.argmin(areas))
    assert areas[disc] == pytest.approx(np.pi * 12**2, rel=0.01)
    # the disc's boundary polyline stays within the point spacing (0.5 mm) of the circle: the
    # points locate the kind change no better than that
    ring = part.rings(disc)[0]
    dev = np.abs(np.hypot(ring[:, 0] - 40, ring[:, 1] - 5) - 12)
    assert dev.max() < 0.5 and dev.mean() < 0.15
    # point purity: nearly every point lies in the region of its kind
    _, near = cKDTree(graph.sites_uv).query(uv)
    got = lab[near]
    assert np.mean(got == kinds) > 0.995


def test_refined_sites_fill_holes_in_the_cloud():
    rng = np.random.default_rng(3)
    uv = rng.uniform([0, -20], [100, 30], (20000, 2))
    uv = uv[np.hypot(uv[:, 0] - 50, uv[:, 1] - 5) > 10]  # no points in a disc
    kinds = (uv[:, 0] > 70).astype(np.int8)
    rs = refined_sites(uv, kinds, D, spacing_mm=2.0, raster_mm=1.0)
    graph = voronoi_graph(rs.sites_uv, D)
    lab = np.zeros(graph.n_sites, int)
    lab[graph.site_cell] = rs.site_kind
    part = partition(graph, region_components(graph.n_sites, graph.adjacency(), lab))
    check_partition(part)
    assert part.n_regions == 2
