"""Bad input end to end through ``freeseg segment``: exit code 2, exactly one stderr line beginning
``freeseg: error:`` that names the file (and line), no traceback, no OUTDIR and no debris.

Most cases run in-process through ``freeseg_cad.cli.main`` (one interpreter, a few ms each); a
few run as real subprocesses (``python -m freeseg_cad.cli``) for the true exit status and stderr.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from freeseg_cad.cli import main
from freeseg_cad.workpieces import sample_points, workpiece

REPO = Path(__file__).resolve().parents[1]
PRE = "# CMM export\n\n# x y z mm\n"  # 3 lines before the data


def rows(p: np.ndarray) -> list[str]:
    return [" ".join(repr(float(v)) for v in r) for r in p]


@pytest.fixture(scope="module")
def good_pts() -> np.ndarray:
    """A small valid cloud: 12 x 12 mm of the saddle workpiece at 1 mm pitch (169 points)."""
    return sample_points(workpiece("saddle", 12.0), pitch_mm=1.0, noise_mm=0.0035, seed=0)


def cloud_cases(p: np.ndarray) -> dict:
    """name -> (file name, bytes, substrings the error line must hold besides the file name)."""
    r = rows(p)
    n = len(r)

    def with_row(k: int, row: str) -> str:
        rr = list(r)
        rr[k] = row
        return PRE + "\n".join(rr) + "\n"

    g = np.linspace(0.0, 30.0, 40)
    line = np.column_stack([g, 0.5 * g + 2.0, 0.01 * g])
    npy = io.BytesIO()
    np.save(npy, p[:, :2])
    return {
        "empty": ("empty.txt", b"", ["holds no data lines"]),
        "header_only": ("header.txt", (PRE + "x y z\n").encode(), ["line 4:", "header but no data"]),
        "word": ("word.txt", with_row(20, "1.0 abc 2.0").encode(), ["line 24:", "'abc' is not a number"]),
        "two_columns": (
            "two.csv",
            (PRE + "\n".join(",".join(x.split()[:2]) for x in r)).encode(),
            ["line 4:", "2 column(s)"],
        ),
        "ragged": (
            "ragged.txt",
            with_row(30, "1.0 2.0").encode(),
            ["line 34:", "2 columns where the lines before"],
        ),
        "nan": ("nan.txt", with_row(40, "1.0 2.0 nan").encode(), ["line 44:", "NaN"]),
        "inf": ("inf.txt", with_row(41, "1.0 2.0 -inf").encode(), ["line 45:", "inf"]),
        "ten_points": ("ten.txt", (PRE + "\n".join(r[:10])).encode(), ["only 10 points"]),
        "one_repeated_point": ("same.xyz", (PRE + "5 5 1\n" * 50).encode(), ["share one (x, y)"]),
        "collinear": ("line.txt", (PRE + "\n".join(rows(line))).encode(), ["lie on a line"]),
        "two_layers": (
            "layers.txt",
            (PRE + "\n".join(r + rows(p[7:8] + [0, 0, 3.0]))).encode(),
            ["line 11 and line", f"line {3 + n + 1}", "not a height field"],
        ),
        "absurd_magnitude": ("huge.txt", with_row(5, "1e12 2.0 3.0").encode(), ["line 9:", "absurd"]),
        "binary_garbage": (
            "garbage.txt",
            bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8)),
            ["looks binary"],
        ),
        "garbage_ply": (
            "scan.ply",
            b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float\nend_header\n",
            ["line 4:", "malformed property"],
        ),
        "two_column_npy": ("cloud.npy", npy.getvalue(), [".npy holds shape (169, 2)"]),
    }


CASES = sorted(cloud_cases(np.zeros((169, 3))))


def run_inprocess(args: list[str], capsys) -> tuple[int, str]:
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:  # argparse usage errors
        code = exc.code
    return code, capsys.readouterr().err


def run_subprocess(args: list[str], cwd: Path) -> tuple[int, str]:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [sys.executable, "-m", "freeseg_cad.cli", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    return proc.returncode, proc.stderr


def debris(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".freeseg-" in p.name)


def assert_refused(code: int, err: str, outdir: Path, *needles: str) -> str:
    assert code == 2, err
    assert "Traceback" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("freeseg: error: "), err
    for s in needles:
        assert s in lines[0], (s, lines[0])
    assert not outdir.exists(), "OUTDIR was created"
    parent = outdir.parent
    while not parent.exists():
        parent = parent.parent
    assert debris(parent) == []
    return lines[0]


# -- bad clouds ----------------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_bad_cloud_inprocess(tmp_path, good_pts, capsys, case):
    fname, data, needles = cloud_cases(good_pts)[case]
    cloud = tmp_path / fname
    cloud.write_bytes(data)
    out = tmp_path / "out"
    code, err = run_inprocess(["segment", cloud, "-o", out, "--no-toolpaths"], capsys)
    assert_refused(code, err, out, f"{cloud}: ", *needles)


def test_directory_as_cloud(tmp_path, capsys):
    folder = tmp_path / "scans"
    folder.mkdir()
    out = tmp_path / "out"
    code, err = run_inprocess(["segment", folder, "-o", out], capsys)
    assert_refused(code, err, out, f"{folder}: is a directory")


def test_missing_cloud(tmp_path, capsys):
    out = tmp_path / "out"
    code, err = run_inprocess(["segment", tmp_path / "nope.txt", "-o", out], capsys)
    assert_refused(code, err, out, f"{tmp_path / 'nope.txt'}: no such file")


@pytest.mark.parametrize("case", ["word", "binary_garbage", "two_layers"])
def test_bad_cloud_subprocess(tmp_path, good_pts, case):
    """The real process: exit status 2 and one stderr line (no progress line before it)."""
    fname, data, needles = cloud_cases(good_pts)[case]
    (tmp_path / fname).write_bytes(data)
    code, err = run_subprocess(["segment", fname, "-o", "out"], tmp_path)
    assert_refused(code, err, tmp_path / "out", f"{fname}: ", *needles)


def test_missing_cloud_subprocess(tmp_path):
    code, err = run_subprocess(["segment", "missing.txt", "-o", "out"], tmp_path)
    assert_refused(code, err, tmp_path / "out", "missing.txt: no such file")


# -- OUTDIR --------------------------------------------------------------------------------------
@pytest.fixture
def good_cloud(tmp_path, good_pts) -> Path:
    path = tmp_path / "good.txt"
    path.write_text("x y z\n" + "\n".join(rows(good_pts)) + "\n")
    return path


def test_outdir_under_a_regular_file(tmp_path, good_cloud, capsys):
    """An unwritable OUTDIR that stops root too: its parent is a regular file."""
    blocker = tmp_path / "blocker.txt"
    blocker.write_text("not a folder\n")
    out = blocker / "out"
    code, err = run_inprocess(["segment", good_cloud, "-o", out, "--no-toolpaths"], capsys)
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith("freeseg: error: "), err
    assert str(out) in err and "Traceback" not in err
    assert blocker.read_text() == "not a folder\n"
    assert debris(tmp_path) == []


def test_outdir_in_proc(tmp_path, good_cloud):
    """/proc accepts no new folders, not even from root: refused up front with exit code 2."""
    out = Path("/proc") / f"freeseg-test-{os.getpid()}"
    code, err = run_subprocess(["segment", good_cloud, "-o", out, "--no-toolpaths", "--quiet"], tmp_path)
    assert_refused(code, err, out, str(out))


def test_outdir_is_a_file(tmp_path, good_cloud, capsys):
    out = tmp_path / "out.txt"
    out.write_text("keep me\n")
    code, err = run_inprocess(["segment", good_cloud, "-o", out], capsys)
    assert (
        code == 2
        and err.count("\n") == 1
        and err.startswith(f"freeseg: error: {out}: exists and is not a folder")
    )
    assert out.read_text() == "keep me\n"
    assert debris(tmp_path) == []


def test_parent_missing(tmp_path, good_cloud, capsys):
    """Missing parents are made like `mkdir -p`, but only once the run has succeeded."""
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n")
    out = tmp_path / "no" / "such" / "out"
    code, err = run_inprocess(["segment", bad, "-o", out], capsys)
    assert code == 2 and not (tmp_path / "no").exists()
    assert debris(tmp_path) == []
    code, err = run_inprocess(["segment", good_cloud, "-o", out, "--no-toolpaths", "--no-report"], capsys)
    assert code == 0, err
    assert (out / "manifest.json").is_file()
    assert debris(tmp_path) == [] and debris(tmp_path / "no" / "such") == []


def test_non_empty_outdir_without_force(tmp_path, good_cloud, capsys):
    out = tmp_path / "out"
    (out / "regions").mkdir(parents=True)
    (out / "manifest.json").write_text('{"old": true}\n')
    (out / "regions" / "R01.step").write_text("ISO-10303-21;\n")
    before = sorted((p.relative_to(out), p.stat().st_mtime_ns) for p in out.rglob("*"))
    code, err = run_inprocess(["segment", good_cloud, "-o", out], capsys)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith(f"freeseg: error: {out}: is not empty") and "--force" in err
    assert sorted((p.relative_to(out), p.stat().st_mtime_ns) for p in out.rglob("*")) == before
    assert (out / "manifest.json").read_text() == '{"old": true}\n'
    assert debris(tmp_path) == []


# -- option values -------------------------------------------------------------------------------
def option_cases(tmp: Path) -> dict:
    bad_syntax = tmp / "syntax.toml"
    bad_syntax.write_text('name = "shop"\n\n[[tool]\nid = "BM2"\n')
    bad_value = tmp / "value.toml"
    bad_value.write_text(
        'name = "shop"\n[[tool]]\nid = "BM2"\ndiameter_mm = -2.0\nflutes = 2\n'
        "cutting_speed_m_min = 250.0\nfeed_per_tooth_mm = 0.016\n"
    )
    unknown_key = tmp / "typo.toml"
    unknown_key.write_text(
        'name = "shop"\n[[tool]]\nid = "BM2"\ndiameter_mm = 2.0\nflutes = 2\n'
        "cutting_speed_m_min = 250.0\nfeed_per_tooth = 0.016\n"
    )
    bad_machine = tmp / "machine.toml"
    bad_machine.write_text("max_spindle_rpm = 'fast'\n")
    return {
        "clusters_word": (["--clusters", "abc"], ["--clusters", "abc"]),
        "clusters_zero": (["--clusters", "0"], ["--clusters", "0"]),
        "scallop_negative": (["--scallop-mm", "-1"], ["--scallop-mm", "-1"]),
        "scallop_word": (["--scallop-mm", "abc"], ["--scallop-mm", "abc"]),
        "scallop_nan": (["--scallop-mm", "nan"], ["--scallop-mm"]),
        "scallop_huge": (["--scallop-mm", "1e9"], ["--scallop-mm"]),
        "smoothing_negative": (["--smoothing", "-1"], ["--smoothing"]),
        "boundary_choice": (["--boundary", "round"], ["--boundary", "round"]),
        "seed_word": (["--seed", "x"], ["--seed", "x"]),
        "tools_missing": (["--tools", tmp / "missing.toml"], [f"{tmp / 'missing.toml'}: ", "not found"]),
        "tools_syntax": (["--tools", bad_syntax], [f"{bad_syntax}: ", "line 3"]),
        "tools_value": (["--tools", bad_value], [f"{bad_value}: ", "line 4", "diameter_mm"]),
        "tools_unknown_key": (["--tools", unknown_key], [f"{unknown_key}: ", "line 7", "feed_per_tooth"]),
        "tools_directory": (["--tools", tmp], [str(tmp)]),
        "machine_missing": (["--machine", tmp / "nope.toml"], [f"{tmp / 'nope.toml'}: ", "not found"]),
        "machine_value": (["--machine", bad_machine], [f"{bad_machine}: ", "line 1", "max_spindle_rpm"]),
    }


OPTION_CASES = [
    "boundary_choice",
    "clusters_word",
    "clusters_zero",
    "machine_missing",
    "machine_value",
    "scallop_huge",
    "scallop_nan",
    "scallop_negative",
    "scallop_word",
    "seed_word",
    "smoothing_negative",
    "tools_directory",
    "tools_missing",
    "tools_syntax",
    "tools_unknown_key",
    "tools_value",
]


@pytest.mark.parametrize("case", OPTION_CASES)
def test_bad_option(tmp_path, good_cloud, capsys, case):
    opts, needles = option_cases(tmp_path)[case]
    out = tmp_path / "out"
    code, err = run_inprocess(["segment", good_cloud, "-o", out, "--no-toolpaths", *opts], capsys)
    assert_refused(code, err, out, *needles)


@pytest.mark.parametrize("case", ["scallop_negative", "tools_syntax"])
def test_bad_option_subprocess(tmp_path, good_cloud, case):
    opts, needles = option_cases(tmp_path)[case]
    code, err = run_subprocess(["segment", good_cloud, "-o", "out", *opts], tmp_path)
    assert_refused(code, err, tmp_path / "out", *needles)


# -- usage errors --------------------------------------------------------------------------------
USAGE = {
    "no_output": (["segment", "c.txt"], ["-o/--output"]),
    "no_arguments": (["segment"], ["cloud", "-o/--output"]),
    "no_command": ([], ["command"]),
    "unknown_command": (["frobnicate"], ["frobnicate"]),
    "unknown_option": (["segment", "c.txt", "-o", "out", "--frobnicate"], ["--frobnicate"]),
    "option_without_value": (["segment", "c.txt", "-o"], ["-o/--output"]),
}


@pytest.mark.parametrize("case", sorted(USAGE))
def test_usage_errors(tmp_path, capsys, case):
    args, needles = USAGE[case]
    code, err = run_inprocess(args, capsys)
    line = assert_refused(code, err, tmp_path / "out", *needles)
    assert "--help" in line


def test_usage_error_subprocess(tmp_path):
    code, err = run_subprocess(["segment", "c.txt", "-o", "out", "--frobnicate"], tmp_path)
    assert_refused(code, err, tmp_path / "out", "--frobnicate")
