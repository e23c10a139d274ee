"""Time the report: the plots and the page, and the share of the label placement.

    python benchmarks/bench_report.py                 # synthetic: 1001 x 1001 grid, 14 and 120 regions
    python benchmarks/bench_report.py OUTDIR [...]    # `freeseg report` of real OUTDIRs (copied first)

Prints, best of ``--repeat`` runs: write_plots, the page, and the time in the region labels (measuring
the texts, placing them without overlaps, leader lines) with its share. Timings on a shared machine
are noisy: run it twice.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from freeseg_cad.constants import KIND_COLOURS
from freeseg_cad.fit import detect_grid
from freeseg_cad.manifest import Manifest, RegionRecord
from freeseg_cad.plotdata import PlotData
from freeseg_cad.plots import write_plots
from freeseg_cad.report import rebuild_report, render_page


def synthetic(n_side: int, n_regions: int, seed: int = 0) -> PlotData:
    """A grid of n_side² points on 100 mm, Voronoi regions of random sites, kinds by region."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    g = np.linspace(0.0, 100.0, n_side)
    gu, gv = np.meshgrid(g, g)
    u, v = gu.ravel(), gv.ravel()
    sites = rng.uniform(0, 100, (n_regions, 2))
    region = cKDTree(sites).query(np.column_stack([u, v]), workers=-1)[1]
    kinds = ("convex", "concave", "saddle")
    regions = tuple(
        RegionRecord(
            id=f"R{i + 1:03d}",
            kind=kinds[i % 3],
            area_mm2=1.0,
            points=1,
            purity=0.9,
            min_radius_of_curvature_mm=None,
            centroid_uv=[float(a) for a in sites[i]],
            outline_uv=[],
        )
        for i in range(n_regions)
    )
    z = np.sin(u / 7.0) * np.cos(v / 9.0)
    man = Manifest(
        input={"path": "synthetic", "points": u.size},
        fit={},
        surface_area_mm2=1e4,
        regions=regions,
        classification={"planar_curvature_per_mm": 1.4e-3},
    )
    return PlotData(
        manifest=man,
        u=u,
        v=v,
        kind_code=np.asarray(region % 3),
        region_code=np.asarray(region),
        columns={"K": z * 1e-3, "H": z * 1e-2, "z": z, "z_fit": z * 0.999},
        grid=detect_grid(np.column_stack([u, v])),
        colours=dict(KIND_COLOURS),
    )


def best(f, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return min(ts)


class _Timed:
    """Wraps a function of a module and adds up the time spent in it."""

    def __init__(self, module, name: str):
        self.module, self.name, self.f, self.total = module, name, getattr(module, name), 0.0

    def __call__(self, *a, **kw):
        t = time.perf_counter()
        try:
            return self.f(*a, **kw)
        finally:
            self.total += time.perf_counter() - t

    def __enter__(self):
        setattr(self.module, self.name, self)
        return self

    def __exit__(self, *exc):
        setattr(self.module, self.name, self.f)


def plots_and_labels(d: PlotData, folder: Path, repeat: int) -> tuple[float, float]:
    """Best (plots, labels) of ``repeat`` runs: write_plots, and its time in _label_regions (text
    measuring, placement, drawing setup; the labels' rasterising is in the save)."""
    import freeseg_cad.plots as plots

    out = []
    for _ in range(repeat):
        with _Timed(plots, "_label_regions") as lab:
            t = time.perf_counter()
            write_plots(d, folder)
            out.append((time.perf_counter() - t, lab.total))
    return min(out)


def bench_synthetic(repeat: int) -> None:
    for n_side, k in ((1001, 14), (1001, 120), (101, 120)):
        d = synthetic(n_side, k)
        with tempfile.TemporaryDirectory() as tmp:
            tp, tl = plots_and_labels(d, Path(tmp) / "plots", repeat)
            plots = write_plots(d, Path(tmp) / "plots")
            tpage = best(lambda d=d, p=plots, f=Path(tmp): render_page(d.manifest, d, f, p), repeat)
        print(
            f"synthetic {n_side}x{n_side} ({d.n:.1e} points), {k:3d} regions: plots {tp:6.3f} s, page "
            f"{tpage * 1e3:6.1f} ms, labels {tl * 1e3:6.1f} ms ({tl / tp:5.1%} of the plots)"
        )


def bench_outdirs(outdirs: list[str], repeat: int) -> None:
    import freeseg_cad.plots as plots

    for src in outdirs:
        with tempfile.TemporaryDirectory() as tmp:
            copy = Path(tmp) / "o"
            shutil.copytree(src, copy)
            runs = []
            for _ in range(repeat):
                with _Timed(plots, "_label_regions") as lab:
                    t = time.perf_counter()
                    rebuild_report(copy)
                    runs.append((time.perf_counter() - t, lab.total))
            t, tl = min(runs)
        print(f"freeseg report {src}: {t:6.3f} s, labels {tl * 1e3:6.1f} ms ({tl / t:5.1%})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdirs", nargs="*")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    import matplotlib  # imported once before timing (the first import costs ~0.3 s)

    del matplotlib
    if a.outdirs:
        bench_outdirs(a.outdirs, a.repeat)
    else:
        bench_synthetic(a.repeat)


if __name__ == "__main__":
    main()
