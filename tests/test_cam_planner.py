"""Planner formulas against exact geometry, the gouge-free tool choice against the workpieces' exact
curvature, and the choice rules (fastest, largest, whole-surface baseline). No tool paths here."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline

from freeseg_cad.cam import (
    cross_curvature,
    feed_mm_min,
    gouge_free_tools,
    load_machine,
    load_tools,
    plan_cam,
    scallop_height_mm,
    spindle_rpm,
    stepover_mm,
    surface_stepover_mm,
    whole_surface_tool,
)
from freeseg_cad.cam.library import Machine
from freeseg_cad.constants import KINDS
from freeseg_cad.errors import InputError
from freeseg_cad.surface import BSplineSurface
from freeseg_cad.workpieces import workpiece

# -- helpers ---------------------------------------------------------------------------------------


def surface_of(wp, pitch: float) -> BSplineSurface:
    """Cubic interpolating B-spline of the workpiece heights (a graph with u = x, v = y)."""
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


def kind_regions(wp, n: int, min_pixels: int):
    """Regions = connected pieces of the exact kind map on an n x n pixel grid (small pieces merged
    into the neighbour they touch most); min radius from the exact k1 at the pixel centres."""
    s = wp.size_mm
    xs = (np.arange(n) + 0.5) * s / n
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    kinds = wp.kinds(X.ravel(), Y.ravel()).reshape(n, n)
    lab = -np.ones((n, n), int)
    kind_of = []
    for k in range(3):
        comp, m = ndimage.label(kinds == k)
        for j in range(1, m + 1):
            lab[comp == j] = len(kind_of)
            kind_of.append(k)
    while True:
        sizes = np.bincount(lab.ravel(), minlength=len(kind_of))
        small = [j for j in range(len(kind_of)) if 0 < sizes[j] < min_pixels]
        if not small:
            break
        j = min(small, key=lambda j: sizes[j])
        m = lab == j
        ring = ndimage.binary_dilation(m) & ~m
        nb = np.bincount(lab[ring], minlength=len(kind_of))
        nb[j] = 0
        lab[m] = int(np.argmax(nb))
    used = np.unique(lab)
    remap = -np.ones(len(kind_of), int)
    remap[used] = np.arange(len(used))
    lab = remap[lab]
    k1 = wp.curvature(X.ravel(), Y.ravel()).k1.reshape(n, n)
    regions = []
    for i, u in enumerate(used):
        m = lab == i
        kmax = k1[m].max()
        regions.append(
            Region(
                f"R{i + 1:02d}",
                KINDS[kind_of[u]],
                float(m.sum() * (s / n) ** 2),
                1 / kmax if kmax > 0 else None,
            )
        )

    def locate(xy):
        xy = np.asarray(xy, float)
        i = np.clip((xy[:, 0] / s * n).astype(int), 0, n - 1)
        j = np.clip((xy[:, 1] / s * n).astype(int), 0, n - 1)
        return lab[i, j]

    return regions, locate, lab


# -- spindle and feed ------------------------------------------------------------------------------


def machine(**kw) -> Machine:
    base = dict(
        name="m",
        path="m.toml",
        max_spindle_rpm=1e6,
        max_feed_mm_min=1e6,
        rapid_mm_min=20000.0,
        tool_change_s=5.0,
        clearance_mm=2.0,
        plunge_mm=0.5,
        plunge_feed_fraction=0.5,
        spindle_step_rpm=0.0,
    )
    base.update(kw)
    return Machine(**base)


def test_spindle_and_feed_formulas_and_caps():
    t = load_tools("default").by_id("BM6")
    n = 1000 * t.cutting_speed_m_min / (math.pi * t.diameter_mm)
    assert spindle_rpm(t, machine()) == pytest.approx(n, abs=0.05)
    assert feed_mm_min(t, n, machine()) == pytest.approx(t.feed_per_tooth_mm * t.flutes * n, abs=0.05)
    assert spindle_rpm(t, machine(max_spindle_rpm=8000.0)) == 8000.0
    assert feed_mm_min(t, 8000.0, machine(max_feed_mm_min=500.0)) == 500.0
    assert spindle_rpm(t, machine(spindle_step_rpm=500.0)) == 500.0 * round(n / 500.0)


def test_paper_preset_reproduces_the_papers_parameters():
    lib, m = load_tools("paper"), load_machine("paper")
    got = {t.diameter_mm: (spindle_rpm(t, m), feed_mm_min(t, spindle_rpm(t, m), m)) for t in lib.tools}
    assert got == {2.0: (15900.0, 6360.0), 5.0: (6400.0, 2560.0), 8.0: (4000.0, 1600.0)}


def test_default_library_feed_does_not_fall_with_diameter():
    """Chip loads growing with the diameter: uncapped, F = fz z 1000 vc / (pi D) is flat or rising."""
    lib, m = load_tools("default"), load_machine("default")
    f = [feed_mm_min(t, spindle_rpm(t, m), m) for t in lib.tools]
    assert all(b >= a - 0.1 for a, b in zip(f[:-1], f[1:], strict=True))
    p = load_tools("paper")
    fp = [feed_mm_min(t, spindle_rpm(t, load_machine("paper")), load_machine("paper")) for t in p.tools]
    assert fp[0] > fp[1] > fp[2]  # the paper's fixed feed per revolution


# -- step-over: the exact two-circle geometry ------------------------------------------------------


def numeric_scallop(R: float, rho: float, convex: bool, d_xy: float, beta: float) -> float:
    """Scallop between two balls whose centres are ``d_xy`` apart horizontally on the offset circle
    of a circular section of radius ``rho`` whose normal at the midpoint is tilted by ``beta``.

    Measured as the largest distance, along the surface normal, from the surface to the first ball
    (ray-circle intersections on 20001 surface points between the two contact points)."""
    A = rho + R if convex else rho - R
    half = math.asin(d_xy / (2 * A * math.cos(beta)))
    sgn = 1.0 if convex else -1.0  # convex: surface on top of the circle; concave: at its bottom
    centres = [A * np.array([math.sin(beta + s * half), sgn * math.cos(beta + s * half)]) for s in (-1, 1)]
    psi = np.linspace(beta - half, beta + half, 20001)
    u = np.column_stack([np.sin(psi), sgn * np.cos(psi)])
    t = np.full(len(psi), np.inf)
    for c in centres:
        uc = u @ c
        disc = uc * uc - c @ c + R * R
        root = np.sqrt(np.maximum(disc, 0.0))
        hit = disc >= 0
        ti = (uc - root) - rho if convex else rho - (uc + root)
        t = np.minimum(t, np.where(hit, np.maximum(ti, 0.0), np.inf))
    return float(t.max())


CASES = [
    (R, rho, convex, beta)
    for R in (0.5, 1.0, 4.0)
    for rho in (2.0, 7.5, 40.0)
    for convex in (True, False)
    for beta in (0.0, 35.0)
    if convex or rho > R / 0.9  # a concave section the ball fits (gouge-free)
]


@pytest.mark.parametrize(("R", "rho", "convex", "beta_deg"), CASES)
def test_stepover_against_two_balls_on_a_circle(R, rho, convex, beta_deg):
    h = 0.05
    beta = math.radians(beta_deg)
    k = -1 / rho if convex else 1 / rho
    d = float(stepover_mm(R, h, k, math.cos(beta)))
    assert numeric_scallop(R, rho, convex, d, beta) == pytest.approx(h, rel=1e-3)
    assert float(scallop_height_mm(R, d, k, math.cos(beta))) == pytest.approx(h, rel=1e-9)


def test_plane_stepover_and_the_direction_of_the_corrections():
    R, h = 2.0, 0.05
    plane = float(stepover_mm(R, h))
    assert plane == pytest.approx(2 * math.sqrt(h * (2 * R - h)))
    assert float(scallop_height_mm(R, plane)) == pytest.approx(h)
    # on the surface (arc between contact paths): smaller on convex, larger on concave
    assert surface_stepover_mm(R, h, -0.1) < surface_stepover_mm(R, h, 0.0) < surface_stepover_mm(R, h, 0.1)
    # tool centres in xy (what the raster programs): the other way round
    assert stepover_mm(R, h, -0.1) > plane > stepover_mm(R, h, 0.1)
    # the textbook approximation sqrt(8 h R rho / (rho +- R)) (with 2R - h for 2R) on a large radius
    rho = 200.0
    assert float(surface_stepover_mm(R, h, -1 / rho)) == pytest.approx(
        math.sqrt(4 * h * (2 * R - h) * rho / (rho + R)), rel=2e-3
    )
    assert float(surface_stepover_mm(R, h, 1 / rho)) == pytest.approx(
        math.sqrt(4 * h * (2 * R - h) * rho / (rho - R)), rel=2e-3
    )
    # a slope across the passes shrinks the xy spacing by its cosine
    assert float(stepover_mm(R, h, 0.0, 0.5)) == pytest.approx(plane / 2)


def test_cross_curvature_is_exact_on_a_cylinder_and_a_sphere():
    rho, yc = 12.0, 0.0
    y = np.linspace(-10, 10, 41)
    w = np.sqrt(rho * rho - (y - yc) ** 2)
    g1, g2 = -(y - yc) / w, -(rho * rho) / w**3  # z = sqrt(rho^2 - y^2): convex cylinder along x
    zero = np.zeros_like(y)
    k, c = cross_curvature(zero, g1, zero, zero, g2, 0.0)  # passes along x: across is y
    assert np.allclose(k, -1 / rho) and np.allclose(c, 1 / np.sqrt(1 + g1 * g1))
    k90, c90 = cross_curvature(zero, g1, zero, zero, g2, 90.0)  # passes along y: across is x, straight
    assert np.allclose(k90, 0.0)
    # a bowl (sphere, concave): every normal curvature is 1/r, also with a slope along the passes
    r = 9.0
    rng = np.random.default_rng(1)
    x, yy = rng.uniform(-6, 6, 50), rng.uniform(-6, 6, 50)
    q = np.sqrt(r * r - x * x - yy * yy)
    fx, fy = x / q, yy / q
    fxx, fyy, fxy = (r * r - yy * yy) / q**3, (r * r - x * x) / q**3, x * yy / q**3
    for ang in (0.0, 30.0, 90.0, 137.0):
        k, _ = cross_curvature(fx, fy, fxx, fxy, fyy, ang)
        assert np.allclose(k, 1 / r)


# -- gouge-free tools and the choice ---------------------------------------------------------------


def test_gouge_free_candidates_and_whole_surface_tool():
    lib = load_tools("default")
    assert gouge_free_tools(lib, None) == lib.tools
    c = gouge_free_tools(lib, 3.0)
    assert c and all(t.radius_mm <= 0.9 * 3.0 for t in c) and c[-1].radius_mm == 2.5
    assert gouge_free_tools(lib, 0.3) == ()
    regs = [Region("R01", "convex", 1.0, None), Region("R02", "concave", 1.0, 1.7)]
    assert whole_surface_tool(lib, regs).diameter_mm == 3.0
    # no ball fits: the smallest one (its unreachable spots become rest areas), never an error
    assert whole_surface_tool(lib, [Region("R01", "concave", 1.0, 0.2)]) == lib.tools[0]


@pytest.fixture(scope="module")
def peaks():
    wp = workpiece("peaks", 30.0)
    regions, locate, lab = kind_regions(wp, 60, 40)
    return wp, surface_of(wp, 0.25), regions, locate, lab


def test_every_tool_is_gouge_free_against_the_exact_curvature(peaks):
    wp, surf, regions, locate, lab = peaks
    assert {r.kind for r in regions} == set(KINDS)
    plan = plan_cam(
        surf, regions, locate, tools="default", machine="default", scallop_mm=0.05, toolpaths=False
    )
    # exact k1 on a grid 3x finer than the regions' pixels
    n = lab.shape[0] * 3
    xs = (np.arange(n) + 0.5) * wp.size_mm / n
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel()])
    k1 = wp.curvature(pts[:, 0], pts[:, 1]).k1
    owner = locate(pts)
    for i, rp in enumerate(plan.regions):
        kmax = k1[owner == i].max()
        if kmax > 0:
            assert rp.cam["tool_diameter_mm"] / 2 <= 1 / kmax, rp.id
        assert rp.cam["tool_type"] == "ball"
    whole_r = plan.whole.cam["tool_diameter_mm"] / 2
    assert whole_r <= 1 / k1.max()
    # the baseline is the largest gouge-free ball everywhere (at the regions' points and between them)
    lib = load_tools("default")
    bigger = [t for t in lib.tools if t.radius_mm > whole_r]
    rmin = min(r.min_radius_of_curvature_mm for r in regions if r.min_radius_of_curvature_mm)
    rho = min(rmin, 1 / k1.max())
    assert all(t.radius_mm > lib.gouge_safety_factor * rho * 0.98 for t in bigger)
    assert plan.comparison is None and all(r.toolpath is None for r in plan.regions)


def test_cam_dict_has_the_design_keys_and_plain_values(peaks):
    _, surf, regions, locate, _ = peaks
    plan = plan_cam(surf, regions, locate, scallop_mm=0.05, toolpaths=False)
    need = {
        "tool_type",
        "tool_diameter_mm",
        "spindle_rpm",
        "feed_mm_min",
        "stepover_mm",
        "scallop_height_mm",
        "depth_of_cut_mm",
    }
    m = load_machine("default")
    ints = {"tool_number", "flutes"}
    for r in (*plan.regions, plan.whole):
        assert need <= set(r.cam)
        assert {"rest_area_mm2", "rest_max_height_mm", "rest_ball_radius_mm"} <= set(r.cam)
        for k, v in r.cam.items():
            want = int if k in ints else (type(None), float) if k == "rest_ball_radius_mm" else (float, str)
            assert isinstance(v, want) and not isinstance(v, bool), (k, v)
        assert r.cam["spindle_rpm"] <= m.max_spindle_rpm and r.cam["feed_mm_min"] <= m.max_feed_mm_min
        assert r.cam["scallop_height_mm"] == 0.05 and r.cam["depth_of_cut_mm"] == 0.3
        assert 0 < r.cam["stepover_mm"] <= r.cam["tool_diameter_mm"] / 2
        assert r.cam["feed_mm_min"] == pytest.approx(
            r.cam["feed_per_tooth_mm"] * r.cam["flutes"] * r.cam["spindle_rpm"], rel=1e-5
        )


def test_fastest_never_estimated_slower_than_the_whole_surface_tool(peaks):
    _, surf, regions, locate, _ = peaks
    plan = plan_cam(surf, regions, locate, scallop_mm=0.05, toolpaths=False)
    seg = sum(r.estimate_s for r in plan.regions)
    assert seg < plan.whole.estimate_s
    largest = plan_cam(surf, regions, locate, scallop_mm=0.05, toolpaths=False, choice="largest")
    lib = load_tools("default")
    wp = workpiece("peaks", 30.0)
    xs = (np.arange(180) + 0.5) * 30.0 / 180
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel()])
    k1, owner = wp.curvature(pts[:, 0], pts[:, 1]).k1, locate(pts)
    for i, (r, reg) in enumerate(zip(largest.regions, regions, strict=True)):
        # the largest ball that fits the region's points and its surface between them
        assert r.tool in gouge_free_tools(lib, reg.min_radius_of_curvature_mm)
        nxt = [t for t in lib.tools if t.radius_mm > r.tool.radius_mm]
        if nxt:
            rho = min(reg.min_radius_of_curvature_mm or np.inf, 1 / max(k1[owner == i].max(), 1e-12))
            assert nxt[0].radius_mm > lib.gouge_safety_factor * rho * 0.95, r.id


def test_paper_preset_fastest_is_the_small_ball_and_the_papers_choice_is_slower(peaks):
    """With 0.4 mm/rev a larger ball cuts less area per minute (step-over ~ sqrt(D), feed ~ 1/D):
    the planner must not echo the paper's choice of the largest ball."""
    _, surf, regions, locate, _ = peaks
    fast = plan_cam(surf, regions, locate, tools="paper", machine="paper", scallop_mm=0.05, toolpaths=False)
    assert all(r.cam["tool_diameter_mm"] == 2.0 for r in fast.regions)
    big = plan_cam(
        surf,
        regions,
        locate,
        tools="paper",
        machine="paper",
        scallop_mm=0.05,
        toolpaths=False,
        choice="largest",
    )
    assert any(r.cam["tool_diameter_mm"] > 2.0 for r in big.regions)
    assert sum(r.estimate_s for r in big.regions) > sum(r.estimate_s for r in fast.regions)


