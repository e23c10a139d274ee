"""Tool paths: the mesh, the drop cutters (numpy against opencamlib), the raster, linking, and a whole
small plan checked for containment, gouging, the G-code re-parse and the comparison."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cam_helpers import ball_clearance, sample_moves, small_plan, surface_of

from freeseg_cad.cam import load_machine, load_tools, parse_gcode, plan_cam
from freeseg_cad.cam.clearance import Clearance
from freeseg_cad.cam.dropcutter import BallDropper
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
from freeseg_cad.errors import CamError
from freeseg_cad.surface import BSplineSurface
from freeseg_cad.workpieces import workpiece

SIZE = 24.0
SCALLOP = 0.1


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    wp, surf, regions, locate, plan = small_plan()
    folder = tmp_path_factory.mktemp("nc")
    paths = plan.write_gcode(folder)
    return wp, surf, regions, locate, plan, paths


def programs(plan):
    return [(r, r.program) for r in (*plan.regions, plan.whole)]


# -- a whole small plan ----------------------------------------------------------------------------


def test_cutting_points_lie_in_their_region(small):
    """Inside the region, but for the contact contours: where the surface rises into the region their
    centre lies outside it by at most R sin(alpha) (so that the ball's contact reaches the boundary)."""
    import shapely

    from freeseg_cad.cam.shapes import region_shapes

    _, surf, regions, locate, plan, _ = small
    shapes = region_shapes(regions, locate, domain=surf.domain)
    for k, r in enumerate(plan.regions):
        prog = r.program
        cut = prog.kind == CUT
        assert cut.sum() > 10
        pts = np.concatenate([prog.xyz[:-1][cut], prog.xyz[1:][cut]])
        out = locate(pts[:, :2]) != k
        assert out.mean() < 0.2, r.id
        if out.any():
            d = shapely.distance(shapes[k], shapely.points(pts[out, :2]))
            assert d.max() <= r.tool.radius_mm, r.id
        # stay-down links are inside too
        link = prog.kind == LINK
        if link.any():
            assert np.all(locate(prog.xyz[1:][link][:, :2]) == k)


def test_the_ball_never_dips_into_the_fitted_surface(small):
    """Fed moves (ends and midpoints) against the fitted surface itself: the mesh is lifted and the
    path's dips are bounded, so the ball goes no deeper than ~1 µm (the target is 2 µm)."""
    wp, surf, _, _, plan, _ = small
    rng = np.random.default_rng(0)
    for r, prog in programs(plan):
        R = prog.tool.radius_mm
        fed = prog.kind != RAPID
        a, b = prog.xyz[:-1][fed], prog.xyz[1:][fed]
        pts = np.concatenate([b, 0.5 * (a + b), 0.25 * a + 0.75 * b])
        pts = pts[rng.choice(len(pts), min(len(pts), 3000), replace=False)]
        gap = ball_clearance(surf.height, pts, R, domain=(0, SIZE, 0, SIZE))
        assert gap.min() >= -0.002, (r.id, gap.min())
        assert gap.min() < 0.01  # it does touch the surface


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
        assert (
            "G17 G21 G90 G94 G40 G49 G80" in text and f"T{r.cam['tool_number']} M6" in text and " M3" in text
        )
        assert f"G43 H{r.cam['tool_number']}" in text and "\nG54\n" in text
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
        # acceleration only adds time; at the feed alone the cutting takes length / F
        assert tp["cutting_s"] >= tp["cutting_mm"] / r.cam["feed_mm_min"] * 60.0 * (1 - 1e-12)
        assert tp["time_s"] > tp["time_s_feed_only"]
        assert tp["stay_down_links"] + tp["retract_links"] > 0
        assert isinstance(tp["retracts"], int) and isinstance(tp["passes"], int)
        assert r.cam["stepover_mm"] == pytest.approx(tp["spacing_mm"], abs=1e-6)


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


def test_mesh_lies_on_or_above_the_surface_within_its_tolerance(mesh_and_surface):
    import matplotlib.tri as mtri

    surf, mesh = mesh_and_surface
    assert mesh.tol_mm <= 0.01 and 0 < mesh.lift_mm <= 0.03 and mesh.below_mm == 0.0
    v, t = mesh.vertices, mesh.triangles
    lift = v[:, 2] - surf.height(v[:, 0], v[:, 1])
    assert lift.min() >= 0.0 and lift.max() == pytest.approx(mesh.lift_mm)
    tri = mtri.Triangulation(v[:, 0], v[:, 1], t)
    interp = mtri.LinearTriInterpolator(tri, v[:, 2])
    xy = np.random.default_rng(2).uniform(0, SIZE, (20000, 2))
    dev = np.asarray(interp(xy[:, 0], xy[:, 1])) - surf.height(xy[:, 0], xy[:, 1])
    assert dev.min() >= -1e-4  # never below (but by round-off between the 12 samples per triangle)
    assert dev.max() <= 0.03  # above by at most the chord and the lift
    # the triangles tile the domain
    p = v[t]
    e1, e2 = p[:, 1, :2] - p[:, 0, :2], p[:, 2, :2] - p[:, 0, :2]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    assert area == pytest.approx(SIZE * SIZE, rel=1e-9)


def test_unlifted_mesh_lies_below_a_convex_surface():
    """What the lift fixes: on a dome the chords lie below the surface (a ball on them gouges)."""
    surf = BSplineSurface.from_heights(
        [0, 0, 0, 20, 20, 20],
        [0, 0, 0, 20, 20, 20],
        2,
        2,
        np.array([[0.0, 2.0, 0.0], [2.0, 4.0, 2.0], [0.0, 2.0, 0.0]]),
    )
    flat = build_surface_mesh(surf, tol_mm=0.01, lift=False)
    lifted = build_surface_mesh(surf, tol_mm=0.01)
    xy = np.random.default_rng(5).uniform(1, 19, (3000, 2))
    for mesh, below in ((flat, True), (lifted, False)):
        d = BallDropper(mesh, 1.0).drop(xy)
        gap = ball_clearance(surf.height, np.column_stack([xy, d]), 1.0, domain=(0, 20, 0, 20))
        assert (gap.min() < -0.003) == below, gap.min()


@pytest.mark.parametrize("R", [0.75, 3.0])
def test_drop_cutters_match_opencamlib_on_the_full_mesh(mesh_and_surface, R):
    import opencamlib as ocl

    _, mesh = mesh_and_surface
    dc = DropCutter(mesh, R, max_tile_triangles=300)
    assert dc.n_tiles > 4
    xy = np.random.default_rng(3).uniform(
        -0.5, SIZE + 0.5, (150, 2)
    )  # some beyond the edge (the ball hangs over)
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
    assert np.allclose(BallDropper(mesh, R).drop(xy), ref, atol=1e-9)


@pytest.mark.parametrize("cls", [DropCutter, BallDropper])
def test_drop_on_an_inclined_plane_is_exact(cls):
    a, b = 0.3, 2.0
    z = np.array([[b, b], [b + 20 * a, b + 20 * a]])  # z = b + a x on [0, 20]^2
    surf = BSplineSurface.from_heights([0, 0, 20, 20], [0, 0, 20, 20], 1, 1, z)
    mesh = build_surface_mesh(surf, tol_mm=0.01, max_edge_mm=2.0)
    R = 1.5
    dc = cls(mesh, R)
    xy = np.random.default_rng(4).uniform(3, 17, (50, 2))
    tip = dc.drop(xy)
    assert np.allclose(tip, b + a * xy[:, 0] + R * (math.sqrt(1 + a * a) - 1), atol=1e-9)
    # along a line: the adaptive sampler keeps the two ends only (the tip path is straight)
    (pl,) = drop_segments(dc, np.array([[4.0, 5.0]]), np.array([[16.0, 9.0]]), step_mm=1.0, tol_mm=0.005)
    assert len(pl) == 2 and np.allclose(pl[:, 2], b + a * pl[:, 0] + R * (math.sqrt(1 + a * a) - 1))


def test_drops_along_a_dome_dip_at_most_the_gouge_tolerance():
    """The chord between two samples of a convex tip path lies below it: the sampler and the
    simplification hold that dip to ``gouge_mm`` while the material side may use ``tol_mm``."""
    surf = BSplineSurface.from_heights(
        [0, 0, 0, 20, 20, 20],
        [0, 0, 0, 20, 20, 20],
        2,
        2,
        np.array([[0.0, 1.0, 0.0], [1.0, 2.0, 1.0], [0.0, 1.0, 0.0]]),
    )
    mesh = build_surface_mesh(surf, tol_mm=0.002)
    dc = BallDropper(mesh, 1.0)
    p0, p1 = np.array([[1.0, 10.0]]), np.array([[19.0, 10.0]])
    for gouge in (0.01, 0.001):
        (pl,) = drop_segments(dc, p0, p1, step_mm=1.0, tol_mm=0.01, gouge_mm=gouge)
        mid = 0.5 * (pl[:-1] + pl[1:])
        dip = dc.drop(mid[:, :2]) - mid[:, 2]  # > 0: the programmed chord is below the dropped path
        assert dip.max() <= gouge * 1.01 and dip.max() > 0.2 * gouge, (gouge, dip.max())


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
    seg = raster_segments(
        inside,
        angle_deg=angle,
        spacing_mm=1.0,
        extent=(ac0[0] - 0.3, ac0[0] + 10.3, ac0[1] + 4.8, ac0[1] + 5.8),
        domain=(0, 40, 0, 40),
    )
    assert len(seg) == 1
    c = (np.vstack([seg.p0, seg.p1]) - origin) @ across
    assert np.allclose(c, 5.3, atol=1e-3)
    assert float(seg.lengths_mm[0]) == pytest.approx(10.0, abs=0.01)
    # a region wide enough keeps its passes on the extent's edges (no shift)
    wide = raster_segments(
        lambda xy: np.ones(len(xy), bool),
        angle_deg=angle,
        spacing_mm=1.0,
        extent=(ac0[0], ac0[0] + 10, ac0[1], ac0[1] + 3.0),
        domain=(-40, 80, -40, 80),
    )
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
    dc = BallDropper(mesh, tool.radius_mm)
    polys = drop_segments(dc, a, b, step_mm=1.0, tol_mm=0.01)
    clear = Clearance(
        mesh, tool.radius_mm, stock_mm=0.3, traverse_mm=m.clearance_mm, approach_mm=m.plunge_mm, max_slope=3.0
    )
    safe = float(mesh.vertices[:, 2].max()) + 0.3 + m.clearance_mm
    prog, info = build_program(
        "T",
        polys,
        dropper=dc,
        clearance=clear,
        inside=inside,
        tool=tool,
        spindle_rpm=24000.0,
        feed_mm_min=768.0,
        machine=m,
        safe_z_mm=safe,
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
    assert prog.xyz[0, 2] == pytest.approx(safe, abs=1e-4) and prog.xyz[-1, 2] == pytest.approx(
        safe, abs=1e-4
    )
    # the traverse over the gap clears the stock (surface + 0.3) by the clearance under the whole ball
    rap = np.flatnonzero((prog.kind == RAPID) & (np.abs(np.diff(prog.xyz[:, 2])) < 1e-9))
    a, b = prog.xyz[rap], prog.xyz[rap + 1]
    pts = sample_moves(a, b, 0.1)
    gap = ball_clearance(
        lambda x, y: np.interp(x, [0, SIZE], [0, 0]) + _surf_height(mesh, x, y) + 0.3,
        pts,
        tool.radius_mm + m.clearance_mm,
    )
    assert gap.min() >= -1e-3


def _surf_height(mesh, x, y):
    import matplotlib.tri as mtri

    v = mesh.vertices
    it = mtri.LinearTriInterpolator(mtri.Triangulation(v[:, 0], v[:, 1], mesh.triangles), v[:, 2])
    z = np.asarray(it(np.clip(x, 0, SIZE), np.clip(y, 0, SIZE)), float)
    return np.nan_to_num(z, nan=-1e3)


def test_the_programs_are_those_of_opencamlibs_drop_cutter(monkeypatch):
    """The path jobs drop with the vectorised :class:`BallDropper` (the same contacts as opencamlib's,
    and several times faster on the many small refinement batches of a job); with opencamlib's own
    ``BatchDropCutter`` in its place the G-code of every region is the same to the written digits."""
    from cam_helpers import site_regions, surface_of

    import freeseg_cad.cam.jobs as jobs
    from freeseg_cad.cam import plan_cam
    from freeseg_cad.workpieces import workpiece

    wp = workpiece("peaks", 12.0)
    surf = surface_of(wp, 0.25)
    regions, locate = site_regions(wp, [(3.0, 3.0), (9.0, 4.0), (6.0, 9.0)])

    def texts():
        plan = plan_cam(surf, regions, locate, scallop_mm=0.05, baselines=False)
        return {k: v for k, v in plan.gcode_texts().items() if k != "whole.nc"}

    ours = texts()
    monkeypatch.setattr(jobs, "BallDropper", lambda mesh, r: DropCutter(mesh, r, threads=1))
    assert texts() == ours
