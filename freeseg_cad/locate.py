"""Which region holds a point: a small picklable object the stages hand to each other.

A :class:`Locator` answers ``locator(xy) -> region index`` for any (k, 2) array of (x, y) = (u, v)
points: the region of the nearest Voronoi site (every region is a union of Voronoi cells, clipped to
the part's outline), and -1 for points outside the outline (when there is one). Where the outline
cuts one union of cells into pieces, each piece is a region of its own: points there are told apart
by the pieces' polygons. It holds only arrays and shapely polygons, so it pickles to worker
processes; the k-d tree is rebuilt on first use there.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = ["Locator"]


@dataclass(frozen=True, eq=False)
class Locator:
    """Region of arbitrary (u, v) points.

    Attributes
    ----------
    sites_uv : (m, 2) float
        Voronoi sites, mm.
    site_region : (m,) int
        Region index of each site's cells, ``0 .. r - 1``; ``-1`` where its cells lie outside the
        outline; ``-2 - j`` where they form the pieces ``pieces[j]``.
    outline : shapely.Polygon or None
        The part's xy outline (holes included); points outside it get -1. None: the whole plane
        belongs to the regions (the partition covers the domain box).
    pieces : tuple of (regions (k,) int, polygons tuple)
        Regions made of the same cells, split by the outline, and their polygons.
    """

    sites_uv: np.ndarray
    site_region: np.ndarray
    outline: object | None = None
    pieces: tuple = ()

    def __post_init__(self) -> None:
        s = np.asarray(self.sites_uv, float)
        r = np.asarray(self.site_region)
        if s.ndim != 2 or s.shape[1] != 2 or r.shape != (len(s),) or len(s) == 0:
            raise ValueError(
                f"sites_uv must be (m, 2) with m >= 1 and site_region (m,), got {s.shape}, {r.shape}"
            )
        object.__setattr__(self, "sites_uv", s)
        object.__setattr__(self, "site_region", r.astype(np.int64))

    @property
    def n_regions(self) -> int:
        top = [int(self.site_region.max())] + [int(np.max(idx)) for idx, _ in self.pieces]
        return max(top) + 1

    @functools.cached_property
    def _tree(self):
        from scipy.spatial import cKDTree

        return cKDTree(self.sites_uv)

    def __getstate__(self) -> dict:  # the tree is rebuilt where it is used
        d = dict(self.__dict__)
        d.pop("_tree", None)
        return d

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def __call__(self, xy) -> np.ndarray:
        """Region index of each point, (k,) int64; -1 outside the outline.

        Parameters
        ----------
        xy : (k, 2) float
            (u, v) = (x, y), mm.
        """
        xy = np.asarray(xy, float).reshape(-1, 2)
        _, near = self._tree.query(xy, workers=-1)
        out = self.site_region[near]
        if not len(xy) or (self.outline is None and not self.pieces):
            return out
        import shapely

        for j, (idx, polys) in enumerate(self.pieces):
            sel = np.flatnonzero(out == -2 - j)
            if not len(sel):
                continue
            pts = shapely.points(xy[sel])
            dist = np.stack([shapely.distance(p, pts) for p in polys])  # 0 inside or on a piece
            out[sel] = np.asarray(idx)[np.argmin(dist, axis=0)]
        if self.outline is not None:
            out = np.where(shapely.intersects_xy(self.outline, xy[:, 0], xy[:, 1]), out, -1)
        return out