def test_bad_requests(peaks):
    _, surf, regions, locate, _ = peaks
    for h in (0.0, -1.0, float("nan"), 0.6):
        with pytest.raises(InputError, match="scallop"):
            plan_cam(surf, regions, locate, scallop_mm=h, toolpaths=False)
    with pytest.raises(InputError, match="choice"):
        plan_cam(surf, regions, locate, toolpaths=False, choice="paper")
    with pytest.raises(ValueError, match="locate"):
        plan_cam(surf, regions, lambda xy: np.full(len(xy), len(regions)), toolpaths=False)
    with pytest.raises(InputError, match="work-zero"):
        plan_cam(surf, regions, locate, toolpaths=False, work_zero="middle")
    with pytest.raises(InputError, match="G54 to G59"):
        plan_cam(surf, regions, locate, toolpaths=False, work_offset="G53")


def test_a_region_tighter_than_every_ball_plans_with_the_smallest(peaks):
    """Formerly a CamError ("add a smaller ball", exit 2, nothing written): now the smallest ball."""
    _, surf, regions, locate, _ = peaks
    tight = [
        Region(r.id, r.kind, r.area_mm2, 0.3 if i == 0 else r.min_radius_of_curvature_mm)
        for i, r in enumerate(regions)
    ]
    plan = plan_cam(surf, tight, locate, toolpaths=False)
    assert plan.regions[0].tool == load_tools("default").tools[0]


