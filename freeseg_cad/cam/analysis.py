"""The planner's analysis grid, the step-over a ball needs at each of its points, and rest material.

:class:`Analysis` samples the fitted surface on a regular grid of cell centres (heights, first and
second derivatives, the largest principal curvature ``k1`` from :mod:`freeseg_cad.curvature`) with
each cell's region (``-1`` outside the part). Everything the planner decides before tool paths
exist (the tool, the raster direction and spacing per region, the baselines' choices, the rest
areas) is read off this grid.

Rest material (:func:`ball_residual`): a ball of radius ``R`` run over a height field everywhere it
can go leaves the grey-scale *closing* of the field with the ball: the lowest surface the ball's
underside sweeps, ``g(q) = min_p max_r [f(r) + s(r - p)] - s(q - p)`` with the spherical cap
``s(d) = sqrt(R^2 - |d|^2) - R`` (a dilation, then an erosion, :mod:`scipy.ndimage`). ``g - f`` is
the material the ball cannot reach, independent of the raster (the scallop comes on top): the rest
areas' figures when a region's smallest ball is larger than its tightest concave radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..curvature import curvature_from_derivatives
from ..surface import BSplineSurface
from .formulas import cross_curvature, stepover_mm

__all__ = [
    "Analysis",
    "analyse_surface",
    "call_locate",
    "stepover_map",
    "ball_tips",
    "ball_residual",
    "RestMap",
    "rest_map",
]


def call_locate(locate, xy: np.ndarray, n_regions: int) -> np.ndarray:
    """``locate(xy)`` checked: (k,) integers in ``-1 .. n_regions - 1`` (-1: outside the part)."""
    out = np.asarray(locate(xy))
    if out.shape != (len(xy),) or not np.issubdtype(out.dtype, np.integer):
        raise ValueError(f"locate must return ({len(xy)},) integers, got {out.shape} {out.dtype}")
    if len(out) and (out.min() < -1 or out.max() >= n_regions):
        raise ValueError(f"locate returned region indices outside -1..{n_regions - 1}")
    return out


@dataclass(frozen=True)
class Analysis:
    """The surface on a grid of cell centres.

    Attributes
    ----------
    xs, ys : (nx,), (ny,) float
        Cell centres, mm.
    px, py : float
        Cell size, mm.
    labels : (nx, ny) int
        Region index per cell, -1 outside the part.
    z, fx, fy, fxx, fxy, fyy : (nx, ny) float
        Height and partial derivatives of ``z = f(x, y)``.
    k1 : (nx, ny) float
        Largest principal curvature (positive concave, upward normal), 1/mm.
    domain : (x0, x1, y0, y1)
    """

    xs: np.ndarray
    ys: np.ndarray
    px: float
    py: float
    labels: np.ndarray
    z: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    fxx: np.ndarray
    fxy: np.ndarray
    fyy: np.ndarray
    k1: np.ndarray
    domain: tuple[float, float, float, float]

    @property
    def cell_mm2(self) -> float:
        return self.px * self.py

    @property
    def inside(self) -> np.ndarray:
        return self.labels >= 0

    @property
    def max_slope(self) -> float:
        """Steepest ``|grad f|`` inside the part."""
        g = np.hypot(self.fx, self.fy)[self.inside]
        return float(g.max(initial=0.0))

    def index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x0, _, y0, _ = self.domain
        xy = np.asarray(xy, float).reshape(-1, 2)
        i = np.clip(((xy[:, 0] - x0) / self.px).astype(np.int64), 0, len(self.xs) - 1)
        j = np.clip(((xy[:, 1] - y0) / self.py).astype(np.int64), 0, len(self.ys) - 1)
        return i, j

    def lookup(self, xy: np.ndarray) -> np.ndarray:
        """Region of the cell holding each point (the grid's approximation of ``locate``)."""
        i, j = self.index(xy)
        return self.labels[i, j]

    def height(self, xy: np.ndarray) -> np.ndarray:
        i, j = self.index(xy)
        return self.z[i, j]

    def derivs(self, sel: np.ndarray) -> tuple[np.ndarray, ...]:
        return self.fx[sel], self.fy[sel], self.fxx[sel], self.fxy[sel], self.fyy[sel]


def analyse_surface(surface: BSplineSurface, locate, n_regions: int, pitch_mm: float) -> Analysis:
    """Sample the surface and the regions on a grid of about ``pitch_mm``."""
    x0, x1, y0, y1 = surface.domain
    nx = max(4, int(math.ceil((x1 - x0) / pitch_mm)))
    ny = max(4, int(math.ceil((y1 - y0) / pitch_mm)))
    px, py = (x1 - x0) / nx, (y1 - y0) / ny
    xs = x0 + (np.arange(nx) + 0.5) * px
    ys = y0 + (np.arange(ny) + 0.5) * py
    d = surface.grid_derivatives(xs, ys, 2)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    labels = call_locate(locate, np.column_stack([X.ravel(), Y.ravel()]), n_regions).reshape(nx, ny)
    k1 = curvature_from_derivatives(d).k1.reshape(nx, ny)
    return Analysis(
        xs,
        ys,
        px,
        py,
        labels,
        d["S"][..., 2],
        d["Su"][..., 2],
        d["Sv"][..., 2],
        d["Suu"][..., 2],
        d["Suv"][..., 2],
        d["Svv"][..., 2],
        k1,
        (x0, x1, y0, y1),
    )


def stepover_map(
    an: Analysis,
    sel: np.ndarray,
    radius_mm: float,
    scallop_mm: float,
    angle_deg: float,
    *,
    slope_correction: bool = True,
    curvature_correction: bool = True,
) -> np.ndarray:
    """The xy spacing of passes at ``angle_deg`` that holds the scallop at each selected cell, (k,) mm
    (NaN where the ball does not fit the section across the passes)."""
    kappa, cosa = cross_curvature(*an.derivs(sel), angle_deg)
    if not slope_correction:
        cosa = np.ones_like(cosa)
    if not curvature_correction:
        kappa = np.zeros_like(kappa)
    return stepover_mm(radius_mm, scallop_mm, kappa, cosa)


def _sphere_structure(radius_mm: float, px: float, py: float) -> np.ndarray:
    ni = int(math.floor(radius_mm / px))
    nj = int(math.floor(radius_mm / py))
    di = np.arange(-ni, ni + 1)[:, None] * px
    dj = np.arange(-nj, nj + 1)[None, :] * py
    r2 = di * di + dj * dj
    return np.where(r2 <= radius_mm**2, np.sqrt(np.maximum(radius_mm**2 - r2, 0.0)) - radius_mm, -np.inf)


def ball_tips(z: np.ndarray, radius_mm: float, px: float, py: float) -> np.ndarray:
    """The lowest tool-tip height of a ball of ``radius_mm`` over each cell of a height field (a
    grey-scale dilation with the spherical cap; the field's edge is open: the ball may hang over)."""
    from scipy import ndimage

    s = _sphere_structure(radius_mm, px, py)
    fp = np.isfinite(s)
    lo = float(z.min()) - 10.0 * radius_mm
    return ndimage.grey_dilation(z, footprint=fp, structure=np.where(fp, s, 0.0), mode="constant", cval=lo)


def ball_residual(z: np.ndarray, radius_mm: float, px: float, py: float) -> np.ndarray:
    """Material a ball of ``radius_mm`` leaves on a height field ``z`` (grid ``px`` x ``py``), >= 0.

    The ball goes everywhere over the grid (the field's edge is an open edge: the ball may hang
    over it). Exact for the sampled field; the grid should resolve the ball (``px << R``).
    """
    from scipy import ndimage

    tip = ball_tips(z, radius_mm, px, py)
    s = _sphere_structure(radius_mm, px, py)
    fp = np.isfinite(s)
    hi = float(tip.max()) + 10.0 * radius_mm
    g = ndimage.grey_erosion(tip, footprint=fp, structure=np.where(fp, s, 0.0), mode="constant", cval=hi)
    return np.maximum(g - z, 0.0)


def _best_tip(z: np.ndarray, c: tuple[int, int], radius_mm: float, px: float, py: float) -> tuple[int, int]:
    """The grid cell where the ball's tip best lowers cell ``c`` (the erosion's argmin there)."""
    tip = ball_tips(z, radius_mm, px, py)
    s = _sphere_structure(radius_mm, px, py)
    ni, nj = (s.shape[0] - 1) // 2, (s.shape[1] - 1) // 2
    i0, j0 = c
    best, arg = np.inf, c
    for di in range(-ni, ni + 1):
        for dj in range(-nj, nj + 1):
            i, j = i0 + di, j0 + dj
            if np.isfinite(s[di + ni, dj + nj]) and 0 <= i < z.shape[0] and 0 <= j < z.shape[1]:
                v = tip[i, j] - s[di + ni, dj + nj]
                if v < best:
                    best, arg = v, (i, j)
    return arg


@dataclass(frozen=True)
class RestMap:
    """Where one ball leaves more than a threshold on one area, on a fine local grid.

    Attributes
    ----------
    x0, y0, px, py : float
        Origin (first cell centre) and cell size of the grid, mm.
    residual : (nx, ny) float
        Material the ball leaves, mm.
    mask : (nx, ny) bool
        Cells of the area where the residual exceeds the threshold (the ball cannot reach).
    zone : (nx, ny) bool
        The mask grown by the ball radius (within the area): where the finish may exceed the
        target, since the raster's spacing is not tightened for the cells the ball barely fits.
    spot_xy : (2,) float or None
        Where the ball's tip best lowers the cell of most material (a plunge there leaves the
        closing's value; a raster pass need not come near it).
    """

    x0: float
    y0: float
    px: float
    py: float
    residual: np.ndarray
    mask: np.ndarray
    zone: np.ndarray
    spot_xy: tuple[float, float] | None = None

    @property
    def area_mm2(self) -> float:
        """Area of the zone, mm²."""
        return float(self.zone.sum() * self.px * self.py)

    @property
    def spot_area_mm2(self) -> float:
        """Area the ball cannot reach (the mask), mm²."""
        return float(self.mask.sum() * self.px * self.py)

    @property
    def max_height_mm(self) -> float:
        return float(self.residual[self.mask].max(initial=0.0))

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Whether points fall in a cell of the zone, (k,) bool."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        i = np.round((xy[:, 0] - self.x0) / self.px).astype(np.int64)
        j = np.round((xy[:, 1] - self.y0) / self.py).astype(np.int64)
        ok = (i >= 0) & (i < self.mask.shape[0]) & (j >= 0) & (j < self.mask.shape[1])
        out = np.zeros(len(xy), bool)
        out[ok] = self.zone[i[ok], j[ok]]
        return out


def rest_map(
    surface: BSplineSurface,
    area,
    bbox: tuple[float, float, float, float],
    radius_mm: float,
    *,
    threshold_mm: float,
    pitch_mm: float | None = None,
) -> RestMap:
    """The material a ball leaves inside an area's bounding box, on a grid fine enough for the ball.

    Parameters
    ----------
    surface : BSplineSurface
    area : callable
        ``(n, 2) -> (n,) bool``: the cells that count (the region).
    bbox : (x0, x1, y0, y1)
        Where to look, mm (grown by twice the ball radius internally so the closing sees the
        surface around it; the domain's edge is open: the ball may hang over it).
    radius_mm : float
    threshold_mm : float
        Residual above which a cell is rest material (the planner uses the target scallop height).
    pitch_mm : float, optional
        Grid cell (default ``R / 10``, at most 0.05 mm, but at least ``R / 25`` so that the ball's
        footprint stays a few thousand cells).

    Notes
    -----
    The ball's positions are the grid's points, so the residual is an upper bound of the exact
    closing: where the ball bridges a spot (resting on its rim) its height rises with the offset
    from the best position at about the rim's slope, so the bound is within ``slope * pitch`` of
    the exact value (tested against a brute-force closing).
    """
    p = float(pitch_mm or max(radius_mm / 25.0, min(radius_mm / 10.0, 0.05)))
    dx0, dx1, dy0, dy1 = surface.domain
    g = 2.0 * radius_mm  # the closing at a point reads the surface up to 2 R away
    x0, x1 = max(bbox[0] - g, dx0), min(bbox[1] + g, dx1)
    y0, y1 = max(bbox[2] - g, dy0), min(bbox[3] + g, dy1)
    nx = max(2, int(math.ceil((x1 - x0) / p)))
    ny = max(2, int(math.ceil((y1 - y0) / p)))
    px, py = (x1 - x0) / nx, (y1 - y0) / ny
    xs = x0 + (np.arange(nx) + 0.5) * px
    ys = y0 + (np.arange(ny) + 0.5) * py
    z = surface.grid_derivatives(xs, ys, 0)["S"][..., 2]
    res = ball_residual(z, radius_mm, px, py)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    mine = np.asarray(area(np.column_stack([X.ravel(), Y.ravel()])), bool).reshape(nx, ny)
    mask = mine & (res > threshold_mm)
    zone = mask
    if mask.any():
        from scipy import ndimage

        disc = _sphere_structure(radius_mm, px, py) > -np.inf
        zone = ndimage.binary_dilation(mask, structure=disc) & mine
        c = np.unravel_index(int(np.argmax(np.where(mask, res, -np.inf))), res.shape)
        i, j = _best_tip(z, (int(c[0]), int(c[1])), radius_mm, px, py)
        return RestMap(float(xs[0]), float(ys[0]), px, py, res, mask, zone, (float(xs[i]), float(ys[j])))
    return RestMap(float(xs[0]), float(ys[0]), px, py, res, mask, zone)
