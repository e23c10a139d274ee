"""Read + fit + curvature of scattered clouds (1e4, 1e5, 1e6 points) beside the 1e6 grid, peak memory,
and the kinds against the exact ones; optionally the cold CLI (`freeseg segment --no-toolpaths`).

    python benchmarks/bench_fit.py                      # scattered 1e4, 1e5, 1e6 and the 1e6 grid
    python benchmarks/bench_fit.py --sizes s1e5,g1e6    # s: scattered, g: grid, d: scattered over a
                                                        # round part (disc outline, 100 mm)
    python benchmarks/bench_fit.py --sizes s1e5 --cli   # and `freeseg segment CLOUD --no-toolpaths`
                                                        # (--cli-outline box: the bounding box)
    python benchmarks/bench_fit.py --repeat 2           # each size twice (the host's load varies)

Each size runs in its own process (its peak memory, ru_maxrss, is its own), on the `paper` workpiece with
3.5 µm noise, written as a text cloud by another process and read back as `freeseg segment` reads it
(a process that has made the cloud itself fits 0.5-1 s slower at 1e5: its heap and caches are not
those of a command that reads a file). Wall seconds and, in
brackets, this process' CPU seconds (less sensitive to other tenants of the host, but not to cache
contention); the load average before and after each run. Figures, not tests.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

STAGES = ("read", "fit", "curvature")
TARGETS_S = {
    ("scattered", 100_000): 2.0,
    ("scattered", 1_000_000): 10.0,
    ("disc", 100_000): 2.0,
    ("disc", 1_000_000): 10.0,
}


def _cloud(kind: str, n: int, path: str) -> int:
    import numpy as np
    import pyarrow as pa
    import pyarrow.csv as pacsv

    from freeseg_cad.workpieces import sample_points, workpiece

    wp = workpiece("paper")
    if kind == "grid":
        m = int(round(np.sqrt(n)))
        pts = sample_points(wp, pitch_mm=100.0 / (m - 1), noise_mm=0.0035, seed=1)
    elif kind == "disc":
        pts = sample_points(wp, pattern="scattered", outline="disc", n_points=n, noise_mm=0.0035, seed=1)
    else:
        pts = sample_points(wp, scattered=True, n_points=n, noise_mm=0.0035, seed=1)
    with open(path, "w") as f:
        f.write("x y z\n")
    with open(path, "ab") as f:
        pacsv.write_csv(
            pa.table({"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}),
            f,
            pacsv.WriteOptions(delimiter=" ", include_header=False),
        )
    return len(pts)


def _kinds_far(res) -> tuple[float, float]:
    """Kind agreement beyond 2 mm of a change of exact kind, and H relative RMS error."""
    import numpy as np
    from scipy.spatial import cKDTree

    from freeseg_cad.workpieces import workpiece

    pts = res.cloud.points
    t = workpiece("paper").curvature(pts[:, 0], pts[:, 1])
    cls = np.where(t.K < 0, 2, np.where(t.H > 0, 1, 0))
    sub = np.arange(0, len(pts), max(1, len(pts) // 200_000))
    xy, c = pts[sub, :2], cls[sub]
    away = np.full(len(sub), np.inf)
    for k in range(3):
        if (c != k).any() and (c == k).any():
            away[c == k] = cKDTree(xy[c != k]).query(xy[c == k])[0]
    near_planar = np.maximum(np.abs(t.k1[sub]), np.abs(t.k2[sub])) < 2e-3
    got = res.kinds[sub]
    ok = (got == c) | (near_planar & (got == 0))
    h = np.sqrt(np.mean((res.curvature.H - t.H) ** 2)) / np.sqrt(np.mean(t.H**2))
    return float(ok[away > 2].mean()), float(h)


def one(kind: str, n: int, workdir: str) -> dict:
    import resource

    path = os.path.join(workdir, f"{kind}_{n}.txt")
    if not os.path.exists(path):  # made by another process: the one timed only imports, as the CLI
        cmd = [sys.executable, __file__, "--make", f"{kind}:{n}", "--workdir", workdir]
        subprocess.run(cmd, check=True)
    import scipy.interpolate  # noqa: F401  (imports are not the stages' cost; the cold CLI pays them)
    import scipy.linalg  # noqa: F401
    import scipy.ndimage  # noqa: F401
    import scipy.sparse.linalg  # noqa: F401
    import scipy.spatial  # noqa: F401
    import threadpoolctl  # noqa: F401

    import freeseg_cad as fs
    import freeseg_cad.fit_scattered  # noqa: F401

    load0 = os.getloadavg()[0]
    c0, w0 = time.process_time(), time.perf_counter()
    res = fs.analyse(path)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    far, h_rel = _kinds_far(res)
    return {
        "kind": kind,
        "n": res.cloud.n,
        "timings_s": dict(res.timings_s),
        "wall_s": wall,
        "cpu_s": cpu,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "layout": res.fit.layout,
        "poles": list(res.fit.surface.n_poles),
        "smoothing": list(res.fit.smoothing),
        "cg_iterations": res.fit.extra.get("cg_iterations"),
        "kinds_far": far,
        "h_rel": h_rel,
        "load": [load0, os.getloadavg()[0]],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="s1e4,s1e5,s1e6,g1e6")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--cli", action="store_true", help="also time `freeseg segment CLOUD --no-toolpaths`")
    ap.add_argument("--cli-outline", default="data", choices=("data", "box"), help="the CLI's --outline")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--make", help=argparse.SUPPRESS)
    ap.add_argument("--workdir", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.make:
        kind, n = a.make.split(":")
        _cloud(kind, int(float(n)), os.path.join(a.workdir, f"{kind}_{int(float(n))}.txt"))
        return
    if a.one:
        kind, n = a.one.split(":")
        print(json.dumps(one(kind, int(float(n)), a.workdir)))
        return
    rows = []
    with tempfile.TemporaryDirectory() as wd:
        for spec in a.sizes.split(","):
            kind = {"s": "scattered", "g": "grid", "d": "disc"}[spec[0]]
            n = int(float(spec[1:]))
            for _ in range(a.repeat):
                cmd = [sys.executable, __file__, "--one", f"{kind}:{n}", "--workdir", wd]
                out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()
                row = json.loads(out.splitlines()[-1])
                if a.cli:
                    cloud = os.path.join(wd, f"{kind}_{n}.txt")
                    cli = [
                        sys.executable,
                        "-m",
                        "freeseg_cad.cli",
                        "segment",
                        cloud,
                        "-o",
                        os.path.join(wd, f"cli_{kind}_{n}_{len(rows)}"),
                        "--quiet",
                        "--no-toolpaths",
                        "--outline",
                        a.cli_outline,
                    ]
                    t0 = time.perf_counter()
                    subprocess.run(cli, check=True)
                    row["cli_s"] = time.perf_counter() - t0
                rows.append(row)
                print(_line(row), flush=True)
    print(
        "seconds wall (CPU of the process); total = read + fit + curvature, imports done before;"
        " kinds: agreement beyond 2 mm of a kind change; H: relative RMS error of the mean curvature"
    )


def _line(r: dict) -> str:
    t = r["timings_s"]
    total = sum(t[s] for s in STAGES)
    target = TARGETS_S.get((r["kind"], r["n"]))
    verdict = "" if target is None else f"  target {target:.0f} s: {'met' if total <= target else 'MISSED'}"
    cli = f"  CLI {r['cli_s']:.2f}" if "cli_s" in r else ""
    return (
        f"{r['kind']:>9} {r['n']:>8}  "
        + "  ".join(f"{s} {t[s]:.2f}" for s in STAGES)
        + f"  total {total:.2f} ({r['cpu_s']:.2f} CPU)  peak {r['peak_rss_mb']:.0f} MB"
        f"  poles {r['poles'][0]}x{r['poles'][1]}  CG its {r['cg_iterations']}"
        f"  kinds {r['kinds_far']:.2%}  H {r['h_rel']:.3f}  load {r['load'][0]:.1f}-{r['load'][1]:.1f}"
        + cli
        + verdict
    )


if __name__ == "__main__":
    main()