def test_when_segmenting_cannot_win_the_plan_is_one_raster():
    from freeseg_cad.cam.results import Baseline, Comparison, ProgramSummary

    whole = ProgramSummary(100.0, 50.0, 48.0, 47.0, 95.0, 0.0, 0.0, 1, ("whole",))
    seg = ProgramSummary(104.0, 53.0, 51.0, 49.0, 96.0, 1.0, 1.0, 1, ("R01", "R02"))
    base = (Baseline("single_raster", "D2", 2.0, whole),)
    plain = Comparison("D2", 2.0, whole, seg, base)
    assert plain.time_reduction == pytest.approx(1 - 53 / 50) and plain.to_json()["time_reduction_vs"] == {
        "single_raster": pytest.approx(1 - 53 / 50)
    }
    c = Comparison("D2", 2.0, whole, whole, base, "segmenting would take 3.0 s longer", seg).to_json()
    assert c["segmented"]["time_s"] == c["whole"]["time_s"] == 50.0
    assert c["segmented"]["length_mm"] == 100.0 and c["segmented"]["plan"] == "whole-surface raster"
    assert c["time_reduction"] == 0.0 == 1 - c["segmented"]["time_s"] / c["whole"]["time_s"]
    assert c["segmented_by_region"] == seg.to_json() and "3.0 s" in c["note"]


