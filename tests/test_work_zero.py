"""``--work-zero``: the G-code, the region STEP files and the DXF boundaries at program zero, stated
in the manifest; ``freeseg check`` and ``freeseg verify`` read the folder back through it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from freeseg_cad.check import check_outdir
from freeseg_cad.dxf import read_region_dxf
from freeseg_cad.workpieces import sample_points, workpiece


def _freeseg(*args: str) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("freeseg")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """The same cloud segmented with program zero at the cloud's origin and at the part's top centre."""
    folder = tmp_path_factory.mktemp("zero")
    cloud = folder / "peaks20.txt"
    pts = sample_points(workpiece("peaks", 20.0), pitch_mm=1.0, noise_mm=0.0035, seed=0)
    np.savetxt(cloud, pts, fmt="%.6f", header="x y z", comments="")
    out = {}
    for zero in ("cloud", "top-centre"):
        o = folder / zero
        p = _freeseg(
            "segment", str(cloud), "-o", str(o), "--work-zero", zero, "--work-offset", "G55", "--quiet"
        )
        assert p.returncode == 0, p.stderr
        out[zero] = (o, json.loads((o / "manifest.json").read_text()))
    return out


def test_program_zero_is_stated_and_the_programs_are_moved(two_runs):
    (a, ma), (b, mb) = two_runs["cloud"], two_runs["top-centre"]
    zero = np.array(mb["machining"]["program_zero_mm"])
    assert ma["machining"]["program_zero_mm"] == [0.0, 0.0, 0.0]
    assert zero[:2] == pytest.approx([10.0, 10.0], abs=0.6)  # the outline's extent's centre
    assert zero[2] == pytest.approx(mb["machining"]["top_z_mm"], abs=1e-4)
    assert mb["machining"]["work_offset"] == "G55"
    ga, gb = (o / "toolpaths" / "R01.nc" for o in (a, b))
    assert "\nG55\n" in gb.read_text() and "program zero [top-centre]" in gb.read_text()

    def first_cut(path):
        for line in path.read_text().splitlines():
            if line.startswith("G1 "):
                return np.array([float(w[1:]) for w in line.split()[1:4]])

    np.testing.assert_allclose(first_cut(gb), first_cut(ga) - zero, atol=2e-4)


def test_dxf_and_step_are_at_program_zero_and_read_back(two_runs):
    (a, ma), (b, mb) = two_runs["cloud"], two_runs["top-centre"]
    zero = np.array(mb["machining"]["program_zero_mm"])
    for ra, rb in zip(ma["regions"], mb["regions"], strict=True):
        da, db = read_region_dxf(a / ra["boundary_dxf"]), read_region_dxf(b / rb["boundary_dxf"])
        pa, pb = shapely.Polygon(da.outer, list(da.holes)), shapely.Polygon(db.outer, list(db.holes))
        assert pb.area == pytest.approx(pa.area, rel=1e-9)
        c = np.array(pb.centroid.coords[0]) + zero[:2]
        np.testing.assert_allclose(c, pa.centroid.coords[0], atol=1e-6)
    for out in (a, b):  # tiling against the outline (in the cloud's frame), attributes, DXF areas
        report = check_outdir(out)
        assert report.ok, report.lines()
    p = _freeseg("verify", str(b))  # the simulation places the programs through program zero
    assert p.returncode == 0, p.stdout + p.stderr
    assert mb["verification"]["passed"] == ma["verification"]["passed"]
    assert mb["verification"]["max_gouge_mm"] == pytest.approx(ma["verification"]["max_gouge_mm"], abs=1e-4)
