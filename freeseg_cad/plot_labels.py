"""Region labels on the report's maps that never overlap (no OCP, no matplotlib).

:func:`place_labels` works on the map's raster of region indices: a label goes where its whole box
lies inside its own region (the region's centroid when the box fits there and is well inside,
else the region's deepest spot that holds the box); a region too small or too thin for its label
gets it beside it, at the nearest free place, on a leader line from the region's deepest point.
No two label boxes overlap, and no box covers a region that is labelled on a leader line.
:func:`short_label` gives the numbered labels the maps use when regions are many (``R07`` -> ``7``;
the report's tables give the ids).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

__all__ = ["LabelPlacement", "place_labels", "short_label", "box_sums"]


@dataclass(frozen=True)
class LabelPlacement:
    """Where one region's label goes (mm, in the map's (u, v)).

    Attributes
    ----------
    region : int
        Index of the region.
    at : (2,) float
        The label's centre.
    box : (4,) float
        ``(u0, u1, v0, v1)`` of the label's box, as reserved on the raster (whole cells).
    anchor : (2,) float
        A point of the region: the leader line's end (``at`` itself when inside).
    leader : bool
        True when the label stands outside its region on a leader line.
    """

    region: int
    at: tuple[float, float]
    box: tuple[float, float, float, float]
    anchor: tuple[float, float]
    leader: bool


def short_label(region_id: str) -> str:
    """``"R07"`` -> ``"7"``, ``"R112"`` -> ``"112"``; an id of another form unchanged."""
    m = re.fullmatch(r"R0*(\d+)", region_id)
    return m.group(1) if m else region_id


def box_sums(mask: np.ndarray, hh: int, hw: int) -> np.ndarray:
    """Per cell, the sum of ``mask`` over the (2 hh + 1) x (2 hw + 1) box centred there (cells
    beyond the raster count 0); same shape as ``mask``. A summed-area table, O(cells)."""
    ny, nx = mask.shape
    H, W = 2 * hh + 1, 2 * hw + 1
    p = np.pad(mask.astype(np.int64), ((hh, hh), (hw, hw)))
    s = np.zeros((p.shape[0] + 1, p.shape[1] + 1), np.int64)
    s[1:, 1:] = p.cumsum(0).cumsum(1)
    return s[H : H + ny, W : W + nx] - s[:ny, W : W + nx] - s[H : H + ny, :nx] + s[:ny, :nx]


def _depth(lab: np.ndarray) -> np.ndarray:
    """Distance (cells) of every cell from the nearest cell of another label or the raster's border."""
    from scipy.ndimage import distance_transform_edt

    edge = np.zeros(lab.shape, bool)
    dh, dv = lab[:, :-1] != lab[:, 1:], lab[:-1, :] != lab[1:, :]
    edge[:, :-1] |= dh
    edge[:, 1:] |= dh
    edge[:-1, :] |= dv
    edge[1:, :] |= dv
    edge[[0, -1], :] = edge[:, [0, -1]] = True
    return distance_transform_edt(~edge)


@dataclass
class _Grid:
    """The raster's geometry: cell (row, col) <-> (u, v) mm, and the reserved cells."""

    lab: np.ndarray
    extent: tuple[float, float, float, float]
    taken: np.ndarray

    @property
    def du(self) -> float:
        return (self.extent[1] - self.extent[0]) / self.lab.shape[1]

    @property
    def dv(self) -> float:
        return (self.extent[3] - self.extent[2]) / self.lab.shape[0]

    def uv(self, row: int, col: int) -> tuple[float, float]:
        return self.extent[0] + (col + 0.5) * self.du, self.extent[2] + (row + 0.5) * self.dv

    def cell(self, uv) -> tuple[int, int]:
        ny, nx = self.lab.shape
        col = min(max(int((uv[0] - self.extent[0]) / self.du), 0), nx - 1)
        row = min(max(int((uv[1] - self.extent[2]) / self.dv), 0), ny - 1)
        return row, col

    def take(self, row: int, col: int, hh: int, hw: int) -> tuple[float, float, float, float]:
        self.taken[max(row - hh, 0) : row + hh + 1, max(col - hw, 0) : col + hw + 1] = True
        u0, v0 = self.extent[0] + (col - hw) * self.du, self.extent[2] + (row - hh) * self.dv
        return u0, u0 + (2 * hw + 1) * self.du, v0, v0 + (2 * hh + 1) * self.dv