@pytest.mark.parametrize(
    ("slope", "width_mm", "largest_mm"),
    [(1.0, 2.0, 5.0), (0.0, 2.0, 12.0), (1.0, 10.0, 12.0)],
)
def test_a_ball_whose_contact_cannot_reach_across_a_narrow_steep_region_is_not_offered(
    slope, width_mm, largest_mm
):
    """On a 45 degree wall a ball touches ``R sin 45`` from its centre: across a 2 mm strip a D12's
    contact (4.2 mm away) and a D6's (2.1 mm) stay outside it, a D5's (1.8 mm) reaches; on a flat
    strip, or a wide one, every ball does."""
    from types import SimpleNamespace

    import shapely

    from freeseg_cad.cam.planner import _reaching

    lib = load_tools("default")
    g = np.full((4, 4), slope)
    an = SimpleNamespace(fx=g, fy=np.zeros_like(g))
    strip = shapely.box(0.0, 0.0, 40.0, width_mm)
    got = _reaching(lib.tools, an, np.ones_like(g, bool), strip)
    assert max(t.diameter_mm for t in got) == largest_mm
    assert [t.id for t in got] == [t.id for t in lib.tools if t.diameter_mm <= largest_mm]


def test_the_lazy_tool_options_find_the_exhaustive_fastest_with_fewer_estimates(peaks):
    """ToolOptions prunes candidates by a lower bound: its fastest and each tool's entry equal the
    exhaustive estimates of every (tool, direction), and fewer than all of them were estimated."""
    from freeseg_cad.cam import choice
    from freeseg_cad.cam.analysis import analyse_surface
    from freeseg_cad.cam.context import GridIn

    _, surf, regions, locate, _ = peaks
    an = analyse_surface(surf, locate, len(regions), 0.25)
    lib = load_tools("default")
    st = choice.Settings(load_machine("default"), 0.05, lib.gouge_safety_factor)
    angles = [0.0, 90.0, 30.0]
    calls = []
    real = choice.estimate_time_s

    def counted(*a, **kw):
        calls.append(kw["spacing"])
        return real(*a, **kw)

    pruned = 0
    for k in range(len(regions)):
        sel = an.labels == k
        if np.count_nonzero(sel) < choice.MIN_PRUNE_CELLS:
            continue
        opts = choice.best_per_tool(an, GridIn(an, k), sel, lib.tools, angles, st)
        exhaustive = {}
        for c in opts._pending.values():
            for cand in c:
                est = real(
                    an,
                    GridIn(an, k),
                    sel,
                    angle=cand.angle_deg,
                    spacing=cand.stepover_mm,
                    feed=st.feed(cand.tool),
                    machine=st.machine,
                    ft_factor=cand.ft_factor,
                    contour_mm=0.0,
                )
                assert cand.bound_s <= est  # the bound is a bound here
                tid = cand.tool.id
                exhaustive[tid] = min(exhaustive.get(tid, np.inf), est)
        calls.clear()
        choice.estimate_time_s = counted
        try:
            best = opts.fastest()
            pruned += len(lib.tools) * len(angles) - len(calls)
            assert best.estimate_s == min(exhaustive.values())
            assert best.estimate_s == exhaustive[best.tool.id]
            assert {t: opts[t].estimate_s for t in opts} == exhaustive
        finally:
            choice.estimate_time_s = real
    assert pruned > 0
