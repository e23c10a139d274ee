"""Measuring patterns and part outlines of the parametric workpieces, against exact answers."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.spatial import cKDTree

from freeseg_cad.cli import main
from freeseg_cad.errors import InputError
from freeseg_cad.workpieces import (
    OUTLINES,
    PATTERNS,
    exact_surface_area_mm2,
    sample_points,
    workpiece,
    workpiece_outline,
)

EXACT_XY = {
    "square": 100.0 * 100.0,
    "disc": np.pi * 50.0**2,
    "L": 0.75 * 100.0 * 100.0,
    "holes": 100.0 * 100.0 - np.pi * (12.0**2 + 5.0**2),
}


def _old_sample_points(wp, *, pitch_mm, noise_mm, seed, scattered, n_points=None):
    """sample_points as it was before patterns and outlines (commit 16e061a)."""
    rng = np.random.default_rng(seed)
    s = wp.size_mm
    m = int(round(s / pitch_mm)) + 1
    if scattered:
        n = n_points or m * m
        x, y = rng.uniform(0, s, n), rng.uniform(0, s, n)
    else:
        g = np.linspace(0.0, s, m)
        X, Y = np.meshgrid(g, g, indexing="ij")
        x, y = X.ravel(), Y.ravel()
    z = wp.height(x, y) + rng.normal(0.0, noise_mm, x.size) if noise_mm > 0 else wp.height(x, y)
    return np.column_stack([x, y, z])


@pytest.mark.parametrize(
    "kw",
    [
        dict(name="paper", size=100, pitch_mm=1.0, noise_mm=0.0035, seed=0, scattered=False),
        dict(name="peaks", size=50, pitch_mm=0.7, noise_mm=0.002, seed=2, scattered=False),
        dict(name="bumps", size=40, pitch_mm=0.4, noise_mm=0.0035, seed=3, scattered=True),
        dict(name="saddle", size=100, pitch_mm=1.0, noise_mm=0.0, seed=1, scattered=True, n_points=5000),
    ],
)
def test_defaults_are_the_points_of_before(kw):
    kw = dict(kw)
    wp = workpiece(kw.pop("name"), kw.pop("size"))
    old = _old_sample_points(wp, **kw)
    assert np.array_equal(sample_points(wp, **kw), old)
    if kw.pop("scattered"):
        assert np.array_equal(sample_points(wp, pattern="scattered", outline="square", **kw), old)


@pytest.mark.parametrize("outline", OUTLINES)
def test_outline_areas_are_exact(outline):
    part = workpiece_outline("paper", outline)
    assert part.area_xy_mm2 == pytest.approx(EXACT_XY[outline], rel=1e-14)
    poly = part.polygon
    assert poly.is_valid and poly.geom_type == "Polygon"
    assert len(poly.interiors) == {"holes": 2}.get(outline, 0)
    assert poly.area == pytest.approx(EXACT_XY[outline], rel=2e-5)  # circles as 1024-gons
    assert (
        part.contains([0.0, 100.0, 50.0], [0.0, 100.0, 50.0]).tolist()
        == {
            "square": [True, True, True],
            "disc": [False, False, True],
            "L": [True, False, True],
            "holes": [True, True, True],
        }[outline]
    )
    assert workpiece_outline("paper", outline, size_mm=40).area_xy_mm2 == pytest.approx(
        EXACT_XY[outline] * 0.16, rel=1e-14
    )


class _Surface:
    """A duck-typed exact surface: only derivatives(x, y) -> fx, fy."""

    def __init__(self, fx, fy):
        self.fx, self.fy = fx, fy

    def derivatives(self, x, y):
        return {"fx": self.fx(x, y), "fy": self.fy(x, y)}


@pytest.mark.parametrize("outline", OUTLINES)
def test_surface_area_of_a_tilted_plane(outline):
    plane = _Surface(lambda x, y: np.full_like(x, 0.3), lambda x, y: np.full_like(x, -0.4))
    got = exact_surface_area_mm2(plane, workpiece_outline("paper", outline))
    assert got == pytest.approx(EXACT_XY[outline] * np.sqrt(1 + 0.09 + 0.16), rel=1e-12)


def test_surface_area_of_a_sphere_cap_and_a_cylinder():
    R = 80.0  # z = sqrt(R^2 - r^2) about the disc's centre: the cap's area is 2 pi R (R - sqrt(R^2 - a^2))

    def z(x, y):
        return np.sqrt(R * R - (x - 50) ** 2 - (y - 50) ** 2)

    sphere = _Surface(lambda x, y: -(x - 50) / z(x, y), lambda x, y: -(y - 50) / z(x, y))
    cap = 2 * np.pi * R * (R - np.sqrt(R * R - 50.0**2))
    assert exact_surface_area_mm2(sphere, workpiece_outline("paper", "disc")) == pytest.approx(cap, rel=1e-10)
    # z = sqrt(R^2 - (x - 50)^2): over x in [a, b] the arc is R (asin((b-50)/R) - asin((a-50)/R)) per unit y
    cyl = _Surface(lambda x, y: -(x - 50) / np.sqrt(R * R - (x - 50) ** 2), lambda x, y: np.zeros_like(x))
    arc = R * (np.arcsin(50 / R) - np.arcsin(-50 / R))
    square = exact_surface_area_mm2(cyl, workpiece_outline("paper", "square"))
    assert square == pytest.approx(100 * arc, rel=1e-10)
    l_arc = 50 * arc + 50 * R * (np.arcsin(0 / R) - np.arcsin(-50 / R))
    assert exact_surface_area_mm2(cyl, workpiece_outline("paper", "L")) == pytest.approx(l_arc, rel=1e-10)


@pytest.mark.parametrize("outline", OUTLINES)
def test_surface_area_of_the_paper_part_converges(outline):
    wp, part = workpiece("paper"), workpiece_outline("paper", outline)
    a = exact_surface_area_mm2(wp, part)
    b = exact_surface_area_mm2(wp, part, panel_mm=0.5, n_theta=4096)
    assert abs(a - b) <= 1e-10 * a
    assert a > part.area_xy_mm2 * 1.001  # the part is curved: more than its plan area


def _nearest(pts, q):
    return cKDTree(pts[:, :2]).query(q)[0]


def _probe(part, n=4000, seed=5):
    rng = np.random.default_rng(seed)
    q = rng.uniform(0, part.size_mm, (4 * n, 2))
    return q[part.contains(q[:, 0], q[:, 1])][:n]


# the largest distance from a point of the part to the nearest sample, per pattern (defaults, 100 mm):
# inside (over 1 mm from the edge) half a cell's diagonal; near the edge, where the outline cuts the
# pattern, up to about a spacing
COVER_MM = {"grid": 1.0 / np.sqrt(2), "rings": np.hypot(0.25, 0.25) + 0.01, "lines": 0.36, "scattered": 3.0}
EDGE_COVER_MM = {"grid": 1.0, "rings": 0.5, "lines": 0.5, "scattered": 3.0}


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("outline", OUTLINES)
def test_patterns_lie_on_and_cover_the_part(pattern, outline):
    wp, part = workpiece("paper"), workpiece_outline("paper", outline)
    pts = sample_points(wp, pattern=pattern, outline=outline, noise_mm=0.0, seed=2)
    assert part.contains(pts[:, 0], pts[:, 1]).all()
    assert np.array_equal(pts[:, 2], wp.height(pts[:, 0], pts[:, 1]))
    probe = _probe(part)
    gap = _nearest(pts, probe)
    inside = shapely.distance(part.polygon.boundary, shapely.points(probe)) > 1.0
    assert gap[inside].max() <= COVER_MM[pattern] + 1e-9
    assert gap.max() <= EDGE_COVER_MM[pattern] + 1e-9
    # the number of points follows the part's area (pattern density times area)
    density = {"grid": 1.0, "rings": 4.0, "lines": 40.0, "scattered": 1.0201}[pattern]
    assert len(pts) == pytest.approx(density * EXACT_XY[outline], rel=0.03)  # grid: + its edge nodes


def test_rings_are_concentric_at_the_spacing():
    pts = sample_points(workpiece("paper"), pattern="rings", outline="disc", noise_mm=0.0)
    r = np.hypot(pts[:, 0] - 50, pts[:, 1] - 50)
    radii = np.unique(np.round(r, 9))
    assert np.allclose(np.diff(radii), 0.5)
    assert radii[0] == pytest.approx(0.25) and radii[-1] == pytest.approx(49.75)
    outer = pts[np.isclose(r, 49.75)]
    ang = np.sort(np.arctan2(outer[:, 1] - 50, outer[:, 0] - 50))
    assert np.allclose(np.diff(ang) * 49.75, 0.5, rtol=0.01)  # 0.5 mm along the ring
    ring_of = np.round((r - 0.25) / 0.5).astype(int)
    assert (np.diff(ring_of) >= 0).all()  # ring by ring outwards


def test_lines_are_dense_along_and_sparse_across_with_jitter():
    pts = sample_points(workpiece("paper"), pattern="lines", outline="square", noise_mm=0.0, seed=4)
    line = np.repeat(np.arange(200), 2000)
    assert len(pts) == 200 * 2000
    y_line = np.array([pts[line == j, 1].mean() for j in range(200)])
    gaps = np.diff(y_line)
    assert np.mean(gaps) == pytest.approx(0.5, rel=1e-3)
    assert 0.02 < np.std(gaps) < 0.12  # lines off by N(0, 0.05)
    dx = np.diff(pts[line == 7, 0])
    assert np.median(dx) == pytest.approx(0.05, rel=0.05) and np.std(dx) > 0.003  # jitter along too
    still = sample_points(workpiece("paper"), pattern="lines", jitter_mm=0.0, noise_mm=0.0)
    assert np.allclose(np.unique(still[:, 1]), (np.arange(200) + 0.5) * 0.5)


def test_scattered_has_the_requested_count_on_any_outline():
    pts = sample_points(workpiece("bumps"), pattern="scattered", outline="holes", n_points=12_000, seed=9)
    assert len(pts) == 12_000
    part = workpiece_outline("bumps", "holes")
    assert part.contains(pts[:, 0], pts[:, 1]).all()
    again = sample_points(workpiece("bumps"), scattered=True, outline="holes", n_points=12_000, seed=9)
    assert np.array_equal(pts, again)


def test_bad_pattern_options_are_input_errors():
    wp = workpiece("paper")
    with pytest.raises(InputError, match="pattern 'spiral'"):
        sample_points(wp, pattern="spiral")
    with pytest.raises(InputError, match="outline 'oval'"):
        sample_points(wp, outline="oval")
    with pytest.raises(InputError, match="contradict"):
        sample_points(wp, pattern="rings", scattered=True)
    with pytest.raises(InputError, match="--along-mm"):
        sample_points(wp, pattern="lines", along_mm=-1.0)
    with pytest.raises(InputError, match="at most"):
        sample_points(wp, pattern="lines", pitch_mm=0.01, along_mm=0.01)


def test_cli_writes_a_pattern_with_its_truth(tmp_path, capsys):
    cloud, truth = tmp_path / "c.txt", tmp_path / "t.npz"
    rc = main(
        [
            "workpiece",
            "paper",
            "-o",
            str(cloud),
            "--pattern",
            "rings",
            "--outline",
            "disc",
            "--pitch-mm",
            "1",
            "--truth",
            str(truth),
        ]
    )
    assert rc == 0
    lines = cloud.read_text().splitlines()
    assert lines[0] == (
        "# freeseg workpiece paper: size 100 mm, pitch 1 mm, noise 0.0035 mm, seed 0, rings, outline disc"
    )
    xyz = np.loadtxt(cloud, skiprows=2)
    t = np.load(truth)
    assert np.array_equal(xyz[:, 0], t["x"]) and np.array_equal(xyz[:, 1], t["y"])
    want = workpiece("paper").curvature(t["x"], t["y"])
    assert np.allclose(t["K"], want.K) and np.allclose(t["H"], want.H)
    assert (np.hypot(t["x"] - 50, t["y"] - 50) <= 50).all()
    assert main(["workpiece", "paper", "-o", str(cloud), "--pattern", "rings", "--scattered"]) == 2
    assert "contradict" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="2"):
        main(["workpiece", "paper", "-o", str(cloud), "--outline", "oval"])
