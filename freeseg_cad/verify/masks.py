"""Which grid nodes lie in which region: the regions' xy polygons rasterised with shapely.

Each region's polygon (outer ring, then holes; closed, boundary included) is cut by the grid's
rows (one ``LineString`` per row, intersected in one vectorised shapely call); the pieces of each
row are the spans of nodes inside. A node on a shared boundary belongs to both neighbours, and the
nodes on the part's own edges belong to the part: the figures along the edges are what the edge
check is about.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .zmap import Grid

__all__ = ["RegionMask", "region_masks", "part_mask", "edge_band"]

_TOL_MM = 1e-6  # the manifest's outlines are rounded to 1e-6 mm


@dataclass(frozen=True)
class RegionMask:
    """The nodes of one region: ``mask`` on the window ``[row0:row0 + h, col0:col0 + w]``."""

    row0: int
    col0: int
    mask: np.ndarray

    def window(self, full: np.ndarray) -> np.ndarray:
        h, w = self.mask.shape
        return full[self.row0 : self.row0 + h, self.col0 : self.col0 + w]

    def values(self, full: np.ndarray) -> np.ndarray:
        """The region's nodes' values of a full-grid array, (n,)."""
        return self.window(full)[self.mask]

    @property
    def n_nodes(self) -> int:
        return int(self.mask.sum())


def _polygon(name: str, rings: Sequence):
    import shapely

    try:
        rs = [np.asarray(r, float).reshape(-1, 2) for r in rings]
        poly = shapely.Polygon(rs[0], rs[1:])
    except (ValueError, IndexError, TypeError) as exc:
        raise InputError(f"region {name}: its outline is not a list of [x, y] rings ({exc})") from exc
    if poly.is_empty or poly.area <= 0:
        raise InputError(f"region {name}: its outline encloses no area")
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    return poly


def _mask(grid: Grid, name: str, rings: Sequence) -> RegionMask:
    import shapely

    poly = _polygon(name, rings)
    x0, y0, x1, y1 = poly.bounds
    j0 = max(int(np.ceil((y0 - grid.y0) / grid.dy - 1e-6)), 0)
    j1 = min(int(np.floor((y1 - grid.y0) / grid.dy + 1e-6)), grid.ny - 1)
    i0 = max(int(np.ceil((x0 - grid.x0) / grid.dx - 1e-6)), 0)
    i1 = min(int(np.floor((x1 - grid.x0) / grid.dx + 1e-6)), grid.nx - 1)
    if j1 < j0 or i1 < i0:
        return RegionMask(0, 0, np.zeros((0, 0), bool))
    ys = grid.ys[j0 : j1 + 1]
    ys = np.clip(ys, y0, y1)  # a row a rounding error off the polygon's top or bottom edge is on it
    pts = np.stack(
        [
            np.column_stack([np.full(len(ys), x0 - 1.0), ys]),
            np.column_stack([np.full(len(ys), x1 + 1.0), ys]),
        ],
        axis=1,
    )
    rows = shapely.multilinestrings(pts)  # one overlay of all rows with the polygon (not one per row)
    parts = shapely.get_parts(shapely.intersection(rows, poly))
    b = shapely.bounds(parts)
    ok = np.isfinite(b).all(axis=1)
    b = b[ok]
    row = np.rint((b[:, 1] - grid.y0) / grid.dy).astype(np.int64) - j0
    h, w = j1 - j0 + 1, i1 - i0 + 1
    lo = np.ceil((b[:, 0] - _TOL_MM - grid.x0) / grid.dx - 1e-9).astype(np.int64) - i0
    hi = np.floor((b[:, 2] + _TOL_MM - grid.x0) / grid.dx + 1e-9).astype(np.int64) - i0
    lo, hi = np.clip(lo, 0, w), np.clip(hi, -1, w - 1)
    keep = hi >= lo
    diff = np.zeros((h, w + 1), np.int32)
    np.add.at(diff, (row[keep], lo[keep]), 1)
    np.add.at(diff, (row[keep], hi[keep] + 1), -1)
    return RegionMask(j0, i0, np.cumsum(diff[:, :w], axis=1) > 0)


def region_masks(grid: Grid, regions: Mapping[str, Sequence]) -> dict[str, RegionMask]:
    """Rasterise each region's polygon on the grid's nodes.

    Parameters
    ----------
    grid : Grid
    regions : mapping of str -> sequence of (m, 2) rings
        Region id -> outer ring then holes, xy mm (the manifest's ``outline_uv``).

    Returns
    -------
    dict of str -> RegionMask
    """
    return {name: _mask(grid, name, rings) for name, rings in regions.items()}


def part_mask(grid: Grid, masks: Mapping[str, RegionMask]) -> np.ndarray:
    """(ny, nx) bool: the nodes in any region."""
    out = np.zeros(grid.shape, bool)
    for m in masks.values():
        m.window(out)[...] |= m.mask
    return out


def edge_band(grid: Grid, part: np.ndarray, band_mm: float) -> np.ndarray:
    """(ny, nx) bool: the part's nodes within ``band_mm`` plus one node spacing of a node outside it
    (the grid's border counts as outside): the outermost rows of nodes along the outline."""
    from scipy.ndimage import binary_erosion

    d = min(grid.dx, grid.dy)
    r = (band_mm + d * (1 + 1e-9)) / np.array([grid.dy, grid.dx])
    ky, kx = int(np.floor(r[0])), int(np.floor(r[1]))
    yy, xx = np.mgrid[-ky : ky + 1, -kx : kx + 1]
    disk = (yy * grid.dy) ** 2 + (xx * grid.dx) ** 2 <= (band_mm + d * (1 + 1e-9)) ** 2
    inner = binary_erosion(part, structure=disk, border_value=0)
    return part & ~inner
