"""Nothing left uncut (issue 11), checked with the test-only z-map of tests/cam_helpers.py (dense ball
stamps along every fed move; the package's simulator is freeseg_cad.verify): after all region programs
the gouge is <= 2 µm, the scallop p99 <= 1.1 x target in every region, no cell along the part's edges
and at most 0.1 % of the part keeps more than twice the target; with an outline the tool centre
reaches it and stays inside; a thin arm between two passes is finished by the contour pass."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from cam_helpers import SMALL_SIZE, ZMap, small_plan, surface_from

from freeseg_cad.cam import load_machine, load_tools, plan_cam
from freeseg_cad.cam.gcode import CUT
from freeseg_cad.cam.jobs import PathJob, run_path_job
from freeseg_cad.cam.mesh import build_surface_mesh
from freeseg_cad.cam.shapes import InShape, contour_polylines
from freeseg_cad.locate import Locator

CELL = 0.025


def residual(surf, programs, domain, cell=CELL):
    zm = ZMap.stock(surf.height, domain, cell, 0.3)
    for p in programs:
        zm.cut(p)
    X, Y = zm.centres()
    return X, Y, zm.z - surf.height(X.ravel(), Y.ravel()).reshape(X.shape)


@pytest.fixture(scope="module")
def small():
    wp, surf, regions, locate, plan = small_plan()
    X, Y, res = residual(surf, [r.program for r in plan.regions], (0, SMALL_SIZE, 0, SMALL_SIZE))
    return plan, locate, X, Y, res


def test_region_programs_together_finish_the_part(small):
    plan, locate, X, Y, res = small
    h = plan.scallop_mm
    assert -res.min() <= 0.002  # gouge
    lab = locate(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)
    for k, r in enumerate(plan.regions):
        p99 = float(np.percentile(res[lab == k], 99))
        assert p99 <= 1.1 * h, (r.id, p99)
    assert np.mean(res > 2 * h) <= 0.001
    # along the part's edges (the strip a raster's outermost pass used to miss)
    edge = np.minimum.reduce([X, Y, SMALL_SIZE - X, SMALL_SIZE - Y]) < 1.0
    assert res[edge].max() <= 2 * h and np.percentile(res[edge], 99) <= 1.1 * h


def test_the_single_raster_finishes_the_part_too(small):
    plan, *_ = small
    _, surf, *_ = small_plan()
    _, _, res = residual(surf, [plan.whole.program], (0, SMALL_SIZE, 0, SMALL_SIZE), cell=0.04)
    h = plan.scallop_mm
    assert -res.min() <= 0.002 and np.percentile(res, 99) <= 1.1 * h and np.mean(res > 2 * h) <= 0.001


def bowl(x, y):
    return ((x - 12.0) ** 2 + (y - 12.0) ** 2) / 120.0


def test_with_an_outline_the_tool_centre_reaches_it_and_stays_inside():
    size = 24.0
    surf = surface_from(bowl, size, 0.5)
    outline = (
        shapely.Point(12.0, 12.0).buffer(10.0, quad_segs=32).difference(shapely.box(10.0, 10.0, 14.0, 13.0))
    )  # a disc with a rectangular hole
    locate = Locator(np.array([[6.0, 12.0], [18.0, 12.0]]), np.array([0, 1]), outline)
    from cam_helpers import Region

    regions = [Region("R01", "concave", 150.0, 60.0), Region("R02", "concave", 150.0, 60.0)]
    plan = plan_cam(surf, regions, locate, scallop_mm=0.05, outline=outline, baselines=False)
    ring = outline.boundary
    pts = [ring.interpolate(t, normalized=True) for t in np.linspace(0, 1, 400, endpoint=False)]
    for rp in (*plan.regions, plan.whole):
        prog = rp.program
        cut = prog.kind == CUT
        a, b = prog.xyz[:-1][cut], prog.xyz[1:][cut]
        # every cutting point inside the outline (holes excluded): within a written unit of it
        ends = np.concatenate([a, b])[:, :2]
        assert np.all(shapely.distance(outline, shapely.points(ends)) <= 1e-4), rp.id

    def cuts(prog):
        c = prog.kind == CUT
        return np.stack([prog.xyz[:-1][c][:, :2], prog.xyz[1:][c][:, :2]], 1).tolist()

    edge = shapely.points([(p.x, p.y) for p in pts])
    half = 0.5 * max(r.cam["stepover_mm"] for r in plan.regions)
    for progs, s in (
        ([r.program for r in plan.regions], half),
        ([plan.whole.program], 0.5 * plan.whole.cam["stepover_mm"]),
    ):
        lines = shapely.multilinestrings(sum((cuts(p) for p in progs), []))
        gap = shapely.distance(lines, edge)
        # the tool centre runs along the outline (contours) or ends its passes on it where they meet it
        # at a steep angle: no edge point is farther from it than half a step-over (as in the interior)
        assert gap.max() <= s + 0.01
        assert np.mean(gap < 0.01) > 0.5  # most of the outline is followed by the tool centre


def _arm_job(contours: bool):
    """A region with a 0.3 mm arm parallel to its 0 deg passes, lying between two of them."""
    size = 20.0
    surf = surface_from(bowl, size, 0.5)
    mesh = build_surface_mesh(surf, tol_mm=0.0025)
    shape = shapely.union_all(
        [
            shapely.box(1, 1, 19, 8),
            shapely.box(17, 8, 18, 14),
            shapely.box(1, 14, 19, 19),
            shapely.box(2, 12.3, 18, 12.6),
        ]
    )
    tool = load_tools("default").by_id("BM4")
    m = load_machine("default")
    offsets = np.arange(1.0, 19.01, 1.2)  # 11.8 and 13.0 bracket the arm at 12.3-12.6
    offsets[0], offsets[-1] = 1.0 + 5e-4, 19.0 - 5e-4
    pl = tuple(contour_polylines(shape, angle_deg=0.0, pass_offsets=offsets)) if contours else ()
    job = PathJob(
        "A",
        tool,
        m,
        mesh,
        InShape((0, size, 0, size), shape),
        0.0,
        offsets,
        (0.0, 20.0),
        pl,
        (0, size, 0, size),
        12000.0,
        800.0,
        float(mesh.vertices[:, 2].max()) + 3,
        0.3,
        0.5,
        0.002,
        0.001,
    )
    return surf, shape, run_path_job(job)


def test_a_thin_arm_between_two_passes_is_finished_by_the_contour_and_was_not_before():
    h = 0.05
    for contours, finished in ((True, True), (False, False)):
        surf, shape, res_ = _arm_job(contours)
        X, Y, res = residual(surf, [res_.program], (2.5, 16.5, 11.8, 13.1), cell=0.02)
        arm = shapely.contains_xy(shapely.box(3, 12.32, 16, 12.58), X, Y)
        worst = float(res[arm].max())
        assert (worst <= 1.1 * h) == finished, (contours, worst)
        if not finished:
            assert worst > 2 * h  # the material the issue found on thin arms


def _slope_plan(monkeypatch, contact: bool):
    """z = 0.5 y on 20 x 20 mm, cut at y = 10: uphill a region any ball fits (a D12), downhill one that
    takes at most a D4. The D12 with its centre on the boundary touches the slope 2.7 mm uphill."""
    from cam_helpers import Region

    import freeseg_cad.cam.programs as programs

    if not contact:
        monkeypatch.setattr(programs, "_contact_contours", lambda *a, **k: [])
    surf = surface_from(lambda x, y: 0.5 * y, 20.0, 1.0)
    locate = Locator(np.array([[10.0, 15.0], [10.0, 5.0]]), np.array([0, 1]))
    regions = [Region("R01", "convex", 200.0, None), Region("R02", "convex", 200.0, 2.5)]
    plan = plan_cam(surf, regions, locate, scallop_mm=0.05, baselines=False)
    assert plan.region("R01").tool.id == "BM12" and plan.region("R02").tool.diameter_mm <= 4.0
    X, Y, res = residual(surf, [r.program for r in plan.regions], (2.0, 18.0, 8.0, 14.0), cell=0.04)
    return res[(Y > 10.05) & (Y < 12.5)]


def test_the_strip_above_a_boundary_on_a_slope_is_finished_by_the_contact_contours(monkeypatch):
    assert np.percentile(_slope_plan(monkeypatch, True), 99) <= 1.1 * 0.05


def test_without_contact_contours_the_strip_above_a_boundary_on_a_slope_kept_its_stock(monkeypatch):
    assert _slope_plan(monkeypatch, False).max() > 2 * 0.05


def test_the_rim_of_a_hole_on_a_slope_is_finished_and_the_ball_rests_on_the_rim_not_in_the_hole():
    """z = 0.5 y with a ⌀8 through-hole: above the hole the surface rises away from it, so a ball with
    its centre on the rim touches the slope ``R sin(alpha)`` uphill and leaves a strip along the rim.
    The contact contours move the centre out over the hole (by less than ``R``: the ball still rests
    on the part's rim and the mesh's triangles across it), against the contact's own offset: the
    strip is finished, nothing gouged. (The held-back plate with holes kept 0.1 mm along a rim
    before: its contact contours held the centre on the rim.)"""
    from cam_helpers import Region

    size, h = 30.0, 0.05
    surf = surface_from(lambda x, y: 0.5 * y, size, 1.0)
    hole = shapely.Point(15.0, 15.0).buffer(4.0, quad_segs=32)
    outline = shapely.box(0.0, 0.0, size, size).difference(hole)
    locate = Locator(np.array([[15.0, 15.0]]), np.array([0]), outline)
    regions = [Region("R01", "convex", 800.0, None)]
    plan = plan_cam(surf, regions, locate, scallop_mm=h, outline=outline, baselines=False)
    assert plan.region("R01").tool.radius_mm >= 3.0  # a big ball: its contact is far uphill
    box = (5.0, 25.0, 12.0, 25.0)
    X, Y, res = residual(surf, [r.program for r in plan.regions], box, cell=0.04)
    part = shapely.contains_xy(outline.buffer(-0.05), X, Y)
    rim = part & shapely.contains_xy(hole.buffer(3.0), X, Y) & (Y > 17.0)  # the uphill side
    assert rim.sum() > 1000
    assert -res[part].min() <= 0.002  # no gouge: the ball never went into the hole below the rim
    assert np.percentile(res[rim], 99) <= 1.1 * h and res[rim].max() <= 2 * h
