"""The cold command as a user runs it: ``freeseg segment CLOUD -o OUT`` from a fresh interpreter.

    python benchmarks/bench_cli.py                      # 1e6-point grid of `paper`, no tool paths
    python benchmarks/bench_cli.py --toolpaths          # the same with tool paths (and the simulation)
    python benchmarks/bench_cli.py --workers 1,2 --repeat 2 --points 1e6
    python benchmarks/bench_cli.py --scattered --points 1e5   # a scattered scan

For each ``--workers`` value it prints the wall time of the whole command, the stage times the
manifest records, and the peak memory: the largest single process (``ru_maxrss`` of the descendants)
and the peak of the sum of the resident sets of the process tree (sampled every 50 ms), and the CPU
seconds of the whole tree (the command, the forkserver and its workers; each process' last sample, so
up to 50 ms of each is missed): on 2 cores the wall time cannot fall below half of it. Figures, not
tests (issue 13's targets: <= 6 s without tool paths, <= 25 s with, <= 1.5 GB).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def cloud(n: int, folder: Path, scattered: bool = False) -> Path:
    """A square grid of the `paper` workpiece with about ``n`` points (3.5 µm noise), or ``n``
    scattered points, cached."""
    import math

    import numpy as np

    from freeseg_cad.workpieces import sample_points, workpiece

    m = int(round(math.sqrt(n)))
    path = folder / (f"paper_scattered_{n}.txt" if scattered else f"paper_{m}x{m}.txt")
    if scattered and not path.exists():
        pts = sample_points(workpiece("paper"), scattered=True, n_points=n, noise_mm=0.0035, seed=1)
        np.savetxt(path, pts, fmt="%.6f", header="x y z", comments="")
    if not path.exists():
        pts = sample_points(workpiece("paper"), pitch_mm=100.0 / (m - 1), noise_mm=0.0035, seed=1)
        np.savetxt(path, pts, fmt="%.6f", header="x y z", comments="")
    return path


_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _tree_sample(pid: int, cpu: dict) -> float:
    """Resident set of ``pid`` and all its descendants, MB; their CPU seconds so far go into ``cpu``
    (pid -> user + system seconds, the last value seen of each process)."""
    total = 0.0
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) / 1024.0
            with open(f"/proc/{p}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            cpu[p] = (int(fields[11]) + int(fields[12])) / _TICK
            with open(f"/proc/{p}/task/{p}/children") as f:
                todo += [int(c) for c in f.read().split()]
        except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
            continue
    return total


def run(path: Path, out: Path, workers: str, toolpaths: bool) -> dict:
    args = [
        sys.executable,
        "-m",
        "freeseg_cad.cli",
        "segment",
        str(path),
        "-o",
        str(out),
        "--force",
        "--quiet",
        "--workers",
        workers,
    ]
    if not toolpaths:
        args.append("--no-toolpaths")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    peak = [0.0]
    cpu: dict = {}
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, env=env, stderr=subprocess.PIPE, text=True)

    def sample() -> None:
        while proc.poll() is None:
            peak[0] = max(peak[0], _tree_sample(proc.pid, cpu))
            time.sleep(0.05)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    _, err = proc.communicate()
    wall = time.perf_counter() - t0
    th.join()
    if proc.returncode != 0:
        raise SystemExit(f"freeseg failed ({proc.returncode}): {err}")
    m = json.loads((out / "manifest.json").read_text())
    return {
        "wall_s": wall,
        "cpu_s": sum(cpu.values()),
        "stages_s": m["timings_s"],
        "tree_peak_mb": peak[0],
        "regions": len(m["regions"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=float, default=1e6)
    ap.add_argument("--workers", default="1,auto")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--toolpaths", action="store_true")
    ap.add_argument("--scattered", action="store_true", help="scattered points instead of a grid")
    ap.add_argument("--workdir", default=None, help="where the cloud is cached (default: a temporary folder)")
    a = ap.parse_args()
    work = Path(a.workdir or tempfile.mkdtemp(prefix="bench-cli-"))
    work.mkdir(parents=True, exist_ok=True)
    path = cloud(int(a.points), work, a.scattered)
    print(f"cloud {path.name}; load average {os.getloadavg()[0]:.2f}; tool paths {a.toolpaths}")
    for w in a.workers.split(","):
        for i in range(a.repeat):
            r = run(path, work / f"out_{w}", w, a.toolpaths)
            st = ", ".join(f"{k} {v:.2f}" for k, v in r["stages_s"].items())
            print(
                f"workers {w:>4} run {i + 1}: wall {r['wall_s']:6.2f} s (CPU {r['cpu_s']:5.2f} s), "
                f"{r['regions']} regions, "
                f"tree peak {r['tree_peak_mb'] / 1024:.2f} GB; stages: {st}"
            )
    big = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0 / 1024.0
    print(f"largest single process: {big:.2f} GB; load average now {os.getloadavg()[0]:.2f}")
    if a.workdir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
