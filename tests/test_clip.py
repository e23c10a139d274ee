"""The partition clipped to the part's outline, and its trimmed faces on a real fitted surface."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.spatial import cKDTree

from freeseg_cad.areas import partition_areas
from freeseg_cad.boundary import Partition, lattice_sites, partition, region_components, voronoi_graph
from freeseg_cad.clip import boundary_loops, clip_partition
from freeseg_cad.fit import FitOptions, fit_surface
from freeseg_cad.occ.surface import face_area
from freeseg_cad.occ.trim import build_trimmed_faces, tiling_report
from freeseg_cad.outline import find_outline
from freeseg_cad.workpieces import exact_surface_area_mm2, sample_points, workpiece, workpiece_outline

CASES = {  # outline: the measuring pattern of its cloud
    "disc": dict(pattern="grid"),
    "L": dict(pattern="grid"),
    "holes": dict(pattern="rings", pitch_mm=1.0, along_mm=1.0),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def part(request):
    """(outline name, fitted surface, found outline) of the paper part measured in that outline."""
    name = request.param
    pts = sample_points(workpiece("paper"), outline=name, seed=3, **CASES[name])
    fit = fit_surface(pts, FitOptions(smoothing=1e-4))  # a fixed smoothing: seconds, not a minute
    return name, fit.surface, find_outline(pts[:, :2])


def voronoi_partition(domain, n_sites=30, seed=0) -> Partition:
    u0, u1, v0, v1 = domain
    sites = np.random.default_rng(seed).uniform([u0, v0], [u1, v1], (n_sites, 2))
    g = voronoi_graph(sites, domain)
    return partition(g, np.arange(g.n_sites))


def kinds_partition(domain) -> Partition:
    """Many small cells merged into regions by the exact kinds of the paper part (ragged edges)."""
    s = lattice_sites(domain, 2500)
    g = voronoi_graph(s, domain)
    lab = workpiece("paper").kinds(s[:, 0], s[:, 1])
    return partition(g, region_components(g.n_sites, g.adjacency(), lab))


def polygon(p: Partition, r: int):
    rings = p.rings(r)
    return shapely.Polygon(rings[0], rings[1:])


def check_invariants(before: Partition, c, outline_poly) -> None:
    p = c.partition
    size = max(p.domain[1] - p.domain[0], p.domain[3] - p.domain[2])
    # no near-duplicate vertices, no collapsed edges
    assert len(cKDTree(p.vertices).query_pairs(1e-9 * size)) == 0
    assert (p.edges[:, 0] != p.edges[:, 1]).all()
    # every edge is in the loops of exactly the regions on its sides, once each
    uses: dict[int, list[int]] = {}
    for r, loops in enumerate(p.loops):
        for lp in loops:
            for ref in np.asarray(lp).tolist():
                uses.setdefault(ref, []).append(r)
    for e, (left, right) in enumerate(p.edge_regions):
        assert left >= 0 and uses.get(e) == [left]
        assert uses.get(~e, [-1]) == [right]
    # loops: simple rings, the outer counter-clockwise, holes clockwise
    for r in range(p.n_regions):
        rings = p.rings(r)
        assert all(shapely.LinearRing(x).is_simple for x in rings)
        assert shapely.LinearRing(rings[0]).is_ccw
        assert not any(shapely.LinearRing(x).is_ccw for x in rings[1:])
    # edges with the outside on their right run along the outline
    ring = c.outline.boundary
    free = p.edge_regions[:, 1] < 0
    mids = p.vertices[p.edges[free]].mean(axis=1)
    assert shapely.distance(ring, shapely.points(mids)).max() <= 1e-9 * size
    # the regions tile the outline: areas sum to its area, no overlaps
    areas = p.areas()
    assert (areas > 0).all()
    assert areas.sum() == pytest.approx(c.outline.area, rel=1e-9)
    polys = [polygon(p, r) for r in range(p.n_regions)]
    assert shapely.union_all(polys).area == pytest.approx(areas.sum(), rel=1e-9)
    # each clipped region lies in its parent; the dropped ones lie outside the outline
    for r, poly in enumerate(polys):
        assert polygon(before, int(c.parent[r])).buffer(1e-9 * size).covers(poly)
    for r in c.dropped:
        assert polygon(before, r).intersection(outline_poly).area <= 1e-9 * size * size


@pytest.mark.parametrize("make", [voronoi_partition, kinds_partition])
def test_clipping_keeps_the_invariants(part, make):
    name, surface, outline = part
    before = make(surface.domain)
    c = clip_partition(before, outline)
    check_invariants(before, c, outline.polygon)
    assert c.outline.area == pytest.approx(outline.area_xy_mm2, rel=1e-12)  # the outline is in the domain
    assert len(c.boundary_loops) == 1 + len(outline.holes)


def test_clipped_faces_are_valid_and_tile_the_outline(part):
    name, surface, outline = part
    c = clip_partition(voronoi_partition(surface.domain), outline)
    p = c.partition
    tf = build_trimmed_faces(
        surface, p.vertices, p.edges, p.loops, check="full", parent_loops=c.boundary_loops
    )
    rings = [outline.outer, *outline.holes]
    rep = tiling_report(tf.shapes, tf.parent_shape, rings=rings)
    assert rep.ok, rep
    assert rep.n_valid == p.n_regions and rep.n_free_interior == 0
    from OCP.BRepCheck import BRepCheck_Analyzer

    assert BRepCheck_Analyzer(tf.parent_shape).IsValid()
    # Green's theorem areas: the regions sum to the surface over the outline (one region of it)
    areas, _ = partition_areas(surface, p)
    whole = Partition(
        p.domain, p.vertices, p.edges, np.where(p.edge_regions >= 0, 0, -1), (c.boundary_loops,)
    )
    keep = whole.edge_regions[:, 0] != whole.edge_regions[:, 1]
    over_outline, _ = partition_areas(surface, whole)
    assert areas.sum() == pytest.approx(over_outline[0], rel=1e-9)
    assert keep.sum() == len(np.concatenate(c.boundary_loops))
    # ... and agree with OpenCascade's area of the parent trimmed to the outline
    assert tf.parent_area_mm2 == pytest.approx(over_outline[0], rel=1e-7)
    assert face_area(tf.parent_shape, tol=1e-12) == pytest.approx(over_outline[0], rel=1e-10)
    # the figure: the surface area within 1 % of the exact part's
    exact = exact_surface_area_mm2(workpiece("paper"), workpiece_outline("paper", name))
    assert areas.sum() == pytest.approx(exact, rel=0.01)
    # without the outline the parent (the domain's rectangle) is far off for these parts
    assert (
        abs(
            face_area(
                build_trimmed_faces(
                    surface, p.vertices[:0], p.edges[:0], [], check=False, areas=False
                ).parent_shape
            )
            / exact
            - 1
        )
        > 0.04
    )


def test_a_region_cut_in_two_is_split():
    domain = (0.0, 100.0, 0.0, 100.0)
    g = voronoi_graph(np.array([[25.0, 50.0], [75.0, 50.0]]), domain)
    before = partition(g, np.arange(2))
    c_shape = shapely.box(0, 0, 100, 100).difference(shapely.box(30, 40, 100, 60))
    c = clip_partition(before, c_shape)
    check_invariants(before, c, c_shape)
    assert sorted(c.parent.tolist()) == [0, 1, 1] and c.dropped == ()
    areas = c.partition.areas()
    assert sorted(np.round(areas, 9).tolist()) == [2000.0, 2000.0, 4600.0]
    xy = np.array([[80.0, 20.0], [80.0, 80.0], [10.0, 50.0], [80.0, 50.0]])
    got = c.region_of(xy, [1, 1, 0, 1])
    assert got[3] == -1 and got[2] == c.parent.tolist().index(0)
    assert got[0] != got[1] and set(c.parent[got[:2]].tolist()) == {1}
    assert c.partition.rings(int(got[0]))[0][:, 1].max() == pytest.approx(40.0)


def test_the_domain_box_changes_nothing():
    domain = (-10.0, 50.0, 5.0, 45.0)
    before = voronoi_partition(domain, 25, seed=4)
    c = clip_partition(before, shapely.box(-10.0, 5.0, 50.0, 45.0))
    assert c.partition.n_regions == before.n_regions and c.dropped == ()
    assert np.allclose(c.partition.areas(), before.areas(), rtol=1e-12, atol=0)
    assert c.parent.tolist() == list(range(before.n_regions))
    assert len(c.boundary_loops) == 1
    loops = boundary_loops(before)  # the domain's sides, once each
    assert len(loops) == 1 and len(loops[0]) == int(np.sum(before.edge_regions[:, 1] < 0))


def test_an_outline_off_the_domain_is_an_error():
    before = voronoi_partition((0.0, 10.0, 0.0, 10.0), 5)
    with pytest.raises(ValueError, match="does not overlap"):
        clip_partition(before, shapely.box(20, 20, 30, 30))
