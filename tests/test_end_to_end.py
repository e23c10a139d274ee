"""The whole job from the command line, judged by the project's own checker (``freeseg check``; .ci/run also
runs the design card's ../shared/tools/check_outdir.py on a sample and requires both to agree)."""

from __future__ import annotations

import csv
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "models" / "samples"


def _freeseg(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "freeseg_cad.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=900,
    )


def _check(outdir, *extra):
    """``freeseg check OUTDIR [...]``: (exit code, its output)."""
    r = _freeseg("check", outdir, *extra)
    return r.returncode, (r.stdout + r.stderr).strip()


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """A 40 mm `bumps` part at 0.4 mm pitch (101 x 101 points) with tool paths (the 100 mm `paper` run, ~1-2
    minutes of tool paths, is the benchmark's and the README's)."""
    d = tmp_path_factory.mktemp("e2e")
    cloud, truth = d / "bumps40.txt", d / "bumps40_truth.npz"
    r = _freeseg(
        "workpiece", "bumps", "-o", cloud, "--size-mm", 40, "--pitch-mm", 0.4, "--seed", 3, "--truth", truth
    )
    assert r.returncode == 0, r.stderr
    out = d / "out"
    r = _freeseg("segment", cloud, "-o", out)
    assert r.returncode == 0, r.stderr
    return cloud, truth, out


def test_outdir_layout_and_manifest(small_run):
    cloud, _, out = small_run
    for name in ("manifest.json", "points.csv", "assembly.step", "setup_sheet.csv", "report.html"):
        assert (out / name).is_file(), name
    m = json.loads((out / "manifest.json").read_text())
    assert m["format"] == "freeseg-manifest" and m["version"] == 1
    assert m["input"]["points"] == 101 * 101
    assert m["input"]["sha256"] == hashlib.sha256(cloud.read_bytes()).hexdigest()
    assert m["fit"]["rms_deviation_mm"] < 0.006 and m["fit"]["degree"] == [3, 3]
    assert len(m["fit"]["poles"]) == 2
    for reg in m["regions"]:
        assert (out / reg["step"]).is_file()
        assert reg["kind"] in ("convex", "concave", "saddle")
        assert set(reg["cam"]) >= {
            "tool_type",
            "tool_diameter_mm",
            "spindle_rpm",
            "feed_mm_min",
            "stepover_mm",
            "scallop_height_mm",
            "depth_of_cut_mm",
        }
        # every region gets a path: a sliver narrower than the step-over between two passes gets one through
        # its middle (docs/cam.md, "Slivers")
        assert reg["toolpath"]["length_mm"] > 0 and reg["toolpath"]["cutting_mm"] > 0, reg["id"]
    c = m["comparison"]
    assert c["time_reduction"] == pytest.approx(1 - c["segmented"]["time_s"] / c["whole"]["time_s"])
    assert sum(r["area_mm2"] for r in m["regions"]) == pytest.approx(m["surface_area_mm2"], rel=1e-6)


