"""How high a rapid must run to clear the unmachined stock by a distance under the whole ball.

The stock before finishing is the fitted surface plus the finishing allowance ``stock_mm`` (the
library's ``depth_of_cut_mm``: the part's surface offset by it along its normal). A ball of radius
``R`` whose centre is ``c`` clears that stock by ``delta`` exactly when the ball of radius
``R + stock_mm + delta`` centred at ``c`` does not cut the surface, i.e. when its centre lies on or
above that bigger ball's drop-cutter position: tip ``z >= drop_{R + stock + delta}(xy) + stock +
delta``. The drop runs on the surface's mesh, which lies on or above the surface
(:func:`~freeseg_cad.cam.mesh.build_surface_mesh`), so the bound is on the safe side.

Along a straight lateral move the bigger ball's drop height is sampled every ``step_mm``; between
samples it cannot rise faster than the surface's steepest slope, so half a step times that slope
is added (``slope_margin``).
"""

from __future__ import annotations

import numpy as np

from .dropcutter import BallDropper
from .mesh import SurfaceMesh

__all__ = ["Clearance"]


class Clearance:
    """Safe rapid heights for one ball over one mesh.

    Parameters
    ----------
    mesh : SurfaceMesh
    radius_mm : float
        Ball radius.
    stock_mm : float
        Finishing allowance left on the surface before this program.
    traverse_mm : float
        Clearance of lateral rapids (the machine's ``clearance_mm``).
    approach_mm : float
        Clearance where a rapid descent stops before the fed plunge (the machine's ``plunge_mm``).
    max_slope : float
        Steepest slope ``|grad f|`` of the surface (for the margin between samples).
    step_mm : float
        Sample spacing along lateral moves.
    """

    def __init__(
        self,
        mesh: SurfaceMesh,
        radius_mm: float,
        *,
        stock_mm: float,
        traverse_mm: float,
        approach_mm: float,
        max_slope: float,
        step_mm: float = 0.5,
    ):
        self.radius_mm = float(radius_mm)
        self.stock_mm = float(stock_mm)
        self.traverse_mm = float(traverse_mm)
        self.approach_mm = float(approach_mm)
        self.step_mm = float(step_mm)
        self.slope_margin_mm = 0.5 * self.step_mm * float(max_slope)
        r = self.radius_mm + self.stock_mm
        self._traverse = BallDropper(mesh, r + self.traverse_mm)
        self._approach = (
            self._traverse if approach_mm == traverse_mm else BallDropper(mesh, r + self.approach_mm)
        )

    def approach_z(self, xy: np.ndarray) -> np.ndarray:
        """Lowest tip z of a vertical rapid at each xy (it clears the stock by ``approach_mm``), (k,)."""
        return self._approach.drop(xy) + self.stock_mm + self.approach_mm

    def traverse_z(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Lowest tip z of a straight lateral rapid from each ``p0`` to ``p1`` (xy, (k, 2)) that clears
        the stock by ``traverse_mm`` all along, (k,)."""
        p0 = np.asarray(p0, float).reshape(-1, 2)
        p1 = np.asarray(p1, float).reshape(-1, 2)
        k = len(p0)
        if k == 0:
            return np.zeros(0)
        L = np.linalg.norm(p1 - p0, axis=1)
        n = np.maximum(2, np.ceil(L / self.step_mm).astype(int) + 1)
        seg = np.repeat(np.arange(k), n)
        start = np.repeat(np.cumsum(n) - n, n)
        t = (np.arange(seg.size) - start) / (n[seg] - 1)
        z = self._traverse.drop(p0[seg] + (p1 - p0)[seg] * t[:, None])
        zmax = np.full(k, -np.inf)
        np.maximum.at(zmax, seg, z)
        return zmax + self.stock_mm + self.traverse_mm + self.slope_margin_mm

    @property
    def drops(self) -> int:
        d = self._traverse.drops
        return d if self._approach is self._traverse else d + self._approach.drops
