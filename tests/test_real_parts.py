"""Parts shaped like real ones, end to end from the command line: a round mirror measured in CMM rings,
a plate with through-holes, an L-shaped plate; the regions tile the measured outline (not its bounding
box), the written OUTDIR passes ``freeseg check``, and the simulated G-code passes ``freeseg verify``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from freeseg_cad.check import check_outdir
from freeseg_cad.workpieces import exact_surface_area_mm2, workpiece, workpiece_outline

SIZE_MM = 40.0  # the paper part at 40 %: the densities are those of a 100 mm part measured at 2.5x
PARTS = [  # outline, measuring pattern, pattern options
    pytest.param(("disc", ["--pattern", "rings", "--pitch-mm", "0.2", "--along-mm", "0.2"]), id="rings"),
    pytest.param(("holes", ["--pattern", "grid", "--pitch-mm", "0.25"]), id="holes"),
    pytest.param(("L", ["--pattern", "scattered", "--points", "15000"]), id="L"),
]


def _freeseg(*args: str) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("freeseg")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=900)


def _feed_moves(text: str) -> np.ndarray:
    """(n, 3) end points of the G1 moves of a modal RS-274 program (comments and other words skipped)."""
    mode, pos, out = None, {"X": np.nan, "Y": np.nan, "Z": np.nan}, []
    for line in text.splitlines():
        words = line.split("(")[0].split()
        moved = False
        for w in words:
            if w in ("G0", "G00", "G1", "G01"):
                mode = int(w[1:])
            elif w[0] in "XYZ":
                pos[w[0]] = float(w[1:])
                moved = True
        if moved and mode == 1:
            out.append((pos["X"], pos["Y"], pos["Z"]))
    return np.asarray(out, float)


@pytest.fixture(scope="module", params=PARTS)
def written(request, tmp_path_factory):
    """(outline name, OUTDIR, manifest) of ``freeseg segment`` on a cloud of that part."""
    outline, pattern = request.param
    folder = tmp_path_factory.mktemp(outline)
    cloud, truth = folder / "cloud.txt", folder / "truth.npz"
    p = _freeseg(
        "workpiece", "paper", "-o", str(cloud), "--size-mm", str(SIZE_MM), "--outline", outline,
        *pattern, "--truth", str(truth),
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    out = folder / "out"
    p = _freeseg("segment", str(cloud), "-o", str(out), "--quiet", "--no-report")
    assert p.returncode == 0, p.stderr
    return outline, out, json.loads((out / "manifest.json").read_text()), truth


def test_the_regions_tile_the_measured_outline(written):
    outline, out, man, _ = written
    exact = workpiece_outline("paper", outline, size_mm=SIZE_MM)
    want = exact_surface_area_mm2(workpiece("paper", SIZE_MM), exact)
    assert man["surface_area_mm2"] == pytest.approx(want, rel=0.01)  # not the square's
    assert sum(r["area_mm2"] for r in man["regions"]) == pytest.approx(man["surface_area_mm2"], rel=1e-9)
    found = shapely.Polygon(man["outline"]["outer"], man["outline"]["holes"])
    assert len(man["outline"]["holes"]) == len(exact.holes)
    assert found.area == pytest.approx(man["outline"]["area_xy_mm2"], rel=1e-9)
    xy = sum(r["area_xy_mm2"] for r in man["regions"])
    assert xy == pytest.approx(found.area, rel=1e-6)


def test_the_outdir_passes_its_own_check(written):
    _, out, _, truth = written
    report = check_outdir(out, truth=truth)
    assert report.ok, report.lines()
    assert report.figures["free_edges_inside"] == 0 and report.figures["multiple_edges"] == 0


def test_the_programs_stay_inside_and_pass_the_simulation(written):
    outline, out, man, _ = written
    ver = man["verification"]
    assert ver["rapids_into_stock"] == 0 and ver["max_gouge_mm"] <= 0.002
    # the plate with holes failed here (0.1 mm kept along a hole's rim on a slope, its contact
    # contours held on the rim): tests/test_cam_coverage.py has the rim case on its own
    assert ver["passed"], ver["failures"]
    found = shapely.Polygon(man["outline"]["outer"], man["outline"]["holes"])
    radius = {r["id"]: 0.5 * r["cam"]["tool_diameter_mm"] for r in man["regions"]}
    for rid, name in man["machining"]["programs"].items():
        xy = _feed_moves((out / "toolpaths" / name).read_text())[:, :2]
        assert len(xy) > 10
        # the centre reaches the outline, and past it only where the ball touches the part's edge
        # on a slope (contact contours): never farther out than the ball's radius
        near = shapely.contains_xy(found.buffer(radius[rid] + 1e-3), xy[:, 0], xy[:, 1])
        assert near.all(), (rid, xy[~near][:3])
    p = _freeseg("verify", str(out))  # the simulation again, from the files alone: the same verdict
    assert p.returncode == (0 if ver["passed"] else 1), p.stdout + p.stderr
    assert ("PASS" if ver["passed"] else "FAIL") in p.stdout + p.stderr
