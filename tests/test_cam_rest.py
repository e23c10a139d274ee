"""Tight spots never fail the run (issue 11): a region with a concave spot tighter than every ball gets
the smallest ball and a rest area (area, material left against a brute-force ball closing, the ball
that would reach it) with a notice; with tool paths and from the command line too."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from cam_helpers import ZMap, ball_clearance, site_regions, surface_from

from freeseg_cad.cam import Tool, ToolLibrary, load_tools, plan_cam
from freeseg_cad.cam.analysis import ball_residual
from freeseg_cad.curvature import surface_curvature

SIZE, A, SIGMA = 12.0, 1.0, 0.5  # a Gaussian dimple: concave radius sigma^2 / A = 0.25 mm at its centre
H = 0.05  # below the 76 µm the D1 leaves in the dimple


def dimple(x, y):
    return -A * np.exp(-((x - 6.0) ** 2 + (y - 6.0) ** 2) / (2 * SIGMA**2))


class _Part:
    size_mm = SIZE


@pytest.fixture(scope="module")
def part():
    surf = surface_from(dimple, SIZE, 0.05)
    regions, locate = site_regions(
        _Part, np.array([[4.0, 6.0], [10.0, 6.0]]), k1_of=lambda x, y: surface_curvature(surf, x, y).k1
    )
    return surf, regions, locate


def brute_residual_at_centre(R: float, step: float = 0.01) -> float:
    """The material a ball of radius R leaves at the dimple's centre, by brute force: every tip
    position within R of the centre, each dropped on every surface point within R of it."""
    g = np.arange(-R, R + step / 2, step)
    Q = np.array([(x, y) for x in g for y in g if x * x + y * y <= R * R])
    lift = np.sqrt(np.maximum(R * R - (Q**2).sum(1), 0.0))
    tips = np.array([(dimple(6 + q[0] + Q[:, 0], 6 + q[1] + Q[:, 1]) - R + lift).max() for q in Q])
    return float((tips + R - lift).min() - dimple(6.0, 6.0))


def test_the_region_gets_the_smallest_ball_a_rest_area_and_a_notice(part):
    surf, regions, locate = part
    assert regions[0].min_radius_of_curvature_mm == pytest.approx(0.25, abs=0.01)
    plan = plan_cam(surf, regions, locate, scallop_mm=H, toolpaths=False)
    lib = load_tools("default")
    r = plan.region("R01")
    assert r.tool == lib.tools[0]  # D1: radius 0.5 > 0.25
    exact = brute_residual_at_centre(r.tool.radius_mm)
    assert 0.07 < exact < 0.08
    cam = r.cam
    # an upper bound of the exact closing, within the rim's slope times the grid
    assert exact - 5e-4 <= cam["rest_max_height_mm"] <= exact + 1.3 * 0.05  # (grid: the bottom between cells)
    assert cam["rest_ball_radius_mm"] is None  # no ball of the library fits a 0.25 mm radius
    # the spot the ball cannot reach, grown by its radius (where the raster is not tightened)
    assert np.pi * 0.5**2 < cam["rest_area_mm2"] < np.pi * (1.5 * SIGMA + 0.5) ** 2
    other = plan.region("R02").cam
    assert other["rest_area_mm2"] == 0.0 and other["rest_max_height_mm"] == 0.0
    assert other["rest_ball_radius_mm"] is None
    (note,) = plan.notices
    assert note.code == "rest_area" and note.region == "R01"
    assert "0.25" in note.message and "D1" in note.message and "smaller ball" in note.message


def test_a_spot_the_samples_missed_gets_a_ball_that_fits_it(part, tmp_path):
    """The region's points say 5 mm (they missed the dimple); its grid cells see 0.25 mm: it takes
    the 0.4 mm ball that fits, and has no rest."""
    surf, regions, locate = part
    lib = tmp_path / "lib.toml"
    tool = '[[tool]]\nid = "{}"\ndiameter_mm = {}\nflutes = 2\ncutting_speed_m_min = 250.0\n'
    tool += "feed_per_tooth_mm = {}\n"
    lib.write_text('name = "small"\n' + tool.format("B04", 0.4, 0.003) + tool.format("B1", 1.0, 0.008))
    blind = [type(r)(r.id, r.kind, r.area_mm2, 5.0) for r in regions]
    plan = plan_cam(surf, blind, locate, tools=lib, scallop_mm=H, toolpaths=False, choice="largest")
    cam = plan.region("R01").cam
    assert cam["tool_id"] == "B04" and cam["rest_area_mm2"] == 0.0 and not plan.notices


def test_the_rest_ball_is_the_largest_of_the_library_that_fits_the_spot(part, tmp_path):
    from freeseg_cad.cam.analysis import analyse_surface
    from freeseg_cad.cam.rest import rest_figures, rest_maps, rest_notice
    from freeseg_cad.cam.shapes import InRegion

    surf, regions, locate = part
    lib = load_tools("default")
    big = lib.by_id("BM2")  # a region planned with the D2 over the dimple
    an = analyse_surface(surf, locate, 2, 0.05)
    sel = an.labels == 0
    maps = rest_maps(surf, an, sel, InRegion(locate, 0), big.radius_mm, threshold_mm=H)
    b04 = Tool("B04", 99, 0.4, 2, 100.0, 0.003, 0.2)
    small = ToolLibrary(lib.name, lib.path, (b04, *lib.tools), lib.gouge_safety_factor, lib.depth_of_cut_mm)
    rest = rest_figures(maps, an, sel, big, small)
    assert (
        rest.area_mm2 > 0
        and rest.ball_radius_mm == 0.2
        and rest.min_radius_mm == pytest.approx(0.25, abs=0.01)
    )
    assert "finish it with a ball of radius 0.2 mm" in rest_notice("R01", rest, big, small).message
    assert rest_figures(maps, an, sel, big, lib).ball_radius_mm is None  # the default library has none


def test_ball_residual_is_exact_for_a_spherical_pit():
    """A spherical cap of radius 1 (rim radius 0.8) in a plane, a ball of radius 2 resting on the rim."""
    p, n = 0.05, 60
    x = (np.arange(2 * n + 1) - n) * p
    X, Y = np.meshgrid(x, x, indexing="ij")
    r = np.hypot(X, Y)
    rho, rim, R = 1.0, 0.8, 2.0
    zc = np.sqrt(rho**2 - rim**2)
    z = np.where(r < rim, zc - np.sqrt(np.maximum(rho**2 - r**2, 0)), 0.0)
    res = ball_residual(z, R, p, p)
    assert res[n, n] == pytest.approx((np.sqrt(R**2 - rim**2) - R) - (zc - rho), abs=1e-9)
    assert res[r > rim + 1e-9].max() < 1e-12


def test_with_tool_paths_the_plan_succeeds_without_gouging_and_leaves_the_rest(part):
    surf, regions, locate = part
    plan = plan_cam(surf, regions, locate, scallop_mm=H, toolpaths=True, baselines=False)
    prog = plan.region("R01").program
    R = prog.tool.radius_mm
    fed = prog.xyz[1:][prog.kind != 0]
    gap = ball_clearance(surf.height, fed, R, domain=(0, SIZE, 0, SIZE))
    assert gap.min() >= -0.002
    zm = ZMap.stock(surf.height, (4.5, 7.5, 4.5, 7.5), 0.02, 0.3)
    for r in plan.regions:
        zm.cut(r.program)
    X, Y = zm.centres()
    left = zm.z - surf.height(X.ravel(), Y.ravel()).reshape(X.shape)
    at_centre = left[np.hypot(X - 6, Y - 6) < 0.03].max()
    # the programs leave at least what the ball's closing leaves, and about that much
    assert (
        brute_residual_at_centre(R) - 0.002
        <= at_centre
        <= plan.region("R01").cam["rest_max_height_mm"] + 0.02
    )


def test_the_command_line_exits_0_on_a_cloud_with_a_spot_tighter_than_every_ball(tmp_path):
    g = np.arange(0.0, SIZE + 1e-9, 0.1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    cloud = tmp_path / "dimple.txt"
    np.savetxt(cloud, np.column_stack([X.ravel(), Y.ravel(), dimple(X, Y).ravel()]), fmt="%.6f")
    out = tmp_path / "out"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "freeseg_cad.cli",
            "segment",
            str(cloud),
            "-o",
            str(out),
            "--scallop-mm",
            str(H),
            "--no-report",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "manifest.json").read_text())
    rest = [reg for reg in m["regions"] if reg["cam"]["rest_area_mm2"] > 0]
    assert rest and all(reg["cam"]["rest_max_height_mm"] > H for reg in rest)
    assert all(reg["min_radius_of_curvature_mm"] < 0.45 for reg in rest)
    assert (out / "toolpaths" / f"{rest[0]['id']}.nc").is_file()
