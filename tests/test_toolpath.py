"""Tool paths with opencamlib: the mesh, the tiled drop cutter, the raster, linking, and a whole small
plan checked for containment, gouging, the G-code re-parse and the comparison."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.interpolate import RectBivariateSpline
from scipy.spatial import cKDTree

from freeseg_cad.cam import load_machine, load_tools, parse_gcode, plan_cam
from freeseg_cad.cam.gcode import CUT, LINK, PLUNGE, RAPID
from freeseg_cad.cam.toolpath import (
    DropCutter,
    build_program,
    build_surface_mesh,
    drop_segments,
    order_segments,
    raster_segments,
    rotate,
)
from freeseg_cad.constants import KINDS
from freeseg_cad.errors import CamError
from freeseg_cad.surface import BSplineSurface
from freeseg_cad.workpieces import workpiece

SIZE = 24.0
SCALLOP = 0.1


def surface_of(wp, pitch: float) -> BSplineSurface:
    g = np.linspace(0, wp.size_mm, int(round(wp.size_mm / pitch)) + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    tx, ty, c = RectBivariateSpline(g, g, wp.height(X, Y), kx=3, ky=3, s=0).tck
    return BSplineSurface.from_heights(tx, ty, 3, 3, c.reshape(len(tx) - 4, len(ty) - 4))


@dataclass(frozen=True)
class Region:
    id: str
    kind: str
    area_mm2: float
    min_radius_of_curvature_mm: float | None


def site_regions(wp, sites: np.ndarray, n: int = 240):
    """Nearest-site (Voronoi) partition; kind = the majority exact kind, min radius from exact k1."""
    tree = cKDTree(sites)

    def locate(xy):
        return tree.query(np.asarray(xy, float).reshape(-1, 2))[1].astype(np.int64)

    xs = (np.arange(n) + 0.5) * wp.size_mm / n
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel()])
    owner = locate(pts)
    kinds = wp.kinds(pts[:, 0], pts[:, 1])
    k1 = wp.curvature(pts[:, 0], pts[:, 1]).k1
    regions = []
    for i in range(len(sites)):
        m = owner == i
        kmax = k1[m].max()
        kind = KINDS[int(np.argmax(np.bincount(kinds[m], minlength=3)))]
        regions.append(
            Region(
                f"R{i + 1:02d}", kind, float(m.sum() * (wp.size_mm / n) ** 2), 1 / kmax if kmax > 0 else None
            )
        )
    return regions, locate


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    wp = workpiece("peaks", SIZE)
    surf = surface_of(wp, 0.2)
    sites = np.array([[6.0, 6.0], [18.0, 5.0], [12.0, 13.0], [4.0, 19.0], [19.0, 19.0]])
    regions, locate = site_regions(wp, sites)
    plan = plan_cam(surf, regions, locate, tools="default", machine="default", scallop_mm=SCALLOP)
    folder = tmp_path_factory.mktemp("nc")
    paths = plan.write_gcode(folder)
    return wp, surf, regions, locate, plan, paths


def programs(plan):
    return [(r, r.program) for r in (*plan.regions, plan.whole)]


# -- a whole small plan ----------------------------------------------------------------------------


def test_cutting_points_lie_in_their_region(small):
    _, _, regions, locate, plan, _ = small
    for k, r in enumerate(plan.regions):
        prog = r.program
        cut = prog.kind == CUT
        assert cut.sum() > 10
        pts = np.concatenate([prog.xyz[:-1][cut], prog.xyz[1:][cut]])
        assert np.all(locate(pts[:, :2]) == k), r.id
        # stay-down links are inside too
        link = prog.kind == LINK
        if link.any():
            assert np.all(locate(prog.xyz[1:][link][:, :2]) == k)


def penetration(wp, xyz: np.ndarray, R: float) -> np.ndarray:
    """How far the surface rises into the ball with its tip at each point (mm, > 0: gouge)."""
    c = xyz + [0.0, 0.0, R]
    rr = np.linspace(0, R, 9)
    aa = np.linspace(0, 2 * np.pi, 25)[:-1]
    off = np.concatenate(
        [[[0.0, 0.0]], (rr[1:, None, None] * np.stack([np.cos(aa), np.sin(aa)], -1)).reshape(-1, 2)]
    )
    q = c[:, None, :2] + off[None]
    inside = (q[..., 0] >= 0) & (q[..., 0] <= wp.size_mm) & (q[..., 1] >= 0) & (q[..., 1] <= wp.size_mm)
    zs = wp.height(np.clip(q[..., 0], 0, wp.size_mm), np.clip(q[..., 1], 0, wp.size_mm))
    lower = c[:, None, 2] - np.sqrt(np.maximum(R * R - (off**2).sum(1), 0.0))[None]
    return np.where(inside, zs - lower, -np.inf).max(axis=1)


def test_the_ball_never_penetrates_the_surface(small):
    wp, surf, _, _, plan, _ = small
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, SIZE, (4000, 2))
    fit_err = float(np.abs(surf.height(xy[:, 0], xy[:, 1]) - wp.height(xy[:, 0], xy[:, 1])).max())
    # mesh chord tolerance 0.1 h plus tool-path tolerance 0.1 h (sampling and simplification)
    tol = 0.2 * SCALLOP + fit_err + 1e-4
    for r, prog in programs(plan):
        R = prog.tool.radius_mm
        fed = prog.kind != RAPID
        ends = prog.xyz[1:][fed]
        mids = 0.5 * (prog.xyz[:-1][fed] + prog.xyz[1:][fed])
        pts = np.concatenate([ends, mids])
        pts = pts[rng.choice(len(pts), min(len(pts), 1500), replace=False)]
        pen = penetration(wp, pts, R)
        assert pen.max() <= tol, (r.id, pen.max())
        assert pen.max() > -0.05  # it does touch the surface
        # rapids stay clear of it (sampled every 0.5 mm)
        a, b = prog.xyz[:-1][~fed], prog.xyz[1:][~fed]
        n = np.maximum(2, np.ceil(np.linalg.norm(b - a, axis=1) / 0.5).astype(int))
        t = np.concatenate([np.linspace(0, 1, k) for k in n])
        i = np.repeat(np.arange(len(a)), n)
        q = a[i] + (b - a)[i] * t[:, None]
        pr = penetration(wp, q[rng.choice(len(q), min(len(q), 500), replace=False)], R)
        assert pr.max() <= tol, r.id


def test_gcode_reparse_agrees_with_the_manifest(small):
    _, _, _, _, plan, paths = small
    m = load_machine("default")
    assert [p.name for p in paths] == [f"{r.id}.nc" for r in plan.regions] + ["whole.nc"]
    for (r, prog), path in zip(programs(plan), paths, strict=True):
        g = parse_gcode(path)
        assert g.length_mm == pytest.approx(r.toolpath["length_mm"], rel=1e-9)
        assert g.time_s == pytest.approx(r.toolpath["time_s"], rel=1e-9)
        assert g.rapid_mm == pytest.approx(r.toolpath["rapid_mm"], rel=1e-9, abs=1e-9)
        assert g.retracts == r.toolpath["retracts"]
        assert g.n_moves == prog.n_moves and g.tool_changes == 1
        assert g.spindle_rpm == pytest.approx(r.cam["spindle_rpm"], abs=0.5)
        g2 = parse_gcode(path, rapid_mm_min=m.rapid_mm_min, tool_change_s=m.tool_change_s)
        assert g2.total_time_s == pytest.approx(g.time_s + m.tool_change_s)
        text = path.read_text()
        assert "G21 G90" in text and f"T{int(r.cam['tool_number'])} M6" in text and " M3" in text
        assert f"F{r.cam['feed_mm_min']:.1f}" in text and "M30" in text
        assert f"D{r.cam['tool_diameter_mm']:g} mm" in text


def test_toolpath_figures_add_up(small):
    _, _, _, _, plan, _ = small
    for r, prog in programs(plan):
        tp = r.toolpath
        st = prog.stats()
        assert tp["length_mm"] == pytest.approx(st.length_mm)
        assert tp["length_mm"] == pytest.approx(tp["cutting_mm"] + tp["linking_mm"])
        assert tp["time_s"] == pytest.approx(
            tp["cutting_s"] + tp["link_feed_s"] + tp["plunge_s"] + tp["rapid_s"]
        )
        assert tp["cutting_s"] == pytest.approx(tp["cutting_mm"] / r.cam["feed_mm_min"] * 60.0)
        assert tp["stay_down_links"] + tp["retract_links"] > 0
        assert r.cam["stepover_mm"] == pytest.approx(tp["spacing_mm"])


def test_segmented_is_not_slower_and_the_comparison_adds_up(small):
    _, _, regions, _, plan, _ = small
    c = plan.comparison
    m = plan.machine
    w, s = c["whole"], c["segmented"]
    assert s["time_s"] <= w["time_s"]
    assert c["time_reduction"] == pytest.approx(1 - s["time_s"] / w["time_s"])
    assert c["path_reduction"] == pytest.approx(1 - s["length_mm"] / w["length_mm"])
    assert w["tool_diameter_mm"] == plan.whole.cam["tool_diameter_mm"]
    assert w["time_s"] == pytest.approx(plan.whole.toolpath["time_s"] + m.tool_change_s)
    motion = sum(r.toolpath["time_s"] for r in plan.regions)
    n_tools = len({r.cam["tool_id"] for r in plan.regions})
    assert s["time_s"] == pytest.approx(motion + s["transfer_s"] + n_tools * m.tool_change_s)
    assert s["length_mm"] == pytest.approx(
        sum(r.toolpath["length_mm"] for r in plan.regions) + s["transfer_mm"]
    )
    assert sorted(s["order"]) == sorted(r.id for r in regions)


def test_without_toolpaths(small):
    _, surf, regions, locate, _, _ = small
    plan = plan_cam(surf, regions, locate, scallop_mm=SCALLOP, toolpaths=False)
    assert plan.comparison is None and plan.whole.toolpath is None
    with pytest.raises(CamError, match="toolpaths=True"):
        plan.write_gcode("unused")


# -- the pieces ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mesh_and_surface():
    wp = workpiece("peaks", SIZE)
    surf = surface_of(wp, 0.2)
    return surf, build_surface_mesh(surf, tol_mm=0.01)


def test_mesh_lies_within_its_tolerance(mesh_and_surface):
    import matplotlib.tri as mtri

    surf, mesh = mesh_and_surface
    assert mesh.tol_mm <= 0.01
    v, t = mesh.vertices, mesh.triangles
    assert np.allclose(surf.height(v[:, 0], v[:, 1]), v[:, 2])
    tri = mtri.Triangulation(v[:, 0], v[:, 1], t)
    interp = mtri.LinearTriInterpolator(tri, v[:, 2])
    xy = np.random.default_rng(2).uniform(0, SIZE, (20000, 2))
    zm = np.asarray(interp(xy[:, 0], xy[:, 1]))
    dev = np.abs(zm - surf.height(xy[:, 0], xy[:, 1]))
    assert dev.max() <= 0.02  # midpoints and centroids are checked; in between, within 2x
    # the triangles tile the domain
    p = v[t]
    e1, e2 = p[:, 1, :2] - p[:, 0, :2], p[:, 2, :2] - p[:, 0, :2]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    assert area == pytest.approx(SIZE * SIZE, rel=1e-9)


@pytest.mark.parametrize("R", [0.75, 3.0])
def test_tiled_drop_cutter_matches_the_full_mesh(mesh_and_surface, R):
    import opencamlib as ocl

    _, mesh = mesh_and_surface
    dc = DropCutter(mesh, R, max_tile_triangles=300)
    assert dc.n_tiles > 4
    xy = np.random.default_rng(3).uniform(0, SIZE, (150, 2))
    z = dc.drop(xy)
    full = ocl.STLSurf()
    v = mesh.vertices
    for a, b, c in mesh.triangles:
        full.addTriangle(ocl.Triangle(ocl.Point(*v[a]), ocl.Point(*v[b]), ocl.Point(*v[c])))
    cutter = ocl.BallCutter(2 * R, 50.0)
    ref = []
    for x, y in xy:
        cl = ocl.CLPoint(float(x), float(y), -1e3)
        cutter.dropCutterSTL(cl, full)
        ref.append(cl.z)
    assert np.allclose(z, ref, atol=1e-9)


def test_drop_on_an_inclined_plane_is_exact():
    a, b = 0.3, 2.0
    z = np.array([[b, b], [b + 20 * a, b + 20 * a]])  # z = b + a x on [0, 20]^2
    surf = BSplineSurface.from_heights([0, 0, 20, 20], [0, 0, 20, 20], 1, 1, z)
    mesh = build_surface_mesh(surf, tol_mm=0.01, max_edge_mm=2.0)
    R = 1.5
    dc = DropCutter(mesh, R)
    xy = np.random.default_rng(4).uniform(3, 17, (50, 2))
    tip = dc.drop(xy)
    assert np.allclose(tip, b + a * xy[:, 0] + R * (math.sqrt(1 + a * a) - 1), atol=1e-9)
    # along a line: the adaptive sampler keeps the two ends only (the tip path is straight)
    (pl,) = drop_segments(dc, np.array([[4.0, 5.0]]), np.array([[16.0, 9.0]]), step_mm=1.0, tol_mm=0.005)
    assert len(pl) == 2 and np.allclose(pl[:, 2], b + a * pl[:, 0] + R * (math.sqrt(1 + a * a) - 1))


@pytest.mark.parametrize("angle", [0.0, 35.0])
def test_a_sliver_between_two_passes_gets_one_through_its_middle(angle):
    # a 0.4 mm strip whose grown extent (0.3 mm each side) is one step-over wide: the two passes at the
    # extent's edges both miss it; the raster shifted by half a step-over runs along its middle
    t = np.radians(angle)
    along, across = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])
    origin = np.array([10.0, 10.0])

    def inside(xy):
        d = np.asarray(xy) - origin
        return (np.abs(d @ across - 5.3) < 0.2) & (np.abs(d @ along - 5.0) < 5.0)

    ac0 = rotate(origin[None], angle)[0]
    seg = raster_segments(inside, angle_deg=angle, spacing_mm=1.0,
                          extent=(ac0[0] - 0.3, ac0[0] + 10.3, ac0[1] + 4.8, ac0[1] + 5.8), domain=(0, 40, 0, 40))
    assert len(seg) == 1
    c = (np.vstack([seg.p0, seg.p1]) - origin) @ across
    assert np.allclose(c, 5.3, atol=1e-3)
    assert float(seg.lengths_mm[0]) == pytest.approx(10.0, abs=0.01)
    # a region wide enough keeps its passes on the extent's edges (no shift)
    wide = raster_segments(lambda xy: np.ones(len(xy), bool), angle_deg=angle, spacing_mm=1.0,
                           extent=(ac0[0], ac0[0] + 10, ac0[1], ac0[1] + 3.0), domain=(-40, 80, -40, 80))
    assert len(wide) == 4 and np.allclose(np.diff(rotate(wide.p0, angle)[:, 1]), 1.0, atol=1e-3)


def test_raster_on_a_disc_reaches_its_boundary():
    centre, rad = np.array([10.0, 10.0]), 5.0

    def inside(xy):
        return np.linalg.norm(np.asarray(xy) - centre, axis=1) < rad

    ang, step = 30.0, 0.7
    ac = rotate(centre[None], ang)[0]
    seg = raster_segments(
        inside,
        angle_deg=ang,
        spacing_mm=step,
        extent=(ac[0] - 6, ac[0] + 6, ac[1] - rad, ac[1] + rad),
        domain=(0, 20, 0, 20),
    )
    assert (
        seg.spacing_mm <= step and len(seg) == round(2 * rad / seg.spacing_mm) - 1
    )  # the two tangent passes vanish
    for p in (seg.p0, seg.p1):
        r = np.linalg.norm(p - centre, axis=1)
        assert np.all(r < rad) and np.all(r > rad - 0.01)
    d = np.diff(rotate(seg.p0, ang)[:, 1])
    assert np.allclose(d, seg.spacing_mm, atol=2e-4)  # ends rounded to 0.1 µm
    direction = rotate(seg.p1 - seg.p0, ang)
    assert np.all(direction[:, 0] > 0) and np.allclose(direction[:, 1], 0, atol=1e-3)


def test_order_on_a_rectangle_is_a_zigzag():
    seg = raster_segments(
        lambda xy: np.ones(len(xy), bool),
        angle_deg=0.0,
        spacing_mm=1.0,
        extent=(0, 10, 0, 5),
        domain=(0, 10, 0, 5),
    )
    order, rev = order_segments(seg.p0, seg.p1)
    assert list(seg.pass_index[order]) == list(range(6))
    assert list(rev) == [False, True, False, True, False, True]


def test_links_stay_down_inside_and_retract_across_a_gap(mesh_and_surface):
    _, mesh = mesh_and_surface
    tool = load_tools("default").by_id("BM2")
    m = load_machine("default")

    def inside(xy):  # two strips 8 mm apart: a region with a hole between its parts
        xy = np.asarray(xy)
        return (
            ((xy[:, 0] > 2) & (xy[:, 0] < 8) | (xy[:, 0] > 16) & (xy[:, 0] < 22))
            & (xy[:, 1] > 4)
            & (xy[:, 1] < 10)
        )

    seg = raster_segments(
        inside, angle_deg=90.0, spacing_mm=0.6, extent=(4, 10, -22, -2), domain=(0, SIZE, 0, SIZE)
    )
    order, rev = order_segments(seg.p0, seg.p1)
    a = np.where(rev[:, None], seg.p1[order], seg.p0[order])
    b = np.where(rev[:, None], seg.p0[order], seg.p1[order])
    dc = DropCutter(mesh, tool.radius_mm)
    polys = drop_segments(dc, a, b, step_mm=1.0, tol_mm=0.01)
    prog, info = build_program(
        "T",
        polys,
        dropper=dc,
        inside=inside,
        tool=tool,
        spindle_rpm=24000.0,
        feed_mm_min=768.0,
        machine=m,
        step_mm=1.0,
        tol_mm=0.01,
    )
    assert info["retract_links"] == 1  # the jump between the strips
    assert info["stay_down_links"] == len(polys) - 2
    link = prog.kind == LINK
    assert np.all(inside(prog.xyz[1:][link][:, :2]))
    assert (prog.kind == PLUNGE).sum() == 2  # the entry and the re-entry
    st = prog.stats()
    assert st.retracts == 2  # the lift at the gap and the final one
