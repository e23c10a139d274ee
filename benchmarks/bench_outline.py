"""The part's outline from its samples (``freeseg_cad.outline.find_outline``): accuracy and time.

    /work/main/.venv/bin/python benchmarks/bench_outline.py [--seeds 1] [--big]

Part 1: every measuring pattern x part outline of ``freeseg workpiece`` at the densities of issue 12
(grid 1 mm, rings 0.5 mm apart and along, lines 0.5 mm apart and 0.05 mm along, scattered as many
points as the grid): the found outline's plan area against the exact part's, its holes, its
Hausdorff distance to the exact outline, its vertices and its time (the best of two runs; the
machine is shared, so times are noisy). Part 2 (``--big``): 1e6-point grid and scattered clouds.
Figures are printed, never asserted (``tests/test_outline.py`` asserts).
"""

from __future__ import annotations

import argparse
import time

import shapely

from freeseg_cad.outline import find_outline
from freeseg_cad.workpieces import OUTLINES, PATTERNS, sample_points, workpiece, workpiece_outline


def _timed(xy, runs: int = 2):
    best, out = float("inf"), None
    for _ in range(runs):
        t = time.perf_counter()
        out = find_outline(xy)
        best = min(best, time.perf_counter() - t)
    return out, best


def part1(seeds: int) -> None:
    print(
        f"{'pattern':9s} {'outline':7s} {'seed':>4s} {'points':>7s} {'spacing':>8s} {'area err':>9s} "
        f"{'holes':>5s} {'hausdorff':>9s} {'vertices':>8s} {'time_s':>7s}  notices"
    )
    for pattern in PATTERNS:
        for outline in OUTLINES:
            exact = workpiece_outline("paper", outline)
            for seed in range(seeds):
                pts = sample_points(workpiece("paper"), pattern=pattern, outline=outline, seed=seed)
                out, t = _timed(pts[:, :2])
                err = out.area_xy_mm2 / exact.area_xy_mm2 - 1
                haus = shapely.hausdorff_distance(out.polygon, exact.polygon)
                nv = len(out.outer) + sum(len(h) for h in out.holes)
                print(
                    f"{pattern:9s} {outline:7s} {seed:4d} {len(pts):7d} {out.spacing_mm:8.3f} {err:+9.3%} "
                    f"{len(out.holes):5d} {haus:9.3f} {nv:8d} {t:7.2f}  {[n.code for n in out.notices]}",
                    flush=True,
                )


def part2() -> None:
    big = dict(pattern="scattered", n_points=1_000_000)
    for label, kw in (
        ("grid 0.1 mm (1 002 001 points)", dict(pitch_mm=0.1)),
        ("scattered 1e6 points", big),
        ("scattered 1e6 points, disc", dict(big, outline="disc")),
    ):
        pts = sample_points(workpiece("paper"), **kw)
        out, t = _timed(pts[:, :2])
        exact = workpiece_outline("paper", kw.get("outline", "square")).area_xy_mm2
        err = out.area_xy_mm2 / exact - 1
        print(f"{label:34s} area err {err:+.3%}, {len(out.outer)} vertices, {t:.2f} s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--big", action="store_true", help="also 1e6-point clouds")
    a = ap.parse_args()
    part1(a.seeds)
    if a.big:
        part2()


if __name__ == "__main__":
    main()
