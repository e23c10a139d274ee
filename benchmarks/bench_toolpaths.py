"""Tool-path figures: the drop cutters, one ball's raster over a 100 x 100 mm part, and whole plans of
the `paper` workpiece with their baselines, inline and on a process pool.

    python benchmarks/bench_toolpaths.py                  # everything
    python benchmarks/bench_toolpaths.py --drops-only     # numpy ball drop cutter vs opencamlib
    python benchmarks/bench_toolpaths.py --diameters 2 12 --no-plans
    python benchmarks/bench_toolpaths.py --plans-only --workers 2

Wall times are of this machine and move with its load (the load average is printed; run twice);
the machining lengths and times do not. The regions of the plans are the connected pieces of the
workpiece's exact kind map on a 0.5 mm grid (pieces under 20 mm² merged into a neighbour), with the
min concave radius from the exact k1: what a perfect segmentation would give.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from freeseg_cad.cam import load_tools, plan_cam, surface_raster  # noqa: E402
from freeseg_cad.cam.dropcutter import BallDropper  # noqa: E402
from freeseg_cad.cam.mesh import DropCutter, build_surface_mesh  # noqa: E402
from freeseg_cad.constants import KINDS  # noqa: E402
from freeseg_cad.surface import BSplineSurface  # noqa: E402
from freeseg_cad.workpieces import workpiece  # noqa: E402


def surface_of(wp, pitch: float = 0.5) -> BSplineSurface:
    g = np.linspace(0, wp.size_mm, int(round(wp.size_mm / pitch)) + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    tx, ty, c = RectBivariateSpline(g, g, wp.height(X, Y), kx=3, ky=3, s=0).tck
    return BSplineSurface.from_heights(tx, ty, 3, 3, c.reshape(len(tx) - 4, len(ty) - 4))


@dataclass(frozen=True)
class Region:
    id: str
    kind: str
    area_mm2: float
    min_radius_of_curvature_mm: float | None


@dataclass(frozen=True)
class PixelLocate:
    """Region of a point from a label image (picklable, for the process pool)."""

    lab: np.ndarray
    size: float

    def __call__(self, xy):
        xy = np.asarray(xy, float).reshape(-1, 2)
        n = self.lab.shape[0]
        i = np.clip((xy[:, 0] / self.size * n).astype(int), 0, n - 1)
        j = np.clip((xy[:, 1] / self.size * n).astype(int), 0, n - 1)
        return self.lab[i, j].astype(np.int64)


def kind_regions(wp, n: int = 200, min_area_mm2: float = 20.0):
    s = wp.size_mm
    xs = (np.arange(n) + 0.5) * s / n
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    kinds = wp.kinds(X.ravel(), Y.ravel()).reshape(n, n)
    lab = -np.ones((n, n), int)
    kind_of: list[int] = []
    for k in range(3):
        comp, m = ndimage.label(kinds == k)
        for j in range(1, m + 1):
            lab[comp == j] = len(kind_of)
            kind_of.append(k)
    px = (s / n) ** 2
    while True:
        sizes = np.bincount(lab.ravel(), minlength=len(kind_of)) * px
        small = [j for j in range(len(kind_of)) if 0 < sizes[j] < min_area_mm2]
        if not small:
            break
        j = min(small, key=lambda j: sizes[j])
        m = lab == j
        ring = ndimage.binary_dilation(m) & ~m
        nb = np.bincount(lab[ring], minlength=len(kind_of))
        nb[j] = 0
        lab[m] = int(np.argmax(nb))
    used = np.unique(lab)
    remap = -np.ones(len(kind_of), int)
    remap[used] = np.arange(len(used))
    lab = remap[lab]
    k1 = wp.curvature(X.ravel(), Y.ravel()).k1.reshape(n, n)
    regions = []
    for i, u in enumerate(used):
        m = lab == i
        kmax = k1[m].max()
        regions.append(
            Region(f"R{i + 1:02d}", KINDS[kind_of[u]], float(m.sum() * px), 1 / kmax if kmax > 0 else None)
        )
    return regions, PixelLocate(lab, s)


def drops(mesh) -> None:
    xy = np.random.default_rng(0).uniform(0, 100, (3000, 2))
    print(f"\ndrop cutters on the {mesh.n_triangles}-triangle mesh, 3000 random points (µs per drop)")
    print(f"{'radius':>7} {'numpy':>8} {'opencamlib':>11} {'ratio':>6} {'max |dz|':>10}")
    for R in (0.5, 1.0, 3.0, 6.0):
        a, b = BallDropper(mesh, R), DropCutter(mesh, R)
        t0 = time.perf_counter()
        za = a.drop(xy)
        ta = time.perf_counter() - t0
        t0 = time.perf_counter()
        zb = b.drop(xy)
        tb = time.perf_counter() - t0
        print(
            f"{R:7g} {ta / len(xy) * 1e6:8.0f} {tb / len(xy) * 1e6:11.0f} {tb / ta:6.1f} "
            f"{np.abs(za - zb).max():10.1e}"
        )


def rasters(surf, mesh, diameters, scallop: float) -> None:
    lib = load_tools("default")
    print(f"\none ball over the whole `paper` part, scallop {scallop} mm, raster 0 deg")
    print(
        f"{'tool':>6} {'step-over':>9} {'passes':>6} {'drops':>7} {'path m':>7} {'accel min':>9} "
        f"{'feed min':>8} {'wall s':>7} {'µs/drop':>8}"
    )
    for d in diameters:
        tool = next(t for t in lib.tools if t.diameter_mm == d)
        t0 = time.perf_counter()
        res = surface_raster(surf, tool, scallop_mm=scallop, mesh=mesh)
        wall = time.perf_counter() - t0
        f = res.figures
        print(
            f"{'D' + format(d, 'g'):>6} {f.spacing_mm:9.3f} {f.passes:6d} {res.drops:7d} "
            f"{f.length_mm / 1000:7.2f} "
            f"{f.time_s / 60:9.1f} {f.time_s_feed_only / 60:8.1f} {wall:7.1f} {wall / res.drops * 1e6:8.0f}"
        )


def table(name: str, plan, wall: float) -> None:
    c = plan.comparison
    s = c["segmented"]
    used: dict[str, list[str]] = {}
    for r in plan.regions:
        used.setdefault(r.cam["tool_id"], []).append(r.id)
    print(
        f"\n{name}: {len(plan.regions)} regions, {wall:.1f} s wall "
        f"(mesh {plan.info['mesh_triangles']} triangles)"
    )
    print(f"  {'':20} {'tool':>12} {'path m':>7} {'time s':>8} {'feed-only s':>11} {'segmented vs':>12}")
    print(
        f"  {'segmented':20} {str(s['tool_changes']) + ' tools':>12} {s['length_mm'] / 1000:7.2f} "
        f"{s['time_s']:8.1f} {s['time_s_feed_only']:11.1f}"
    )
    for b in c["baselines"]:
        tool = b["tool"] + ("+" + b["rest_tool"] if b.get("rest_tool") else "")
        print(
            f"  {b['name']:20} {tool:>12} {b['length_mm'] / 1000:7.2f} {b['time_s']:8.1f} "
            f"{b['time_s_feed_only']:11.1f} {-c['time_reduction_vs'][b['name']]:+12.1%}"
        )
    if "note" in c:
        print(f"  {c['note']}")
    for tid, ids in used.items():
        print(f"    {tid}: {' '.join(ids)}")
    for n in plan.notices:
        print(f"    notice {n.code}: {n.message[:100]}")


def plans(surf, scallop: float, workers: int) -> None:
    regions, locate = kind_regions(workpiece("paper", 100.0))
    runs = [
        ("default library, fastest tool", dict(tools="default", machine="default")),
        ("paper preset, fastest tool", dict(tools="paper", machine="paper")),
        (
            "paper preset, the paper's choice (largest ball)",
            dict(tools="paper", machine="paper", choice="largest"),
        ),
    ]
    for name, kw in runs:
        t0 = time.perf_counter()
        plan = plan_cam(surf, regions, locate, scallop_mm=scallop, **kw)
        table(name + ", inline", plan, time.perf_counter() - t0)
    if workers > 1:
        with cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("forkserver")) as ex:
            ex.submit(int, 0).result()  # the pool's start-up out of the figure
            t0 = time.perf_counter()
            plan = plan_cam(surf, regions, locate, scallop_mm=scallop, executor=ex)
            table(
                f"default library, fastest tool, {workers} forkserver workers", plan, time.perf_counter() - t0
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--diameters", type=float, nargs="*", default=[1, 2, 4, 6, 12])
    ap.add_argument("--scallop-mm", type=float, default=0.05)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--drops-only", action="store_true")
    ap.add_argument("--plans-only", action="store_true")
    ap.add_argument("--no-plans", action="store_true")
    a = ap.parse_args()
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    surf = surface_of(workpiece("paper", 100.0))
    t0 = time.perf_counter()
    mesh = build_surface_mesh(surf, tol_mm=0.05 * a.scallop_mm)
    print(
        f"paper 100 x 100 mm: mesh {mesh.n_triangles} triangles (chord {mesh.tol_mm * 1e3:.1f} µm, lifted "
        f"{mesh.lift_mm * 1e3:.1f} µm) in {time.perf_counter() - t0:.1f} s"
    )
    if not a.plans_only:
        drops(mesh)
        if a.drops_only:
            return
        rasters(surf, mesh, a.diameters, a.scallop_mm)
    if not a.no_plans:
        plans(surf, a.scallop_mm, a.workers)


if __name__ == "__main__":
    main()
