"""Timings of the STEP and DXF writers on a real segmentation (the ``paper`` part, default 1e6 points).

    python benchmarks/bench_step.py                          # 1e6 points (1001 x 1001, 0.1 mm pitch)
    python benchmarks/bench_step.py --n 1e5 --repeat 3
    python benchmarks/bench_step.py --boundary paper --clusters 40   # many regions (40 per kind)
    python benchmarks/bench_step.py --solid                  # assembly.step with the workpiece block

Segments once (not timed here: see bench_pipeline.py), then writes assembly.step, the region files,
boundaries.step and the DXF boundaries ``--repeat`` times each, and prints seconds and sizes as JSON
with the 1-minute load average before and after. Figures, not tests: the machine is shared, so run
it twice and say how loaded it was.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time


def _timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(round(time.perf_counter() - t0, 3))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6, help="points (a square grid)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--clusters", default="auto")
    ap.add_argument("--boundary", default="refined", choices=("refined", "paper"))
    ap.add_argument("--solid", action="store_true", help="also time assembly.step with the block")
    args = ap.parse_args()

    import freeseg_cad as fs
    from freeseg_cad.constants import KIND_COLOURS, SOLID_COLOUR
    from freeseg_cad.dxf import write_region_dxf
    from freeseg_cad.occ import step as S

    m = int(round(math.sqrt(args.n)))
    pts = fs.sample_points(fs.workpiece("paper"), pitch_mm=100.0 / (m - 1), noise_mm=0.0035, seed=1)
    clusters = args.clusters if args.clusters == "auto" else int(args.clusters)
    t0 = time.perf_counter()
    res = fs.segment(pts, toolpaths=False, clusters=clusters, boundary=args.boundary)
    t_seg = time.perf_counter() - t0
    seg = res.segmentation
    regions = seg.regions
    cams = [res.cam.regions[i].cam if res.cam is not None else {} for i in range(len(regions))]
    parts = [
        S.AssemblyPart(r.id, r.shape, KIND_COLOURS[r.kind], S.region_attributes(r.id, r.kind, c))
        for r, c in zip(regions, cams, strict=True)
    ]
    fig: dict = {
        "points": len(pts),
        "regions": len(regions),
        "segment_s": round(t_seg, 2),
        "load_1min_before": round(os.getloadavg()[0], 2),
    }
    with tempfile.TemporaryDirectory() as tmp:
        asm = os.path.join(tmp, "assembly.step")
        fig["assembly_s"] = _timed(lambda: S.write_assembly_step(asm, parts), args.repeat)
        fig["assembly_mb"] = round(os.path.getsize(asm) / 1e6, 2)
        if args.solid:
            from freeseg_cad.occ.solid import block_solid

            block = ("workpiece", block_solid(res.surface, [r.shape for r in regions]), SOLID_COLOUR)
            fig["assembly_solid_s"] = _timed(
                lambda: S.write_assembly_step(asm, parts, solid=block), args.repeat
            )
            fig["assembly_solid_mb"] = round(os.path.getsize(asm) / 1e6, 2)

        def region_files():
            for p in parts:
                S.write_region_step(
                    os.path.join(tmp, f"{p.name}.step"),
                    p.face,
                    name=p.name,
                    rgb=p.rgb,
                    attributes=p.attributes,
                )

        fig["region_files_s"] = _timed(region_files, args.repeat)
        bnd = os.path.join(tmp, "boundaries.step")
        fig["boundaries_step_s"] = _timed(lambda: S.write_boundaries_step(bnd, parts), args.repeat)
        fig["boundaries_step_mb"] = round(os.path.getsize(bnd) / 1e6, 2)
        cells = seg.cells

        def dxfs():
            for r, (outer, holes) in zip(regions, cells, strict=True):
                write_region_dxf(os.path.join(tmp, f"{r.id}.dxf"), r.id, outer, holes)

        fig["dxf_s"] = _timed(dxfs, args.repeat)
    fig["load_1min_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps(fig))


if __name__ == "__main__":
    main()
