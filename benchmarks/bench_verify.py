"""The z-map verification of a real OUTDIR: the `paper` sample's programs on a 100 x 100 mm part.

    python benchmarks/bench_verify.py                       # 0.05 mm cells (4e6 nodes), 1 and 2 workers
    python benchmarks/bench_verify.py --cell-mm 0.025 --workers 2 --repeat 1
    python benchmarks/bench_verify.py --outdir out/paper    # an OUTDIR of yours (needs surface.npz)

Without ``--outdir`` it segments ``models/samples/paper_1mm.txt`` once into a cache folder
(``$TMPDIR/freeseg_bench_verify``; the CAM stage takes a minute or two) and writes its fitted surface
beside the manifest. Prints per run the wall time, the CPU time of this process and its workers, the
stages (setup: reading the G-code, the fitted surface on the grid, the region masks; sweep: every
program's envelope and rapids; figures), the nodes and moves, and the ratio to the issue's target
(20 s on 2 cores). Wall times follow the machine's load (printed before and after each run).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from freeseg_cad.executor import open_executor  # noqa: E402
from freeseg_cad.verify import verify_outdir  # noqa: E402

TARGET_S = 20.0
SAMPLE = Path(__file__).resolve().parents[1] / "models" / "samples" / "paper_1mm.txt"


def cached_outdir() -> Path:
    """The paper sample segmented with the default library, once, with surface.npz beside it."""
    import freeseg_cad as fs

    out = Path(tempfile.gettempdir()) / "freeseg_bench_verify" / "paper"
    if (out / "manifest.json").is_file() and (out / "surface.npz").is_file():
        return out
    print(f"segmenting {SAMPLE.name} into {out} (once) ...", flush=True)
    res = fs.segment(fs.read_cloud(str(SAMPLE)))
    res.export(out, force=True)
    res.surface.save(out / "surface.npz")
    return out


def _cpu() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + ch.ru_utime + ch.ru_stime


def run(outdir: Path, cell_mm: float, workers: int) -> dict:
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), _cpu()
    with open_executor(workers) as ex:
        ver = verify_outdir(outdir, cell_mm=cell_mm, executor=ex)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    g = ver.grid
    return {
        "workers": workers,
        "wall_s": wall,
        "cpu_s": cpu,
        "load": (load0, os.getloadavg()[0]),
        "stages": ver.timings_s,
        "nodes": g.nx * g.ny,
        "cell_mm": ver.cell_mm,
        "moves": sum(p.moves for p in ver.programs.values()),
        "programs": len(ver.programs),
        "summary": ver.summary(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--outdir", type=Path, default=None)
    ap.add_argument("--cell-mm", type=float, default=0.05)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="one JSON line per run")
    a = ap.parse_args(argv)
    outdir = a.outdir or cached_outdir()
    for w in a.workers:
        for _ in range(a.repeat):
            r = run(outdir, a.cell_mm, w)
            if a.json:
                print(json.dumps(r))
                continue
            st = r["stages"]
            ratio = r["wall_s"] / TARGET_S
            print(
                f"workers {w}: wall {r['wall_s']:.2f} s (target {TARGET_S:g} s: {ratio:.2f}x), "
                f"cpu {r['cpu_s']:.2f} s; setup {st['setup']:.2f}, sweep {st['sweep']:.2f}, "
                f"figures {st['figures']:.2f}; {r['nodes'] / 1e6:.2f}e6 nodes at {r['cell_mm']:g} mm, "
                f"{r['programs']} programs, {r['moves']} moves; "
                f"load {r['load'][0]:.1f} -> {r['load'][1]:.1f}",
                flush=True,
            )
    print(r["summary"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
