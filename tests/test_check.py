"""``freeseg check``: it passes a written OUTDIR and finds each kind of fault planted in a copy."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from freeseg_cad.check import check_outdir
from freeseg_cad.errors import InputError
from freeseg_cad.workpieces import sample_points, workpiece

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def outdir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("check")
    cloud = d / "peaks24.txt"
    np.savetxt(
        cloud,
        sample_points(workpiece("peaks", 24.0), pitch_mm=0.6, noise_mm=0.0035, seed=4),
        fmt="%.6f",
        header="x y z",
        comments="",
    )
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "freeseg_cad.cli",
            "segment",
            str(cloud),
            "-o",
            str(d / "out"),
            "--no-toolpaths",
            "--no-report",
            "--quiet",
            "--workers",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    return d / "out"


def _copy(outdir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(outdir, dst)
    return dst


def test_a_written_outdir_passes(outdir):
    rep = check_outdir(outdir)
    assert rep.ok, rep.lines()
    assert rep.figures["free_edges"] > 0 and rep.figures["free_edges_inside"] == 0
    assert rep.figures["multiple_edges"] == 0 and rep.figures["area_rel_error"] < 1e-6


def test_the_command_line_says_so(outdir):
    r = subprocess.run(
        [sys.executable, "-m", "freeseg_cad.cli", "check", str(outdir), "--no-geometry"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0 and "passes" in r.stdout, r.stdout + r.stderr


def test_a_missing_row_of_points(outdir, tmp_path):
    d = _copy(outdir, tmp_path)
    lines = (d / "points.csv").read_text().splitlines(keepends=True)
    (d / "points.csv").write_text("".join(lines[:-1]))
    rep = check_outdir(d, geometry=False)
    assert not rep.ok and any("rows" in p for p in rep.problems["points"]), rep.lines()


def test_a_changed_attribute(outdir, tmp_path):
    d = _copy(outdir, tmp_path)
    m = json.loads((d / "manifest.json").read_text())
    rid = m["regions"][0]["id"]
    step = d / m["regions"][0]["step"]
    text = step.read_text()
    key = "'spindle_rpm',"
    i = text.index(f"REAL_REPRESENTATION_ITEM({key}")
    j = text.index(")", i)
    step.write_text(text[:i] + f"REAL_REPRESENTATION_ITEM({key}1.5" + text[j:])
    rep = check_outdir(d)
    assert any(p.startswith(f"{rid}: attribute spindle_rpm") for p in rep.problems["regions"]), rep.lines()


def test_a_region_file_swapped_for_another(outdir, tmp_path):
    """Two copies of one face and none of another: a gap, an overlap and wrong areas."""
    d = _copy(outdir, tmp_path)
    m = json.loads((d / "manifest.json").read_text())
    a, b = m["regions"][0], m["regions"][1]
    shutil.copy(d / a["step"], d / b["step"])
    rep = check_outdir(d)
    assert rep.problems["tiling"] and rep.problems["regions"], rep.lines()


def test_a_wrong_surface_area(outdir, tmp_path):
    d = _copy(outdir, tmp_path)
    m = json.loads((d / "manifest.json").read_text())
    m["surface_area_mm2"] *= 1.001
    (d / "manifest.json").write_text(json.dumps(m))
    rep = check_outdir(d)
    assert any("sum to" in p for p in rep.problems["tiling"]), rep.lines()


def test_not_an_outdir(tmp_path):
    with pytest.raises(InputError, match="manifest.json"):
        check_outdir(tmp_path)
    (tmp_path / "manifest.json").write_text('{"format": "something else"}')
    with pytest.raises(InputError, match="not a freeseg manifest"):
        check_outdir(tmp_path)
