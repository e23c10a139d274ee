"""What the report's plots are drawn from: :class:`PlotData` (no OCP, no matplotlib).

Gathered by :mod:`freeseg_cad.report` from the typed manifest (:class:`~freeseg_cad.manifest.Manifest`)
and the per-point values, taken from the result when the writer has it (:func:`data_from_result`)
or read back from ``points.csv`` (:func:`data_from_csv`); drawn by :mod:`freeseg_cad.plots`. Both
of those import this module and neither imports the other's names for typing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .constants import KIND_COLOURS, KINDS
from .manifest import Manifest
from .points_csv import _decode, _read_table

__all__ = ["PlotData", "as_manifest", "data_from_result", "data_from_csv", "PLOTTED_COLUMNS"]

#: The columns of points.csv the plots draw (a rebuild reads only these).
PLOTTED_COLUMNS = ("u", "v", "z", "K", "H", "z_fit", "kind", "region")


def as_manifest(m: Manifest | dict, where: str = "manifest") -> Manifest:
    """A :class:`Manifest` as it is, a manifest dict checked by :meth:`Manifest.from_json`."""
    return m if isinstance(m, Manifest) else Manifest.from_json(m, where)


@dataclass(frozen=True, eq=False)
class PlotData:
    """What the plots are drawn from (:func:`freeseg_cad.plots.write_plots`).

    Attributes
    ----------
    manifest : Manifest
        The typed manifest; ``regions``, ``segmentation``, ``classification`` and ``comparison``
        are read.
    u, v : (n,) float
        Parameters of every point, mm.
    kind_code : (n,) int
        Index into :data:`~freeseg_cad.constants.KINDS`, -1 for an unknown kind.
    region_code : (n,) int
        Index into ``manifest.regions``, -1 for none.
    columns : dict of (n,) float
        ``K`` (1/mm²), ``H`` (1/mm), ``z`` (mm) and ``z_fit`` (mm) when known.
    grid : GridLayout or None
        The regular grid of (u, v) (:func:`freeseg_cad.fit.detect_grid`), None when scattered.
    colours : dict
        Kind name -> RGB in [0, 1].
    """

    manifest: Manifest
    u: np.ndarray
    v: np.ndarray
    kind_code: np.ndarray
    region_code: np.ndarray
    columns: dict
    grid: object | None
    colours: dict
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def regions(self) -> tuple:
        """The manifest's :class:`~freeseg_cad.manifest.RegionRecord` entries, in order."""
        return self.manifest.regions

    @property
    def n(self) -> int:
        return len(self.u)

    def segmentation(self) -> dict:
        return self.manifest.segmentation or {}

    def region_centroid(self, i: int) -> tuple[float, float] | None:
        """Region ``i``'s ``centroid_uv`` from the manifest, else the mean (u, v) of its points
        (None for a region without points), mm."""
        c = self.regions[i].centroid_uv
        if len(c) == 2 and all(isinstance(x, (int, float)) for x in c):
            return float(c[0]), float(c[1])
        if "centroids" not in self._cache:  # every region's mean (u, v) at once
            m = self.region_code >= 0
            k = len(self.regions)
            cnt = np.bincount(self.region_code[m], minlength=k).astype(float)
            su = np.bincount(self.region_code[m], self.u[m], minlength=k)
            sv = np.bincount(self.region_code[m], self.v[m], minlength=k)
            with np.errstate(invalid="ignore", divide="ignore"):
                self._cache["centroids"] = (su / cnt, sv / cnt, cnt)
        su, sv, cnt = self._cache["centroids"]
        return None if cnt[i] == 0 else (float(su[i]), float(sv[i]))

    def outlines(self, i: int) -> list[np.ndarray] | None:
        """Region ``i``'s rings ((m, 2) mm, outer first), None when the manifest has none."""
        try:
            out = [np.asarray(r, float).reshape(-1, 2) for r in self.regions[i].outline_uv]
        except (TypeError, ValueError):
            return None
        return out or None


def _lookup(positions: dict):
    """names -> (k,) int64 array of ``positions[name]``, -1 for a name not in it."""
    return lambda names: np.array([positions.get(str(s), -1) for s in names], dtype=np.int64)


def _region_lookup(man: Manifest):
    return _lookup({r.id: i for i, r in enumerate(man.regions)})


def data_from_result(manifest: Manifest, res) -> PlotData:
    """The plot data straight from a SegmentationResult (its kind codes and regions, its grid)."""
    seg = res.segmentation
    n = res.cloud.n
    if seg is not None and len(seg.regions):
        lut = np.append(_region_lookup(manifest)([r.id for r in seg.regions]), -1)  # index -1 -> -1
        region_code = lut[np.asarray(seg.point_region, dtype=np.int64)]
    else:
        region_code = np.full(n, -1, dtype=np.int64)
    uv = res.fit.uv
    if hasattr(res.fit, "grid"):  # the fit's own detect_grid of the points' (x, y) = (u, v)
        grid = res.fit.grid
    else:
        from .fit import detect_grid

        grid = detect_grid(uv)
    c = res.curvature
    return PlotData(
        manifest=manifest,
        u=uv[:, 0],
        v=uv[:, 1],
        kind_code=np.asarray(res.kinds, dtype=np.int64),
        region_code=region_code,
        columns={"K": c.K, "H": c.H, "z": res.cloud.points[:, 2], "z_fit": res.fit.z_fit},
        grid=grid,
        colours=dict(KIND_COLOURS),
    )


def data_from_csv(manifest: Manifest, path: Path) -> PlotData:
    """The plot data from points.csv (only :data:`PLOTTED_COLUMNS` are read).

    Raises
    ------
    InputError
        points.csv missing, without a needed column, or with a value that is not a number (the
        message names the line).
    """
    from .fit import detect_grid

    numeric, text = _read_table(Path(path), PLOTTED_COLUMNS)
    u, v = numeric["u"], numeric["v"]
    kinds = _lookup({k: i for i, k in enumerate(KINDS)})
    return PlotData(
        manifest=manifest,
        u=u,
        v=v,
        kind_code=_decode(text["kind"], kinds).astype(np.int64),
        region_code=_decode(text["region"], _region_lookup(manifest)).astype(np.int64),
        columns={k: numeric[k] for k in ("K", "H", "z", "z_fit") if k in numeric},
        grid=detect_grid(np.column_stack([u, v])),
        colours=dict(KIND_COLOURS),
    )
