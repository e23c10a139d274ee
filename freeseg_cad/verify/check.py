"""Machining figures from the z-map simulation of the programs, and the verdict against the targets.

:func:`verify_programs` reads G-code texts or files, sweeps every move of every program (one job
per program, and one per transfer between consecutive programs, on a
:class:`concurrent.futures.Executor`), and measures inside each region, for the region programs
run together in the given order and for ``whole`` on its own:

- ``max_gouge_mm``: how far the simulated surface lies below the fitted surface;
- ``scallop_p99_mm`` / ``scallop_max_mm``: material left above it (99th percentile, maximum);
- ``uncut_fraction``: the share of the nodes left more than ``uncut_factor`` x the target scallop
  above it, and ``uncut_edge_mm2``: such nodes within ``edge_band_mm`` of the part's outline;
- ``min_rapid_clearance_mm``: the least height of any G0 move's ball (the whole capsule) above the
  *unmachined stock* (fitted surface + ``stock_mm``), negative when a rapid runs through it.

The stock before finishing is the fitted surface + ``stock_mm``; each program's swept envelope is
independent and the material left after several is their minimum, so the jobs run in any order.
The order matters for the transfers: a program's first moves, which name only some axes, start
where the previous one ended.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..notices import Notice
from .jobs import sweep_job, tip_window, window_job
from .masks import RegionMask, edge_band, part_mask, region_masks
from .nc import NcProgram, read_program
from .results import Figures, ProgramCheck, RegionCheck, RunCheck, Targets, Verification
from .zmap import (
    Grid,
    Patch,
    transfer_polyline,
)

__all__ = [
    "Figures",
    "RegionCheck",
    "ProgramCheck",
    "RunCheck",
    "Verification",
    "Targets",
    "verify_programs",
    "choose_cell_mm",
    "sweep_job",
    "window_job",
]

_MAX_NODES = 16_000_000  # the default cell grows beyond this
_LIMIT_NODES = 64_000_000  # a cell asked for may not go beyond this (~0.5 GB a map)
_TOUCH_MM = 1e-6  # a ball this close to the material touches it (rounding), it does not cut


# -- the cell size ------------------------------------------------------------------------------------


def choose_cell_mm(
    radii_mm: Sequence[float], scallop_mm: float, area_mm2: float
) -> tuple[float, Notice | None]:
    """A node spacing that resolves the scallop of the smallest ball.

    Twelve nodes across the plane step-over ``2 sqrt(h (2 R - h))`` of the smallest ball R at the
    smallest target h, rounded down to 1, 2 or 5 x a power of ten (0.05 mm for a ⌀2 at 0.05 mm:
    the cusp's top, where the two balls meet at a slope of about ``sqrt(2 h / R)``, is then sampled
    within ~10 % of h). Coarser, with a notice, when that would exceed 16 million nodes.
    """
    r = min(radii_mm) if len(radii_mm) else 1.0
    h = min(scallop_mm, r)
    s = 2.0 * math.sqrt(h * (2.0 * r - h))
    raw = s / 12.0
    e = math.floor(math.log10(raw))
    cell = max(m * 10.0**e for m in (1, 2, 5) if m * 10.0**e <= raw * (1 + 1e-12))
    need = math.sqrt(area_mm2 / _MAX_NODES)
    if cell < need:
        return need, Notice(
            "verify_cell_coarse",
            f"the simulation used {need:.4f} mm cells, coarser than the "
            f"{cell:g} mm that resolve a {h:g} mm scallop of a ⌀{2 * r:g} ball (at most "
            f"{_MAX_NODES / 1e6:.0f} million nodes): its scallop figures are approximate",
            None,
        )
    return cell, None


# -- the verification ------------------------------------------------------------------------------


def verify_programs(
    surface,
    programs: Mapping[str, str | Path],
    regions: Mapping[str, Sequence],
    *,
    stock_mm: float,
    scallop_mm: float | Mapping[str, float],
    cell_mm: float | None = None,
    order: Sequence[str] | None = None,
    region_programs: Mapping[str, str] | None = None,
    tools: Mapping[int, float] | None = None,
    program_zero_mm: Sequence[float] = (0.0, 0.0, 0.0),
    whole: str = "whole",
    targets: Targets | None = None,
    executor: Executor | None = None,
    source_root: str | Path | None = None,
) -> Verification:
    """Simulate G-code programs on the fitted surface and measure the finish.

    Parameters
    ----------
    surface : BSplineSurface
        The fitted graph surface ``z = f(x, y)`` (u = x, v = y), mm.
    programs : mapping of str -> str or Path
        Program name -> its text or file (see :func:`freeseg_cad.verify.nc.program_source`). The
        one named ``whole`` is the whole-surface baseline, checked on its own.
    regions : mapping of str -> sequence of (m, 2) rings
        Region id -> xy outline (outer ring, then holes), mm; together they are the part.
    stock_mm : float
        Finishing allowance of the stock above the fitted surface, mm (``depth_of_cut_mm``).
    scallop_mm : float or mapping of str -> float
        Target scallop height, mm, for all regions or per region id.
    cell_mm : float, optional
        Node spacing; default :func:`choose_cell_mm`.
    order : sequence of str, optional
        The region programs in machining order (default: sorted names, ``whole`` left out).
    region_programs : mapping of str -> str, optional
        Region id -> the program that finishes it (default: the program of the same name).
    tools : mapping of int -> float, optional
        T number -> ball diameter, mm (else each file's tool comment).
    program_zero_mm : (3,) float
        Cloud coordinate = G-code coordinate + program zero.
    whole : str
        The baseline's name in ``programs``.
    targets : Targets, optional
    executor : concurrent.futures.Executor, optional
        Where the sweeps run (default :class:`freeseg_cad.executor.InlineExecutor`).
    source_root : str or Path, optional
        Program files under it are named relative to it in the results (``toolpaths/R01.nc``).

    Returns
    -------
    Verification

    Raises
    ------
    InputError
        A program the simulator cannot follow, an order naming an unknown program, a region
        outline that encloses nothing.
    """
    from ..executor import InlineExecutor

    t0 = time.perf_counter()
    targets = targets or Targets()
    executor = executor or InlineExecutor()
    progs = {
        name: _relative(
            read_program(src, name=name, tools=tools, program_zero_mm=program_zero_mm), source_root
        )
        for name, src in programs.items()
    }
    order = tuple(order) if order is not None else tuple(sorted(n for n in progs if n != whole))
    unknown = [n for n in order if n not in progs]
    if unknown:
        raise InputError(
            f"the machining order names {', '.join(unknown)}, which are not among the programs given"
        )
    h = {
        rid: float(scallop_mm[rid]) if isinstance(scallop_mm, Mapping) else float(scallop_mm)
        for rid in regions
    }
    if not regions:
        raise InputError("no regions to verify: give each region's xy outline")
    box = _box(regions)
    radii = [float(r) for p in progs.values() for r in np.unique(p.radius_mm)] or [1.0]
    notices = [n for p in progs.values() for n in p.notices]
    if cell_mm is None:
        cell_mm, note = choose_cell_mm(radii, min(h.values()), (box[1] - box[0]) * (box[3] - box[2]))
        if note:
            notices.append(note)
    n_nodes = ((box[1] - box[0]) / cell_mm + 1) * ((box[3] - box[2]) / cell_mm + 1)
    if n_nodes > _LIMIT_NODES:
        raise InputError(
            f"cell {cell_mm:g} mm gives {n_nodes:.3g} nodes on the part's {box[1] - box[0]:g} x "
            f"{box[3] - box[2]:g} mm (at most {_LIMIT_NODES:.0e}): use a larger --cell-mm"
        )
    grid = Grid.covering(box, cell_mm)
    state = _State.build(surface, grid, regions, stock_mm, h, targets)
    t1 = time.perf_counter()
    runs = _submit(executor, grid, progs, order, state.stock, state.part)
    seg_env, whole_env, progchecks = _collect(runs, grid, progs, order, whole, state)
    t2 = time.perf_counter()
    owner = dict(region_programs) if region_programs is not None else {r: r for r in regions if r in progs}
    rchecks = {
        rid: state.region_check(rid, seg_env, runs.patches.get(owner.get(rid)), owner.get(rid))
        for rid in regions
    }
    seg_rapids = [progchecks[n] for n in order]
    segmented = state.run_check(seg_env, seg_rapids, rchecks, transfers=True)
    wcheck = None
    if whole in progs:
        wregions = {rid: state.region_check(rid, whole_env, None, whole) for rid in regions}
        wcheck = state.run_check(whole_env, [progchecks[whole]], wregions, transfers=False)
    timings = {"setup": t1 - t0, "sweep": t2 - t1, "figures": time.perf_counter() - t2}
    return Verification(
        grid,
        float(stock_mm),
        targets,
        order,
        segmented,
        wcheck,
        rchecks,
        progchecks,
        {rid: [np.asarray(r, float) for r in rings] for rid, rings in regions.items()},
        tuple(notices),
        timings,
    )


def _relative(p: NcProgram, root: str | Path | None) -> NcProgram:
    if root is None or p.source == "<text>":
        return p
    try:
        return replace(p, source=Path(p.source).resolve().relative_to(Path(root).resolve()).as_posix())
    except ValueError:
        return p


def _box(regions: Mapping[str, Sequence]) -> tuple[float, float, float, float]:
    pts = np.concatenate([np.asarray(rings[0], float).reshape(-1, 2) for rings in regions.values()])
    return float(pts[:, 0].min()), float(pts[:, 0].max()), float(pts[:, 1].min()), float(pts[:, 1].max())


@dataclass
class _Runs:
    futures: dict
    transfers: dict
    patches: dict = field(default_factory=dict)


def _job(executor: Executor, grid: Grid, tips, radius, rapid, stock, part):
    win = tip_window(grid, tips, radius)
    if win is None:
        return None
    r0, r1, c0, c1 = win
    sl = (slice(r0, r1 + 1), slice(c0, c1 + 1))
    return executor.submit(
        window_job, grid, tips, radius, rapid, stock[sl], part[sl], r0, c0
    )  # views: read only


def _submit(executor: Executor, grid: Grid, progs: dict, order: tuple, stock, part) -> _Runs:
    """One job per program (the longest first, for a pool's balance), sent only the window of stock
    its ball can reach; the transfers from a program's end into the next one's lead-in here."""
    from ..executor import InlineExecutor

    futs, trans = {}, {}
    for name, p in sorted(progs.items(), key=lambda kv: -kv[1].n_moves):
        if p.n_moves:
            futs[name] = _job(executor, grid, p.tip_mm, p.radius_mm, p.rapid, stock, part)
    for prev, nxt in zip(order[:-1], order[1:], strict=True):
        a, b = progs[prev], progs[nxt]
        if not len(a.tip_mm) or not len(b.lead_in_mm):
            continue
        tips = transfer_polyline(a.tip_mm[-1], b.lead_in_mm)
        # a transfer is a few moves: here, while the pool runs the programs (not worth a window's trip)
        trans[nxt] = _job(InlineExecutor(), grid, tips, b.lead_in_radius_mm, b.lead_in_rapid, stock, part)
    return _Runs(
        {k: f for k, f in futs.items() if f is not None}, {k: f for k, f in trans.items() if f is not None}
    )


def _collect(runs: _Runs, grid: Grid, progs: dict, order: tuple, whole: str, state: _State):
    seg = state.stock.copy()
    wh = state.stock.copy()
    checks = {}
    for name, p in progs.items():
        patch, clr, node, raw = (
            runs.futures[name].result() if name in runs.futures else (None, np.zeros(0), None, np.zeros(0))
        )
        runs.patches[name] = patch
        if patch is not None:
            if name in order:
                patch.lower(seg)
            if name == whole:
                patch.lower(wh)
        t_clr = None
        if name in runs.transfers:
            tpatch, tclr, _, _ = runs.transfers[name].result()
            if tpatch is not None:
                tpatch.lower(seg)
            t_clr = float(tclr.min()) if len(tclr) and np.isfinite(tclr.min()) else None
        checks[name] = state.program_check(p, patch, clr, node, t_clr, raw)
    return seg, wh, checks


def _alone(stock: np.ndarray, own: Patch, m: RegionMask) -> np.ndarray:
    """The stock after one patch, valid on the region's window (a full-size array filled there only)."""
    mat = np.empty_like(stock)
    h, w = m.mask.shape
    win = (slice(m.row0, m.row0 + h), slice(m.col0, m.col0 + w))
    mat[win] = stock[win]
    ph, pw = own.z.shape
    r0, r1 = max(m.row0, own.row0), min(m.row0 + h, own.row0 + ph)
    c0, c1 = max(m.col0, own.col0), min(m.col0 + w, own.col0 + pw)
    if r1 > r0 and c1 > c0:
        sub = mat[r0:r1, c0:c1]
        np.minimum(sub, own.z[r0 - own.row0 : r1 - own.row0, c0 - own.col0 : c1 - own.col0], out=sub)
    return mat


@dataclass
class _State:
    """The grid's fixed arrays: fitted surface, stock, masks, per-node uncut thresholds."""

    grid: Grid
    fitted: np.ndarray
    stock: np.ndarray
    masks: dict
    part: np.ndarray
    edge: np.ndarray
    uncut_at: np.ndarray
    targets_mm: dict
    targets: Targets

    @classmethod
    def build(cls, surface, grid: Grid, regions, stock_mm: float, h: dict, targets: Targets) -> _State:
        fitted = surface.grid_derivatives(grid.xs, grid.ys, 0)["S"][..., 2].T.copy()  # [j, i]
        masks = region_masks(grid, regions)
        part = part_mask(grid, masks)
        band = targets.edge_band_mm if targets.edge_band_mm is not None else 2 * grid.cell_mm
        thr = np.full(grid.shape, np.inf)
        for rid, m in masks.items():
            w = m.window(thr)
            w[m.mask] = np.minimum(w[m.mask], targets.uncut_factor * h[rid])
        stock = fitted + float(stock_mm)
        return cls(grid, fitted, stock, masks, part, edge_band(grid, part, band), thr, h, targets)

    def figures(self, material: np.ndarray, m: RegionMask | None) -> Figures:
        if m is None:
            res = (material - self.fitted)[self.part]
            thr = self.uncut_at[self.part]
        else:
            res = m.values(material) - m.values(self.fitted)
            thr = m.values(self.uncut_at)
        a = self.grid.cell_area_mm2
        if not len(res):
            return Figures(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        up = np.maximum(res, 0.0)
        uncut = int(np.count_nonzero(res > thr))
        return Figures(
            max(0.0, float(-res.min())),
            float(np.percentile(up, 99)),
            float(up.max()),
            uncut * a,
            uncut / len(res),
            len(res) * a,
        )

    def region_check(
        self, rid: str, material: np.ndarray, own: Patch | None, program: str | None
    ) -> RegionCheck:
        m = self.masks[rid]
        f = self.figures(material, m)
        alone = None
        if own is not None:
            alone = self.figures(_alone(self.stock, own, m), m)
        t = self.targets
        fails = []
        if f.max_gouge_mm > t.gouge_mm:
            fails.append(f"{rid}: gouge {f.max_gouge_mm * 1000:.1f} µm > {t.gouge_mm * 1000:g} µm")
        if f.scallop_p99_mm > t.scallop_factor * self.targets_mm[rid]:
            fails.append(
                f"{rid}: scallop p99 {f.scallop_p99_mm:.4f} mm > {t.scallop_factor:g} x "
                f"{self.targets_mm[rid]:g} mm"
            )
        return RegionCheck(rid, self.targets_mm[rid], f, alone, program, not fails, tuple(fails))

    def program_check(self, p: NcProgram, patch: Patch | None, clr, node, t_clr, raw) -> ProgramCheck:
        gouge = 0.0
        if patch is not None:
            h, w = patch.z.shape
            win = (slice(patch.row0, patch.row0 + h), slice(patch.col0, patch.col0 + w))
            below = np.where(self.part[win], self.fitted[win] - patch.z, -np.inf)
            gouge = max(0.0, float(below.max()))
        n_rapid = int(np.count_nonzero(p.rapid))
        worst, line, xy, into = None, None, None, 0
        fin = np.isfinite(clr) if clr is not None and len(clr) else np.zeros(0, bool)
        if fin.any():
            k = int(np.argmin(np.where(fin, clr, np.inf)))
            worst, line = float(clr[k]), int(p.line[k])
            j, i = node[k]
            xy = (float(self.grid.xs[i]), float(self.grid.ys[j]))
            into = int(np.count_nonzero(clr[fin] < -_TOUCH_MM))
        if t_clr is not None and t_clr < -_TOUCH_MM:
            into += 1
        fin_raw = np.isfinite(raw) if len(raw) else np.zeros(0, bool)
        stock_clr = float(raw[fin_raw].min()) if fin_raw.any() else None
        return ProgramCheck(
            p.name,
            p.source,
            dict(p.tools_mm),
            p.n_moves,
            n_rapid,
            gouge,
            worst,
            line,
            xy,
            into,
            t_clr,
            stock_clr,
        )

    def run_check(self, material: np.ndarray, progs: list, rchecks: dict, *, transfers: bool) -> RunCheck:
        f = self.figures(material, None)
        res = material - self.fitted
        edge_uncut = float(np.count_nonzero(self.edge & (res > self.uncut_at)) * self.grid.cell_area_mm2)
        clr = [c.min_rapid_clearance_mm for c in progs if c.min_rapid_clearance_mm is not None]
        if transfers:
            clr += [c.transfer_in_clearance_mm for c in progs if c.transfer_in_clearance_mm is not None]
        least = min(clr) if clr else None
        into = sum(c.rapids_into_stock for c in progs)
        t = self.targets
        fails = [s for r in rchecks.values() for s in r.failures]
        if f.uncut_fraction > t.uncut_fraction_max:
            fails.append(f"uncut {f.uncut_fraction:.3%} of the part > {t.uncut_fraction_max:.1%}")
        if edge_uncut > 0:
            fails.append(f"{edge_uncut:.3g} mm² uncut along the part's edges")
        if least is not None and least < t.rapid_clearance_mm - _TOUCH_MM:
            fails.append(
                f"a rapid passes {least:.3f} mm from the unmachined stock ({into} rapid(s) through it)"
            )
        resid = np.where(self.part, res, np.nan).astype(np.float32)
        return RunCheck(f, edge_uncut, least, into, not fails, tuple(fails), resid)
