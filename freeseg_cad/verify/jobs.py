"""The jobs an executor runs: one polyline's swept envelope and its rapids' clearance.

Module-level functions with picklable arguments (numpy arrays, :class:`~freeseg_cad.verify.zmap.Grid`),
so they run inline, in a process pool or on a Dask cluster alike.
"""

from __future__ import annotations

import numpy as np

from .zmap import (
    Grid,
    Patch,
    capsule_pieces,
    chain_pieces,
    envelope,
    min_clearance,
)

__all__ = ["sweep_job", "window_job", "tip_window"]


def sweep_job(
    grid: Grid,
    tips: np.ndarray,
    radius: np.ndarray,
    rapid: np.ndarray,
    stock: np.ndarray | None,
    part: np.ndarray | None = None,
):
    """One polyline's material envelope and its rapids' clearance (a job for an executor).

    Parameters
    ----------
    grid : Grid
    tips : (n, 3) float
        Tool tips, mm.
    radius : (n - 1,) float
        Ball radius per move, mm.
    rapid : (n - 1,) bool
        The moves whose clearance is wanted (G0).
    stock : (ny, nx) float or None
        The unmachined stock, mm; None: no clearances.
    part : (ny, nx) bool, optional
        Where there is material (default everywhere).

    Returns
    -------
    patch : Patch or None
        The material left by this polyline alone: ``min(stock, envelope)`` (the envelope itself when
        ``stock`` is None) on the window it reaches.
    clearance : (n - 1,) float
        Per checked rapid, its capsule's least height above the unmachined stock; where that is
        negative, above the material this polyline's earlier moves have left (material removed by
        earlier programs is not counted: conservative). A rapid straight up is not checked: its
        ball rises out of where the ball already was and cannot meet material. +inf elsewhere.
    node : (n - 1, 2) int
        ``(j, i)`` of that least height (-1 where none).
    stock_clearance : (n - 1,) float
        The same against the unmachined stock alone (issue 11's rule for traverses).
    """
    tips = np.asarray(tips, float)
    radius = np.asarray(radius, float)
    m = max(len(tips) - 1, 0)
    clr, node = np.full(m, np.inf), np.full((m, 2), -1, np.int64)
    patch = envelope(grid, chain_pieces(tips, radius))
    if patch is not None and stock is not None:
        patch.lower_from(stock)
    if stock is None or not m:
        return patch, clr, node, clr.copy()
    d = np.diff(tips, axis=0)
    check = np.asarray(rapid, bool) & ~((d[:, 0] == 0) & (d[:, 1] == 0) & (d[:, 2] > 0))
    sel = np.nonzero(check)[0]
    if not len(sel):
        return patch, clr, node, clr.copy()
    clr, node = _least_clearances(grid, tips, radius, sel, stock, part, m)
    raw = clr.copy()
    low = np.nonzero(check & (clr < 0))[0]
    if len(low):
        cur, done = stock.copy(), 0
        for k in low:
            if k > done:
                _lower(grid, cur, tips[done : k + 1], radius[done:k])
                done = k
            pk = capsule_pieces(tips[k : k + 1], tips[k + 1 : k + 2], radius[k : k + 1], owner=np.array([k]))
            c, n = min_clearance(grid, pk, cur, m, where=part)
            clr[k], node[k] = c[k], n[k]
    return patch, clr, node, raw


def _least_clearances(grid: Grid, tips, radius, sel, stock, part, m):
    """Exact clearances above ``stock`` of the rapids ``sel`` that could touch it or be the least.

    A rapid's ball never dips below its lowest tip, so ``min tip z - the highest stock near it`` (on
    blocks of 16 x 16 nodes) bounds its clearance from below: rapids are evaluated exactly from
    the lowest bound up, every one whose bound is under 0 or under the least clearance found; the
    others keep +inf (they clear the stock by more than the least).
    """
    clr, node = np.full(m, np.inf), np.full((m, 2), -1, np.int64)
    lb = np.minimum(tips[:-1][sel, 2], tips[1:][sel, 2]) - _local_max(grid, stock, part, tips, radius, sel)
    order = np.argsort(lb)
    best, start = np.inf, 0
    while start < len(order):
        stop = max(start + 32, int(np.searchsorted(lb[order], min(best, 0.0), side="right")))
        batch = sel[order[start:stop]]
        pcs = capsule_pieces(tips[:-1][batch], tips[1:][batch], radius[batch], owner=batch)
        c, n = min_clearance(grid, pcs, stock, m, where=part)
        clr[batch], node[batch] = c[batch], n[batch]
        best = min(best, float(c[batch].min()))
        start = stop
        if start < len(order) and lb[order[start]] >= best:
            break
    return clr, node


