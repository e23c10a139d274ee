"""Tool-path figures: one tool's raster over a 100 x 100 mm part per diameter, and whole plans of
the `paper` workpiece (default library and the `paper` preset) with their comparison.

    python benchmarks/bench_toolpaths.py                  # diameters 1 2 4 6 8 12, three plans
    python benchmarks/bench_toolpaths.py --diameters 2 8  # fewer rasters
    python benchmarks/bench_toolpaths.py --plans-only --variants
    python benchmarks/bench_toolpaths.py --pipeline       # also the real segmentation of a CMM cloud

Wall times are of this machine (2 cores, opencamlib threads = 2) and move with its load; the
machining lengths and times do not. The regions of the plans are the connected pieces of the
workpiece's exact kind map on a 0.5 mm grid (pieces under 20 mm² merged into a neighbour), with
the min concave radius from the exact k1: what a perfect segmentation would give.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from freeseg_cad.cam import load_machine, load_tools, plan_cam, surface_raster  # noqa: E402
from freeseg_cad.cam.toolpath import build_surface_mesh  # noqa: E402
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

    def locate(xy):
        xy = np.asarray(xy, float)
        i = np.clip((xy[:, 0] / s * n).astype(int), 0, n - 1)
        j = np.clip((xy[:, 1] / s * n).astype(int), 0, n - 1)
        return lab[i, j]

    return regions, locate


def rasters(diameters, scallop: float) -> None:
    wp = workpiece("paper", 100.0)
    surf = surface_of(wp)
    t0 = time.perf_counter()
    mesh = build_surface_mesh(surf, tol_mm=0.1 * scallop)
    print(
        f"paper 100 x 100 mm, scallop {scallop} mm: mesh {mesh.n_triangles} triangles "
        f"(chord {mesh.tol_mm * 1e3:.1f} µm) in {time.perf_counter() - t0:.1f} s"
    )
    lib, mach = load_tools("default"), load_machine("default")
    print(
        f"{'tool':>6} {'step-over':>9} {'passes':>6} {'drops':>7} {'points':>7} {'path m':>7} "
        f"{'machining':>10} {'wall s':>7} {'µs/drop':>8}"
    )
    for d in diameters:
        tool = next(t for t in lib.tools if t.diameter_mm == d)
        t0 = time.perf_counter()
        prog, tp = surface_raster(surf, tool, mach, scallop_mm=scallop, mesh=mesh, angle_deg=0.0)
        wall = time.perf_counter() - t0
        passes = tp["stay_down_links"] + tp["retract_links"] + 1
        print(
            f"{'D' + format(d, 'g'):>6} {tp['stepover_mm']:9.3f} {passes:6d} {tp['drops']:7d} "
            f"{tp['points']:7d} {tp['length_mm'] / 1000:7.2f} {tp['time_s'] / 60:8.1f} min {wall:7.1f} "
            f"{wall / tp['drops'] * 1e6:8.0f}"
        )


def table(name: str, plan, wall: float) -> None:
    c = plan.comparison
    w, s = c["whole"], c["segmented"]
    used = {}
    for r in plan.regions:
        used.setdefault(r.cam["tool_id"], []).append(r.id)
    print(
        f"\n{name}: {len(plan.regions)} regions, plan {wall:.1f} s wall "
        f"(mesh {plan.info['mesh_triangles']} triangles, drops {sum(plan.info['drops'].values())})"
    )
    print(f"  {'':12} {'tool':>14} {'path mm':>10} {'time s':>9}")
    print(
        f"  {'whole':12} {w['tool_id'] + ' D' + format(w['tool_diameter_mm'], 'g'):>14} "
        f"{w['length_mm']:10.0f} {w['time_s']:9.1f}"
    )
    print(
        f"  {'segmented':12} {str(s['tool_changes']) + ' tools':>14} {s['length_mm']:10.0f} "
        f"{s['time_s']:9.1f}"
    )
    print(
        f"  path reduction {c['path_reduction']:+.1%} (paper: simulation 12.18 %, experiment 12.28 %), "
        f"time reduction {c['time_reduction']:+.1%} (paper: 13.93 %, 12.56 %)"
    )
    if "note" in c:
        r = c["segmented_by_region"]
        print(f"  {c['note']}; by region: {r['length_mm']:.0f} mm, {r['time_s']:.1f} s")
    for tid, ids in used.items():
        print(f"    {tid}: {' '.join(ids)}")
    by_kind: dict[str, list] = {}
    for r in plan.regions:
        by_kind.setdefault(r.kind, []).append(r)
    for kind, rs in by_kind.items():
        a = sum(x.toolpath["cutting_mm"] for x in rs)
        t = sum(x.toolpath["time_s"] for x in rs)
        tools = sorted({x.cam["tool_id"] for x in rs})
        print(
            f"    {kind:8} {len(rs):2d} regions, tools {','.join(tools):12} cutting {a:8.0f} mm, {t:7.1f} s"
        )


def plans(variants: bool, flat: bool, scallop: float) -> None:
    wp = workpiece("paper", 100.0)
    surf = surface_of(wp)
    regions, locate = kind_regions(wp)
    runs = [
        ("default library, fastest tool", dict(tools="default", machine="default")),
        ("paper preset, fastest tool", dict(tools="paper", machine="paper")),
        (
            "paper preset, the paper's choice (largest gouge-free ball)",
            dict(tools="paper", machine="paper", choice="largest"),
        ),
    ]
    if variants:
        runs += [
            (
                "default library, no slope correction",
                dict(tools="default", machine="default", slope_correction=False),
            ),
            (
                "paper preset, fastest, no slope correction",
                dict(tools="paper", machine="paper", slope_correction=False),
            ),
            (
                "paper preset, largest, no slope correction",
                dict(tools="paper", machine="paper", choice="largest", slope_correction=False),
            ),
        ]
    if flat:
        off = dict(slope_correction=False, curvature_correction=False)
        runs += [
            (
                "default library, plane step-over (no corrections)",
                dict(tools="default", machine="default", **off),
            ),
            ("paper preset, fastest, plane step-over", dict(tools="paper", machine="paper", **off)),
            (
                "paper preset, largest, plane step-over",
                dict(tools="paper", machine="paper", choice="largest", **off),
            ),
        ]
    for name, kw in runs:
        t0 = time.perf_counter()
        plan = plan_cam(surf, regions, locate, scallop_mm=scallop, **kw)
        table(name, plan, time.perf_counter() - t0)


def pipeline(scallop: float) -> None:
    import tempfile

    import freeseg_cad as fs
    from freeseg_cad.workpieces import sample_points

    cloud = sample_points(workpiece("paper", 100.0), pitch_mm=1.0, noise_mm=0.0035, seed=0)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "paper.txt"
        np.savetxt(p, cloud, fmt="%.5f")
        t0 = time.perf_counter()
        res = fs.segment(fs.read_cloud(p), clusters="auto", scallop_mm=scallop)
        table("pipeline segmentation of a 1 mm CMM cloud, default library", res.cam, time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--diameters", type=float, nargs="*", default=[1, 2, 4, 6, 8, 12])
    ap.add_argument("--scallop-mm", type=float, default=0.05)
    ap.add_argument("--plans-only", action="store_true")
    ap.add_argument("--rasters-only", action="store_true")
    ap.add_argument("--variants", action="store_true", help="also the plans without slope correction")
    ap.add_argument("--flat", action="store_true", help="also the plans with the plane step-over")
    ap.add_argument("--pipeline", action="store_true", help="also segment a CMM cloud with the pipeline")
    a = ap.parse_args()
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    if not a.plans_only:
        rasters(a.diameters, a.scallop_mm)
    if not a.rasters_only:
        plans(a.variants, a.flat, a.scallop_mm)
    if a.pipeline:
        pipeline(a.scallop_mm)


if __name__ == "__main__":
    main()