def _inside(g: _Grid, depth: np.ndarray, i: int, hh: int, hw: int, preferred) -> tuple[int, int] | None:
    """The cell where region ``i``'s box fits wholly inside it: ``preferred`` if it fits there well
    inside, else the deepest cell where it fits; None if it fits nowhere."""
    rows, cols = np.nonzero(g.lab == i)
    if not len(rows):
        return None
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    crop = g.lab[r0:r1, c0:c1] == i
    fits = (box_sums(crop, hh, hw) == (2 * hh + 1) * (2 * hw + 1)) & crop
    if not fits.any():
        return None
    d = np.where(fits, depth[r0:r1, c0:c1], -1.0)
    if preferred is not None:
        pr, pc = g.cell(preferred)
        if r0 <= pr < r1 and c0 <= pc < c1 and fits[pr - r0, pc - c0]:
            if d[pr - r0, pc - c0] >= min(0.5 * d.max(), math.hypot(hh, hw) + 2.0):
                return pr, pc
    k = int(np.argmax(d))
    return r0 + k // d.shape[1], c0 + k % d.shape[1]


def _beside(g: _Grid, anchor: tuple[int, int], hh: int, hw: int, reach: float) -> tuple[int, int] | None:
    """The free cell nearest to ``anchor`` (at least the box's half-diagonal + 1.5 cells away, at most
    ``reach`` cells) where the whole box lies on the raster and on no reserved cell."""
    ny, nx = g.lab.shape
    ar, ac = anchor
    R = int(math.ceil(reach))
    r0, r1 = max(ar - R, hh), min(ar + R + 1, ny - hh)
    c0, c1 = max(ac - R, hw), min(ac + R + 1, nx - hw)
    if r0 >= r1 or c0 >= c1:
        return None
    free = box_sums(g.taken, hh, hw)[r0:r1, c0:c1] == 0
    rr, cc = np.meshgrid(np.arange(r0, r1) - ar, np.arange(c0, c1) - ac, indexing="ij")
    dist = np.hypot(rr, cc)
    ok = free & (dist >= math.hypot(hh, hw) + 1.5) & (dist <= reach)
    if not ok.any():
        return None
    k = int(np.argmin(np.where(ok, dist, np.inf)))
    return r0 + k // ok.shape[1], c0 + k % ok.shape[1]


def place_labels(
    lab: np.ndarray, extent, sizes_mm, *, preferred=None, reach_cells: float | None = None
) -> list[LabelPlacement | None]:
    """Place every region's label without overlaps.

    Parameters
    ----------
    lab : (ny, nx) int
        Region index per raster cell (row 0 at v min), -1 for none.
    extent : (u0, u1, v0, v1)
        What the raster covers, mm.
    sizes_mm : sequence of (width, height)
        Each region's label box, mm.
    preferred : sequence of (u, v) or None, optional
        Where each label would best go (the regions' centroids), mm.
    reach_cells : float, optional
        How far (cells) a leader line may run; default a fifth of the raster's larger side, at least
        eight box heights.

    Returns
    -------
    list of LabelPlacement or None
        One per region, None for a region with no cell on the raster or no free place in reach.
    """
    lab = np.asarray(lab)
    g = _Grid(lab, tuple(float(e) for e in extent), np.zeros(lab.shape, bool))
    depth = _depth(lab)
    halves = [
        (max(int(math.ceil(h / g.dv / 2.0 - 0.5)), 0), max(int(math.ceil(w / g.du / 2.0 - 0.5)), 0))
        for w, h in sizes_mm
    ]
    out: list[LabelPlacement | None] = [None] * len(halves)
    outside = []
    for i, (hh, hw) in enumerate(halves):
        cell = _inside(g, depth, i, hh, hw, None if preferred is None else preferred[i])
        if cell is None:
            outside.append(i)
            continue
        box = g.take(*cell, hh, hw)
        at = g.uv(*cell)
        out[i] = LabelPlacement(i, at, box, at, False)
    anchors = {}
    for i in outside:  # the deepest cell of each region left: kept free of other labels' boxes
        m = np.nonzero((lab == i).ravel())[0]
        if len(m):
            k = int(m[np.argmax(depth.ravel()[m])])
            anchors[i] = (k // lab.shape[1], k % lab.shape[1])
            g.taken[anchors[i]] = True
    for i in outside:
        if i not in anchors:
            continue
        hh, hw = halves[i]
        reach = reach_cells or max(0.2 * max(lab.shape), 8.0 * (2 * hh + 1))
        cell = _beside(g, anchors[i], hh, hw, reach)
        if cell is not None:
            out[i] = LabelPlacement(i, g.uv(*cell), g.take(*cell, hh, hw), g.uv(*anchors[i]), True)
    return out
