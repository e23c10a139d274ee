"""An interrupted ``freeseg segment`` (Ctrl-C = SIGINT, or SIGTERM) exits non-zero and leaves no
OUTDIR and no temporary debris; with ``--force`` the previous OUTDIR survives intact.

The signal is sent on an observed event, not after a guessed delay: "early" once the process has
reported reading the cloud (it is fitting / segmenting), "during export" once the temporary
folder beside OUTDIR exists (the moment an interruption could leave debris behind).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from freeseg_cad.workpieces import sample_points, workpiece

REPO = Path(__file__).resolve().parents[1]
#: Seconds a run may take to reach an event on a loaded 2-core machine (a guard, not a measurement).
PATIENCE_S = 300.0


@pytest.fixture(scope="module")
def cloud(tmp_path_factory) -> Path:
    """20 x 20 mm of the peaks workpiece at 1 mm pitch: a few seconds of work after the imports."""
    path = tmp_path_factory.mktemp("cloud") / "peaks20.txt"
    p = sample_points(workpiece("peaks", 20.0), pitch_mm=1.0, noise_mm=0.0035, seed=0)
    np.savetxt(path, p, fmt="%.6f", header="x y z", comments="")
    return path


def start(args: list, cwd: Path) -> tuple[subprocess.Popen, Path]:
    err = cwd / "stderr.txt"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with open(err, "w") as f:
        proc = subprocess.Popen(
            [sys.executable, "-m", "freeseg_cad.cli", *map(str, args)],
            cwd=cwd,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=f,
        )
    return proc, err


def wait_for(proc: subprocess.Popen, err: Path, event) -> None:
    t0 = time.monotonic()
    while not event():
        if proc.poll() is not None:
            pytest.fail(f"the run ended (exit {proc.returncode}) before the event: {err.read_text()}")
        if time.monotonic() - t0 > PATIENCE_S:
            pytest.fail(f"no event within {PATIENCE_S} s: {err.read_text()}")
        time.sleep(0.01)


def debris(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".freeseg-" in p.name)


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def interrupt(args: list, work: Path, sig: int, phase: str) -> tuple[int, str]:
    proc, err = start(args, work)
    try:
        if phase == "early":
            wait_for(proc, err, lambda: "read " in err.read_text())
        else:
            wait_for(proc, err, lambda: any(".out.freeseg-tmp-" in n for n in os.listdir(work)))
        proc.send_signal(sig)
        code = proc.wait(timeout=PATIENCE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return code, err.read_text()


@pytest.mark.parametrize("phase", ["early", "export"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_leaves_nothing(tmp_path, cloud, sig, phase):
    code, err = interrupt(["segment", cloud, "-o", "out", "--no-toolpaths"], tmp_path, sig, phase)
    # SIGTERM is handled like Ctrl-C for the whole command: the CLI says so in one line, no traceback,
    # exit 130. Under ``python -m freeseg_cad.cli`` the process once sometimes died by SIGINT instead
    # (-2; 8 of 25 early interrupts, cause not found), a correct Ctrl-C status too. Since the handler
    # stays out of the import system's code (freeseg_cad.interrupts; 35 of 40 early signals land there)
    # 110 interrupted runs all exited 130.
    assert code in (130, -signal.SIGINT), err
    assert "freeseg: interrupted" in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()
    assert debris(tmp_path) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_force_keeps_old_outdir(tmp_path, cloud, sig):
    old = tmp_path / "out"
    (old / "regions").mkdir(parents=True)
    (old / "manifest.json").write_text('{"format": "freeseg-manifest", "old": true}\n')
    (old / "regions" / "R01.step").write_bytes(b"ISO-10303-21;\nEND-ISO-10303-21;\n")
    before = snapshot(old)
    code, err = interrupt(
        ["segment", cloud, "-o", "out", "--no-toolpaths", "--force"], tmp_path, sig, "export"
    )
    assert code in (130, -signal.SIGINT), err  # see test_interrupt_leaves_nothing
    assert "freeseg: interrupted" in err and "Traceback" not in err, err
    assert snapshot(old) == before
    assert debris(tmp_path) == []
