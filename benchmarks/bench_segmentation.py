"""Segmentation stage (cluster + boundaries + trimmed faces): times, purity and region counts.

    /work/venv/bin/python benchmarks/bench_segmentation.py [--sizes 1e4 1e5 1e6] [--workpiece paper]
                                                          [--skip-modes]

Part 1 times ``freeseg_cad.regions.segment_surface`` stage by stage at each size (a square grid of
points on the workpiece, 100 x 100 mm) in both boundary modes. Part 2 compares the modes on the four
workpieces at 1e5 points: regions, edges, point-weighted purity and the smallest region purity.
There the surfaces are cubic interpolating splines of the exact heights on a 201 x 201 grid (the
same B-spline basis the fitter produces) and the kinds and k1 come from that surface's own
curvature. Part 3 does the same on measured-like clouds (``sample_points``: 3.5 um of noise) through
the pipeline's own fit and classification (``freeseg_cad.analyse``), and also scores the regions
against the exact kinds of the workpiece. Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
from scipy.interpolate import RectBivariateSpline

from freeseg_cad.curvature import classify, planar_curvature, surface_curvature
from freeseg_cad.regions import segment_surface
from freeseg_cad.surface import BSplineSurface
from freeseg_cad.workpieces import WORKPIECES, workpiece

STAGES = ("cluster", "sites", "locate", "boundary", "trim", "areas")


def surface_of(name: str, n_grid: int = 201) -> BSplineSurface:
    wp = workpiece(name)
    g = np.linspace(0.0, 100.0, n_grid)
    X, Y = np.meshgrid(g, g, indexing="ij")
    spl = RectBivariateSpline(g, g, wp.height(X, Y), kx=3, ky=3, s=0)
    tx, ty, c = spl.tck
    return BSplineSurface.from_heights(tx, ty, 3, 3, c.reshape(len(tx) - 4, len(ty) - 4))


def cloud(surf: BSplineSurface, n: int):
    m = int(round(np.sqrt(n)))
    g = np.linspace(0.0, 100.0, m)
    U, V = np.meshgrid(g, g, indexing="ij")
    uv = np.column_stack([U.ravel(), V.ravel()])
    c = surface_curvature(surf, uv[:, 0], uv[:, 1])
    kinds = classify(c, planar_k=planar_curvature(100.0 * np.sqrt(2.0)))
    return uv, kinds, c.k1


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", type=float, default=[1e4, 1e5, 1e6])
    ap.add_argument("--workpiece", default="paper", choices=WORKPIECES)
    ap.add_argument("--skip-modes", action="store_true", help="only part 1")
    ap.add_argument("--compare-size", type=float, default=1e5)
    ap.add_argument(
        "--measured-pitch", nargs="*", type=float, default=[1.0, 0.316], help="part 3 pitches, mm"
    )
    args = ap.parse_args()

    t = time.perf_counter()
    import cadquery  # noqa: F401  (imported once here, ~3 s, so it does not count in the stage)

    print(f"import cadquery: {time.perf_counter() - t:.1f} s")
    surf = surface_of(args.workpiece)
    print(f"\n== stage times, workpiece {args.workpiece!r} (s; 'total' is the whole segment_surface call) ==")
    head = (
        f"{'points':>9} {'mode':8} " + " ".join(f"{s:>8}" for s in STAGES) + f" {'total':>7} {'regions':>7}"
    )
    print(head + f" {'edges':>6} {'purity':>7} {'rss MB':>7}")
    totals = {}
    for n in [int(x) for x in args.sizes]:
        uv, kinds, k1 = cloud(surf, n)
        for mode in ("refined", "paper"):
            t = time.perf_counter()
            seg = segment_surface(surf, uv, kinds, k1, boundary=mode)
            total = time.perf_counter() - t
            totals[(n, mode)] = total
            st = " ".join(f"{seg.timings_s.get(s, 0.0):8.3f}" for s in STAGES)
            print(
                f"{len(uv):9d} {mode:8} {st} {total:7.2f} {len(seg.regions):7d} "
                f"{len(seg.partition.edges):6d} {seg.purity:7.4f} {peak_rss_mb():7.0f}"
            )
    sizes = sorted({n for n, _ in totals})
    if len(sizes) > 1:
        for mode in ("refined", "paper"):
            ex = [
                np.log(totals[(b, mode)] / totals[(a, mode)]) / np.log(b / a)
                for a, b in zip(sizes[:-1], sizes[1:], strict=True)
            ]
            print(f"growth exponent ({mode}): " + ", ".join(f"{e:.2f}" for e in ex))

    if args.skip_modes:
        return
    n = int(args.compare_size)
    print(f"\n== boundary modes on the workpieces, {n} points ==")
    cols = f"{'regions':>7} {'edges':>6} {'purity':>7} {'min purity':>10} {'time s':>7}"
    print(f"{'workpiece':10} {'mode':8} {cols}")
    for name in WORKPIECES:
        s = surface_of(name)
        uv, kinds, k1 = cloud(s, n)
        for mode in ("paper", "refined"):
            t = time.perf_counter()
            seg = segment_surface(s, uv, kinds, k1, boundary=mode)
            dt = time.perf_counter() - t
            pmin = min(r.purity for r in seg.regions if r.points) if seg.regions else float("nan")
            print(
                f"{name:10} {mode:8} {len(seg.regions):7d} {len(seg.partition.edges):6d} "
                f"{seg.purity:7.4f} {pmin:10.4f} {dt:7.2f}"
            )

    if args.measured_pitch:
        measured(args.measured_pitch)


def measured(pitches) -> None:
    """Part 3: noisy clouds through the pipeline's fit; purity against the fitted and exact kinds."""
    import freeseg_cad as fs

    print("\n== measured-like clouds (3.5 um noise) through freeseg_cad.analyse ==")
    cols = f"{'regions':>7} {'purity':>7} {'vs exact':>8} {'time s':>7}"
    print(f"{'workpiece':10} {'points':>7} {'mode':8} {cols}")
    for pitch in pitches:
        for name in WORKPIECES:
            wp = workpiece(name)
            pts = fs.sample_points(wp, pitch_mm=pitch, noise_mm=0.0035, seed=1)
            res = fs.analyse(pts)
            uv = res.fit.uv
            exact = wp.kinds(uv[:, 0], uv[:, 1])
            for mode in ("paper", "refined"):
                t = time.perf_counter()
                seg = segment_surface(res.fit.surface, uv, res.kinds, res.curvature.k1, boundary=mode)
                dt = time.perf_counter() - t
                rk = np.array([r.kind_code for r in seg.regions])[seg.point_region]
                print(
                    f"{name:10} {len(uv):7d} {mode:8} {len(seg.regions):7d} {seg.purity:7.4f} "
                    f"{np.mean(rk == exact):8.4f} {dt:7.2f}"
                )


if __name__ == "__main__":
    main()