_BLOCK = 16


def _local_max(grid: Grid, stock, part, tips, radius, sel) -> np.ndarray:
    """Per rapid in ``sel``, the highest stock (on the part) over blocks covering its ball's xy box."""
    b = _BLOCK
    ny, nx = stock.shape
    hi = np.where(part, stock, -np.inf) if part is not None else stock
    pad = np.pad(hi, ((0, (-ny) % b), (0, (-nx) % b)), constant_values=-np.inf)
    blocks = pad.reshape(pad.shape[0] // b, b, pad.shape[1] // b, b).max(axis=(1, 3))
    p0, p1, r = tips[:-1][sel], tips[1:][sel], radius[sel]
    x0, x1 = np.minimum(p0[:, 0], p1[:, 0]) - r, np.maximum(p0[:, 0], p1[:, 0]) + r
    y0, y1 = np.minimum(p0[:, 1], p1[:, 1]) - r, np.maximum(p0[:, 1], p1[:, 1]) + r
    bh, bw = blocks.shape
    i0 = np.clip(np.floor((x0 - grid.x0) / grid.dx / b), 0, bw - 1).astype(int)
    i1 = np.clip(np.floor((x1 - grid.x0) / grid.dx / b), 0, bw - 1).astype(int)
    j0 = np.clip(np.floor((y0 - grid.y0) / grid.dy / b), 0, bh - 1).astype(int)
    j1 = np.clip(np.floor((y1 - grid.y0) / grid.dy / b), 0, bh - 1).astype(int)
    w, h = i1 - i0 + 1, j1 - j0 + 1
    cnt = w * h
    rep = np.repeat(np.arange(len(sel)), cnt)
    off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    vals = blocks[j0[rep] + off // w[rep], i0[rep] + off % w[rep]]
    return np.maximum.reduceat(vals, np.cumsum(cnt) - cnt) if len(vals) else np.full(len(sel), -np.inf)


def _lower(grid: Grid, cur: np.ndarray, tips: np.ndarray, radius: np.ndarray) -> None:
    patch = envelope(grid, chain_pieces(tips, radius))
    if patch is not None:
        patch.lower(cur)


def window_job(
    grid: Grid,
    tips: np.ndarray,
    radius: np.ndarray,
    rapid: np.ndarray,
    stock: np.ndarray,
    part: np.ndarray,
    row0: int,
    col0: int,
):
    """:func:`sweep_job` on the window ``[row0:, col0:]`` of ``grid`` that ``stock`` and ``part``
    cover (what a worker is sent), with the results in ``grid``'s node numbers."""
    h, w = stock.shape
    sub = Grid(grid.x0 + col0 * grid.dx, grid.y0 + row0 * grid.dy, grid.dx, grid.dy, w, h)
    patch, clr, node, raw = sweep_job(sub, tips, radius, rapid, stock, part)
    if patch is not None:
        patch = Patch(patch.row0 + row0, patch.col0 + col0, patch.z)
    node = np.where(node >= 0, node + np.array([row0, col0]), -1)
    return patch, clr, node, raw


def tip_window(grid: Grid, tips: np.ndarray, radius: np.ndarray) -> tuple[int, int, int, int] | None:
    """The nodes within the largest ball's reach of the polyline's xy box (rows, columns; inclusive)."""
    r = float(np.max(radius)) + 2 * grid.cell_mm
    x0, y0 = tips[:, 0].min() - r, tips[:, 1].min() - r
    x1, y1 = tips[:, 0].max() + r, tips[:, 1].max() + r
    c0, c1 = (
        max(int(np.floor((x0 - grid.x0) / grid.dx)), 0),
        min(int(np.ceil((x1 - grid.x0) / grid.dx)), grid.nx - 1),
    )
    r0, r1 = (
        max(int(np.floor((y0 - grid.y0) / grid.dy)), 0),
        min(int(np.ceil((y1 - grid.y0) / grid.dy)), grid.ny - 1),
    )
    return None if c1 < c0 or r1 < r0 else (r0, r1, c0, c1)
