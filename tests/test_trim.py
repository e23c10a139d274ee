"""Trimmed sub-faces on one B-spline surface (freeseg_cad.occ.trim), real OpenCascade throughout."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import RectBivariateSpline

from freeseg_cad.boundary import lattice_sites, partition, region_components, voronoi_graph
from freeseg_cad.errors import TrimError
from freeseg_cad.occ.surface import face_area
from freeseg_cad.occ.trim import build_trimmed_faces, tiling_report
from freeseg_cad.regions import partition_areas
from freeseg_cad.surface import BSplineSurface

DOMAIN = (-10.0, 50.0, 5.0, 45.0)


def surface_of(f, domain=DOMAIN, n=41) -> BSplineSurface:
    """Cubic interpolating spline of exact heights (same basis as BSplineSurface.from_heights)."""
    u0, u1, v0, v1 = domain
    x, y = np.linspace(u0, u1, n), np.linspace(v0, v1, n)
    X, Y = np.meshgrid(x, y, indexing="ij")
    spl = RectBivariateSpline(x, y, f(X, Y), kx=3, ky=3, s=0)
    tx, ty, c = spl.tck
    return BSplineSurface.from_heights(tx, ty, 3, 3, c.reshape(len(tx) - 4, len(ty) - 4))


def wavy(x, y):
    return 3 * np.exp(-((x - 10) ** 2 + (y - 20) ** 2) / 120) - 2 * np.exp(
        -((x - 35) ** 2 + (y - 35) ** 2) / 60
    )


@pytest.fixture(scope="module")
def surf():
    return surface_of(wavy)


def random_partition(n_sites=15, seed=0, domain=DOMAIN):
    u0, u1, v0, v1 = domain
    sites = np.random.default_rng(seed).uniform([u0, v0], [u1, v1], (n_sites, 2))
    g = voronoi_graph(sites, domain)
    return partition(g, np.arange(g.n_sites))


def holed_partition(domain=DOMAIN):
    s = lattice_sites(domain, 1500)
    g = voronoi_graph(s, domain)
    r = np.hypot(s[:, 0] - 20, s[:, 1] - 25)
    lab = (r < 12).astype(int) + (r < 5)  # disc in a ring in the background
    return partition(g, region_components(g.n_sites, g.adjacency(), lab))


def edge_face_counts(faces):
    from OCP.BRep import BRep_Builder
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS_Compound
    from OCP.TopTools import TopTools_IndexedDataMapOfShapeListOfShape

    comp = TopoDS_Compound()
    bb = BRep_Builder()
    bb.MakeCompound(comp)
    for f in faces:
        bb.Add(comp, f.wrapped)
    m = TopTools_IndexedDataMapOfShapeListOfShape()
    TopExp.MapShapesAndAncestors_s(comp, TopAbs_EDGE, TopAbs_FACE, m)
    return np.array([m.FindFromIndex(i).Size() for i in range(1, m.Extent() + 1)])


@pytest.mark.parametrize("kind", ["random", "holes"])
def test_faces_tile_the_parent(surf, kind):
    part = random_partition() if kind == "random" else holed_partition()
    tf = build_trimmed_faces(surf, part.vertices, part.edges, part.loops)
    assert len(tf.faces) == part.n_regions
    # one topological edge per partition edge; interior ones in exactly two faces
    counts = edge_face_counts(tf.faces)
    assert len(counts) == len(part.edges)
    assert sorted(counts.tolist()) == sorted((1 + (part.edge_regions[:, 1] >= 0)).tolist())
    # areas: OCC's precise integration sums to the parent's, and agrees with partition_areas
    assert tf.areas_mm2.sum() == pytest.approx(tf.parent_area_mm2, rel=1e-6)
    # BRepGProp at tol 1e-9 (what `freeseg check` uses) is good to ~1e-8 here; at 1e-12 it
    # converges on partition_areas' value
    own, total = partition_areas(surf, part)
    np.testing.assert_allclose(own, tf.areas_mm2, rtol=1e-7)
    assert total == pytest.approx(tf.parent_area_mm2, rel=1e-7)
    assert total == pytest.approx(face_area(tf.parent, tol=1e-12), rel=1e-11)
    assert own.sum() == pytest.approx(total, rel=1e-12)
    rep = tiling_report(tf.faces, tf.parent)
    assert rep.ok, rep
    assert rep.n_free_edges == int((part.edge_regions[:, 1] < 0).sum())


def test_holes_become_inner_wires(surf):
    part = holed_partition()
    tf = build_trimmed_faces(surf, part.vertices, part.edges, part.loops, areas=False)
    wires = sorted(len(f.Wires()) for f in tf.faces)
    assert wires == [1, 2, 2]
    assert np.isnan(tf.parent_area_mm2)


def test_faces_are_forward_with_upward_normals_and_tight_edges(surf):
    import cadquery as cq
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_FORWARD

    part = random_partition(8, seed=2)
    tf = build_trimmed_faces(surf, part.vertices, part.edges, part.loops, areas=False)
    for f, c in zip(tf.faces, part.centroids(), strict=True):
        assert f.wrapped.Orientation() == TopAbs_FORWARD
        # the region's centroid lies on the face, and the face's normal there points up
        p = surf.evaluate(np.array([c[0]]), np.array([c[1]]))[0]
        assert f.distance(cq.Vertex.makeVertex(*p)) < 1e-6
        assert f.normalAt(cq.Vector(*p)).z > 0
        # 3D edge curves stay within TOL.edge_tol_mm of the surface, and the edges say so
        for e in f.Edges():
            assert BRep_Tool.Tolerance_s(e.wrapped) <= 1e-7 * (1 + 1e-9)
    assert 0 < tf.max_edge_deviation_mm < 1e-7


def test_step_round_trip_keeps_the_tiling(surf):
    part = random_partition(10, seed=4)
    tf = build_trimmed_faces(surf, part.vertices, part.edges, part.loops)
    rep = tiling_report(tf.faces, tf.parent, through_step=True)
    assert rep.ok, rep
    assert rep.area_rel_error < 1e-6


def test_a_gap_is_detected(surf):
    # leave one region out: the sewn faces have free edges inside the domain
    part = random_partition(10, seed=4)
    tf = build_trimmed_faces(surf, part.vertices, part.edges, part.loops, areas=False)
    rep = tiling_report(tf.faces[1:], tf.parent)
    assert not rep.ok and rep.n_free_interior > 0 and rep.area_rel_error > 1e-3


def test_kernel_failures_become_trim_errors(surf):
    part = random_partition(6, seed=1)
    # an open loop (one edge left out): BRepCheck refuses the face
    broken = [tuple(np.asarray(lp)[:-1] for lp in loops) for loops in part.loops]
    with pytest.raises(TrimError, match="not valid"):
        build_trimmed_faces(surf, part.vertices, part.edges, broken, areas=False)
    # ... which is what check=False leaves to the caller
    from OCP.BRepCheck import BRepCheck_Analyzer

    unchecked = build_trimmed_faces(surf, part.vertices, part.edges, broken, areas=False, check=False)
    assert not all(BRepCheck_Analyzer(f.wrapped).IsValid() for f in unchecked.faces)
    # a zero-length edge
    V = np.vstack([part.vertices, part.vertices[:1]])
    E = np.vstack([part.edges, [[0, len(V) - 1]]])
    with pytest.raises(TrimError, match="zero length"):
        build_trimmed_faces(surf, V, E, part.loops, areas=False)
    # an edge reference out of range: the binding's IndexError is wrapped too
    bad = [tuple(np.asarray(lp) + 1000 for lp in loops) for loops in part.loops]
    with pytest.raises(TrimError) as info:
        build_trimmed_faces(surf, part.vertices, part.edges, bad, areas=False)
    assert info.value.__cause__ is not None


def test_areas_of_a_surface_that_is_not_a_graph_of_its_parameters(surf):
    # poles moved off the Greville abscissae: x != u, so partition_areas takes the general path
    P = surf.poles.copy()
    P[..., 0] += 0.8 * np.sin(P[..., 1] / 7.0)
    P[..., 1] += 0.5 * np.cos(P[..., 0] / 9.0)
    warped = BSplineSurface(surf.knots_u, surf.knots_v, 3, 3, P)
    part = random_partition(9, seed=3)
    tf = build_trimmed_faces(warped, part.vertices, part.edges, part.loops)
    own, total = partition_areas(warped, part)
    np.testing.assert_allclose(own, tf.areas_mm2, rtol=1e-7)
    assert total == pytest.approx(face_area(tf.parent, tol=1e-12), rel=1e-10)
    assert not np.allclose(own, partition_areas(surf, part)[0], rtol=1e-3)  # the warp matters


def _square_loops(V_extra):
    """A 10 x 10 mm square region (vertices 0-3) plus the given extra vertices."""
    V = np.array([[0.0, 10.0], [10.0, 10.0], [10.0, 20.0], [0.0, 20.0], *V_extra])
    return V


@pytest.mark.parametrize("check", [True, "full"])
@pytest.mark.parametrize("fault", ["bow_tie", "clockwise", "hole_crossing_outer", "open"])
def test_face_checks_refuse_bad_loops(surf, check, fault):
    V = _square_loops([[3.0, 13.0], [14.0, 13.0], [14.0, 17.0], [3.0, 17.0]])
    E = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 2], [1, 3]])
    loops = {
        "bow_tie": None,
        "clockwise": [(np.array([~3, ~2, ~1, ~0]),)],
        "hole_crossing_outer": [(np.array([0, 1, 2, 3]), np.array([~7, ~6, ~5, ~4]))],
        "open": [(np.array([0, 1, 2]),)],
    }
    if fault == "bow_tie":  # 0 -> 1 -> 3 -> 2 -> 0: two edges cross at the square's centre
        E = np.array([[0, 1], [1, 3], [3, 2], [2, 0]])
        loops["bow_tie"] = [(np.array([0, 1, 2, 3]),)]
    with pytest.raises(TrimError, match="not valid"):
        build_trimmed_faces(surf, V, E, loops[fault], areas=False, check=check)


def test_each_face_lies_on_an_exact_restriction_of_the_surface(surf):
    from OCP.BRep import BRep_Tool
    from OCP.BRepTools import BRepTools

    part = random_partition(12, seed=5)
    tf = build_trimmed_faces(surf, part.vertices, part.edges, part.loops)
    whole = build_trimmed_faces(surf, part.vertices, part.edges, part.loops, restrict=False)
    np.testing.assert_allclose(tf.areas_mm2, whole.areas_mm2, rtol=1e-9)
    parent = BRep_Tool.Surface_s(tf.parent.wrapped)
    smaller = 0
    for f in tf.faces:
        g = BRep_Tool.Surface_s(f.wrapped)
        u0, u1, v0, v1 = BRepTools.UVBounds_s(f.wrapped)
        gu0, gu1, gv0, gv1 = g.Bounds()
        assert gu0 <= u0 + 1e-9 and u1 <= gu1 + 1e-9 and gv0 <= v0 + 1e-9 and v1 <= gv1 + 1e-9
        smaller += g.NbUPoles() * g.NbVPoles() < parent.NbUPoles() * parent.NbVPoles()
        for a, b in np.random.default_rng(0).uniform((u0, v0), (u1, v1), (20, 2)):
            assert g.Value(a, b).Distance(parent.Value(a, b)) < 1e-9
    assert smaller >= len(tf.faces) - 1  # all but (at most) a region spanning the domain
    rep = tiling_report(tf.faces, tf.parent)
    assert rep.ok, rep
