"""Stage-by-stage timings of the pipeline at 1e4, 1e5 and 1e6 points, peak memory, growth exponents,
and the curvature stage against a local-quadric estimate on the same cloud.

    python benchmarks/bench_pipeline.py                 # all sizes, no tool paths (the 10 s target)
    python benchmarks/bench_pipeline.py --toolpaths     # with tool paths (the 60 s target)
    python benchmarks/bench_pipeline.py --sizes 1e4,1e5

Each size runs in its own process, so its peak memory (ru_maxrss) is its own. Figures, not tests.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

STAGES = ("read", "fit", "curvature", "segment", "cam", "export")


def one_size(n: int, toolpaths: bool, workdir: str) -> dict:
    import resource

    import numpy as np

    from freeseg_cad.workpieces import sample_points, workpiece

    m = int(round(math.sqrt(n)))
    pitch = 100.0 / (m - 1)
    pts = sample_points(workpiece("paper"), pitch_mm=pitch, noise_mm=0.0035, seed=1)
    path = os.path.join(workdir, f"paper_{len(pts)}.txt")
    with open(path, "w") as f:
        f.write("x y z\n")
    import pyarrow as pa
    import pyarrow.csv as pacsv

    with open(path, "ab") as f:
        pacsv.write_csv(
            pa.table({"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}),
            f,
            pacsv.WriteOptions(delimiter=" ", include_header=False),
        )
    import cadquery  # noqa: F401

    import freeseg_cad as fs
    import freeseg_cad.cam  # noqa: F401  (imports are not the stages' cost)
    import freeseg_cad.regions  # noqa: F401

    t0 = time.perf_counter()
    res = fs.segment(path, toolpaths=toolpaths)
    t_total = time.perf_counter() - t0
    t_exp = time.perf_counter()
    res.export(os.path.join(workdir, f"out_{len(pts)}"), report=False)
    timings = dict(res.timings_s)
    timings["export"] = time.perf_counter() - t_exp
    timings["total"] = t_total + timings["export"]
    seg_t = dict(res.segmentation.timings_s)
    sub = {
        "cluster": seg_t.get("cluster", 0.0),
        "boundaries": seg_t.get("sites", 0.0) + seg_t.get("locate", 0.0) + seg_t.get("boundary", 0.0),
        "trim": seg_t.get("trim", 0.0),
        "areas": seg_t.get("areas", 0.0),
        "cam plan": res.cam.info.get("plan_s", 0.0),
        "tool paths": res.cam.info.get("toolpath_s", 0.0),
    }
    return {
        "substages_s": sub,
        "n": len(pts),
        "timings_s": timings,
        "regions": len(res.regions),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "fit_rms_um": res.fit.rms_deviation_mm * 1e3,
        "comparison": res.cam.comparison if res.cam is not None else None,
        "pitch_mm": pitch,
        "np": np.__version__,
    }


def quadric_comparison(n: int = 10_000) -> dict:
    """Curvature from local quadric fits on the noisy cloud vs the global spline, both vs exact."""
    import numpy as np
    from scipy.spatial import cKDTree

    from freeseg_cad.curvature import classify, curvature_from_derivatives, planar_curvature
    from freeseg_cad.pipeline import analyse
    from freeseg_cad.workpieces import sample_points, workpiece

    wp = workpiece("paper")
    m = int(round(math.sqrt(n)))
    pts = sample_points(wp, pitch_mm=100.0 / (m - 1), noise_mm=0.0035, seed=1)
    truth = wp.curvature(pts[:, 0], pts[:, 1])
    tk = np.where(truth.K < 0, 2, np.where(truth.H > 0, 1, 0))
    t0 = time.perf_counter()
    res = analyse(pts)
    t_spline = res.timings_s["fit"] + res.timings_s["curvature"]
    out = {"n": len(pts), "spline": {"time_s": t_spline}}
    pk = planar_curvature(100 * math.sqrt(2))
    for k_nb in (20, 50):
        t0 = time.perf_counter()
        tree = cKDTree(pts[:, :2])
        _, nb = tree.query(pts[:, :2], k=k_nb)
        d = pts[nb] - pts[:, None, :]
        x, y, z = d[..., 0], d[..., 1], d[..., 2]
        A = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=-1)
        AtA = np.einsum("nki,nkj->nij", A, A)
        Atz = np.einsum("nki,nk->ni", A, z)
        c = np.linalg.solve(AtA + 1e-12 * np.eye(6), Atz[..., None])[..., 0]
        one, zero = np.ones(len(pts)), np.zeros(len(pts))
        cur = curvature_from_derivatives(
            {
                "Su": np.column_stack([one, zero, c[:, 3]]),
                "Sv": np.column_stack([zero, one, c[:, 4]]),
                "Suu": np.column_stack([zero, zero, 2 * c[:, 0]]),
                "Suv": np.column_stack([zero, zero, c[:, 1]]),
                "Svv": np.column_stack([zero, zero, 2 * c[:, 2]]),
            }
        )
        dt = time.perf_counter() - t0
        kind = classify(cur, planar_k=pk)
        out[f"quadric_{k_nb}"] = {
            "time_s": dt,
            "kind_agreement": float(np.mean(kind == tk)),
            "H_rel_rms": float(np.sqrt(np.mean((cur.H - truth.H) ** 2)) / np.sqrt(np.mean(truth.H**2))),
        }
    out["spline"]["kind_agreement"] = float(np.mean(res.kinds == tk))
    out["spline"]["H_rel_rms"] = float(
        np.sqrt(np.mean((res.curvature.H - truth.H) ** 2)) / np.sqrt(np.mean(truth.H**2))
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1e4,1e5,1e6")
    ap.add_argument("--toolpaths", action="store_true")
    ap.add_argument("--one", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--workdir", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        print(json.dumps(one_size(int(a.one), a.toolpaths, a.workdir)))
        return
    rows = []
    with tempfile.TemporaryDirectory() as wd:
        for s in a.sizes.split(","):
            cmd = [sys.executable, __file__, "--one", s, "--workdir", wd] + (
                ["--toolpaths"] if a.toolpaths else []
            )
            out = (
                subprocess.run(cmd, capture_output=True, text=True, check=True)
                .stdout.strip()
                .splitlines()[-1]
            )
            row = json.loads(out)
            # what a user waits for: `freeseg segment` from a cold interpreter (start, imports, report)
            cli = [
                sys.executable,
                "-m",
                "freeseg_cad.cli",
                "segment",
                os.path.join(wd, f"paper_{row['n']}.txt"),
                "-o",
                os.path.join(wd, f"cli_{row['n']}"),
                "--quiet",
            ] + ([] if a.toolpaths else ["--no-toolpaths"])
            t0 = time.perf_counter()
            subprocess.run(cli, check=True)
            row["cli_s"] = time.perf_counter() - t0
            rows.append(row)
    print(
        f"paper workpiece, 3.5 um noise, {'with' if a.toolpaths else 'without'} tool paths; seconds per stage"
    )
    hdr = (
        f"{'points':>9} "
        + " ".join(f"{s:>9}" for s in STAGES)
        + f" {'total':>8} {'CLI wall':>8} {'peak MB':>8} {'regions':>7}"
    )
    print(hdr)
    for r in rows:
        t = r["timings_s"]
        print(
            f"{r['n']:>9} "
            + " ".join(f"{t.get(s, 0.0):>9.2f}" for s in STAGES)
            + f" {t['total']:>8.2f} {r['cli_s']:>8.2f} {r['peak_rss_mb']:>8.0f} {r['regions']:>7}"
        )
    print(
        "total: the stages in one process (imports done before); CLI wall: "
        "`python -m freeseg_cad.cli segment` from a cold interpreter, with the report"
    )
    subs = ("cluster", "boundaries", "trim", "areas", "cam plan", "tool paths")
    print(f"{'points':>9} " + " ".join(f"{s:>10}" for s in subs))
    for r in rows:
        print(f"{r['n']:>9} " + " ".join(f"{r['substages_s'][s]:>10.2f}" for s in subs))
    print(
        "segment = cluster + boundaries (sites, Voronoi, point location) + trim + areas; "
        "cam = cam plan + tool paths"
    )
    for a_, b_ in zip(rows[:-1], rows[1:], strict=True):
        k = math.log(b_["n"] / a_["n"])
        g = {
            s: math.log(max(b_["timings_s"].get(s, 1e-9), 1e-6) / max(a_["timings_s"].get(s, 1e-9), 1e-6)) / k
            for s in (*STAGES, "total")
        }
        print(f"growth exponent {a_['n']}->{b_['n']}: " + ", ".join(f"{s} {v:.2f}" for s, v in g.items()))
    if rows and rows[-1].get("comparison"):
        c = rows[-1]["comparison"]
        print(
            f"comparison at {rows[-1]['n']}: path {c['path_reduction']:.1%}, time {c['time_reduction']:.1%}"
        )
    q = quadric_comparison()
    print(
        f"curvature at {q['n']} points vs exact (paper): global spline {q['spline']['time_s']:.2f} s, "
        f"kinds {q['spline']['kind_agreement']:.1%}, H rel. RMS {q['spline']['H_rel_rms']:.3f}"
    )
    for k in (20, 50):
        e = q[f"quadric_{k}"]
        print(
            f"  local quadric, {k} neighbours: {e['time_s']:.2f} s, kinds {e['kind_agreement']:.1%}, "
            f"H rel. RMS {e['H_rel_rms']:.3f}"
        )


if __name__ == "__main__":
    main()