def test_points_csv_rows_are_the_input_in_order(small_run):
    cloud, _, out = small_run
    pts = np.loadtxt(cloud, comments="#", skiprows=2)
    with open(out / "points.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:9] == ["x", "y", "z", "u", "v", "K", "H", "kind", "region"]
    assert len(rows) == len(pts)
    xyz = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
    assert np.abs(xyz - pts).max() < 1e-9


def test_the_project_checker_passes_it(small_run):
    """Tiling, areas, STEP validity, names, colours and attributes read back, points.csv, sheet, cam."""
    _, _, out = small_run
    rc, msg = _check(out)
    assert rc == 0, msg
    for name in ("regions: ok", "tiling: ok", "assembly: ok", "cam: ok"):
        assert name in msg, msg


def test_every_cam_key_of_the_manifest_is_a_step_attribute(small_run):
    """Read with OpenCascade's XCAF reader, each region file and its assembly component carry every scalar
    key of the manifest's ``cam``, numbers as numbers equal to the manifest's, and ``null`` as the text
    ``"None"`` (STEP has no null), the way a CAM system's attribute list reads them."""
    import math

    from freeseg_cad.occ.step import read_step_metadata

    _, _, out = small_run
    m = json.loads((out / "manifest.json").read_text())
    assembly = read_step_metadata(out / "assembly.step").attributes_by_name
    nulls = 0
    for reg in m["regions"]:
        want = {"region_id": reg["id"], "kind": reg["kind"], **reg["cam"]}
        for got in (read_step_metadata(out / reg["step"]).attributes, assembly[reg["id"]]):
            for k, v in want.items():
                if isinstance(v, (list, dict)):
                    continue
                assert k in got, (reg["id"], k)
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    assert isinstance(got[k], (int, float)), (reg["id"], k, got[k])
                    assert math.isclose(got[k], v, rel_tol=1e-12, abs_tol=1e-12), (reg["id"], k)
                else:
                    assert str(got[k]) == str(v), (reg["id"], k, got[k], v)
        nulls += sum(v is None for v in reg["cam"].values())
    assert nulls > 0  # the part has regions with no rest ball: the null case is exercised


def test_classification_of_the_shipped_paper_sample(tmp_path):
    """The 100 mm sample at 1 mm pitch: the issue's accuracy figures, judged by the checker."""
    out = tmp_path / "paper"
    r = _freeseg("segment", SAMPLES / "paper_1mm.txt", "-o", out, "--no-toolpaths", "--no-report", "--quiet")
    assert r.returncode == 0, r.stderr
    rc, msg = _check(out, "--truth", SAMPLES / "paper_1mm_truth.npz")
    assert rc == 0, msg


def test_no_toolpaths_and_refusal_of_a_non_empty_outdir(tmp_path):
    out = tmp_path / "o"
    code = (
        "import sys\nfrom freeseg_cad.cli import main\ntry:\n    main(sys.argv[1:])\n"
        "except SystemExit as e:\n"
        "    assert not e.code, e.code\nprint('cadquery imported:', 'cadquery' in sys.modules)"
    )
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            code,
            "segment",
            str(SAMPLES / "bumps_1mm.txt"),
            "-o",
            str(out),
            "--no-toolpaths",
            "--no-report",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    # nothing from the kernel on stdout (OpenCascade's STEP statistics are silenced), and no cadquery
    # import on the command line's path (~1.5 s)
    assert r.stdout == "cadquery imported: False\n", r.stdout[-2000:]
    m = json.loads((out / "manifest.json").read_text())
    assert m["comparison"] is None and all(reg["toolpath"] is None for reg in m["regions"])
    before = sorted(p.name for p in out.iterdir())
    r = _freeseg("segment", SAMPLES / "bumps_1mm.txt", "-o", out, "--no-toolpaths")
    assert r.returncode == 2 and r.stderr.startswith("freeseg: error:") and "--force" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == before


def test_solid_assembly_names_the_region_faces_of_a_valid_block(small_run, tmp_path):
    """--solid: assembly.step holds the workpiece block whose top faces are the named, coloured regions."""
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer

    from freeseg_cad.occ.step import read_step_metadata

    cloud, _, _ = small_run
    out = tmp_path / "solid"
    r = _freeseg("segment", cloud, "-o", out, "--no-toolpaths", "--no-report", "--solid", "--quiet")
    assert r.returncode == 0, r.stderr
    ids = [reg["id"] for reg in json.loads((out / "manifest.json").read_text())["regions"]]
    meta = read_step_metadata(out / "assembly.step")
    assert set(ids) <= set(meta.names)
    # the block (the regions on top, four walls and the bottom) and each region as its own component
    assert len(meta.faces) == len(ids) + 5 + len(ids)
    reader = STEPControl_Reader()
    reader.ReadFile(str(out / "assembly.step"))
    reader.TransferRoots()
    ex = TopExp_Explorer(reader.OneShape(), TopAbs_SOLID)
    solids = []
    while ex.More():
        solids.append(ex.Current())
        ex.Next()
    assert len(solids) == 1 and BRepCheck_Analyzer(solids[0]).IsValid()
