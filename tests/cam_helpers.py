"""Test-only helpers of the CAM tests: surfaces of the workpieces, regions with exact answers, and a
quick z-map estimate of what programs leave (dense ball stamps along every move; the package's own
simulator is freeseg_cad.verify, this is only a check of the planner's paths)."""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import RectBivariateSpline

from freeseg_cad.cam.gcode import RAPID
from freeseg_cad.constants import KINDS
from freeseg_cad.locate import Locator
from freeseg_cad.surface import BSplineSurface


def surface_of(wp, pitch: float) -> BSplineSurface:
    """Cubic interpolating B-spline of the workpiece heights (a graph with u = x, v = y)."""
    g = np.linspace(0, wp.size_mm, int(round(wp.size_mm / pitch)) + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    tx, ty, c = RectBivariateSpline(g, g, wp.height(X, Y), kx=3, ky=3, s=0).tck
    return BSplineSurface.from_heights(tx, ty, 3, 3, c.reshape(len(tx) - 4, len(ty) - 4))


def surface_from(f, size: float, pitch: float) -> BSplineSurface:
    """Cubic interpolating B-spline of ``f(X, Y)`` on ``[0, size]^2``."""
    g = np.linspace(0, size, int(round(size / pitch)) + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    tx, ty, c = RectBivariateSpline(g, g, f(X, Y), kx=3, ky=3, s=0).tck
    return BSplineSurface.from_heights(tx, ty, 3, 3, c.reshape(len(tx) - 4, len(ty) - 4))


@dataclass(frozen=True)
class Region:
    id: str
    kind: str
    area_mm2: float
    min_radius_of_curvature_mm: float | None


def site_regions(wp, sites: np.ndarray, n: int = 240, *, k1_of=None):
    """Nearest-site (Voronoi) partition as a Locator; kind = the majority exact kind, min radius from
    the exact k1 (or ``k1_of(x, y)``)."""
    locate = Locator(np.asarray(sites, float), np.arange(len(sites)))
    size = wp.size_mm if hasattr(wp, "size_mm") else wp
    xs = (np.arange(n) + 0.5) * size / n
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel()])
    owner = locate(pts)
    kinds = wp.kinds(pts[:, 0], pts[:, 1]) if k1_of is None else np.zeros(len(pts), int)
    k1 = wp.curvature(pts[:, 0], pts[:, 1]).k1 if k1_of is None else k1_of(pts[:, 0], pts[:, 1])
    regions = []
    for i in range(len(sites)):
        m = owner == i
        kmax = k1[m].max()
        kind = KINDS[int(np.argmax(np.bincount(kinds[m], minlength=3)))]
        regions.append(
            Region(f"R{i + 1:02d}", kind, float(m.sum() * (size / n) ** 2), 1 / kmax if kmax > 0 else None)
        )
    return regions, locate


def ball_clearance(height, xyz: np.ndarray, R: float, *, rings: int = 12, spokes: int = 36, domain=None):
    """Least vertical gap between the ball (tip at each point) and the surface ``height(x, y)`` under
    it, sampled on rings of its footprint: > 0 clear, < 0 the surface rises into the ball, (k,) mm."""
    c = np.asarray(xyz, float) + [0.0, 0.0, R]
    rr = np.linspace(0, R, rings + 1)
    aa = np.linspace(0, 2 * np.pi, spokes + 1)[:-1]
    off = np.concatenate(
        [[[0.0, 0.0]], (rr[1:, None, None] * np.stack([np.cos(aa), np.sin(aa)], -1)).reshape(-1, 2)]
    )
    q = c[:, None, :2] + off[None]
    lower = c[:, None, 2] - np.sqrt(np.maximum(R * R - (off**2).sum(1), 0.0))[None]
    zs = height(q[..., 0].ravel(), q[..., 1].ravel()).reshape(q.shape[:2])
    gap = lower - zs
    if domain is not None:
        x0, x1, y0, y1 = domain
        out = (q[..., 0] < x0) | (q[..., 0] > x1) | (q[..., 1] < y0) | (q[..., 1] > y1)
        gap = np.where(out, np.inf, gap)
    return gap.min(axis=1)


def sample_moves(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` along each move a[i] -> b[i] (ends included), (k, 3)."""
    n = np.maximum(2, np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(int) + 1)
    i = np.repeat(np.arange(len(a)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / (n[i] - 1)
    return a[i] + (b - a)[i] * t[:, None]


@dataclass
class ZMap:
    """Material height on a grid of cell centres (test-only estimate)."""

    x0: float
    y0: float
    cell: float
    z: np.ndarray  # (nx, ny)

    @classmethod
    def stock(cls, height, domain, cell: float, allowance: float) -> ZMap:
        x0, x1, y0, y1 = domain
        nx, ny = int(round((x1 - x0) / cell)), int(round((y1 - y0) / cell))
        xs = x0 + (np.arange(nx) + 0.5) * cell
        ys = y0 + (np.arange(ny) + 0.5) * cell
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        return cls(xs[0], ys[0], cell, height(X.ravel(), Y.ravel()).reshape(nx, ny) + allowance)

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        nx, ny = self.z.shape
        xs = self.x0 + np.arange(nx) * self.cell
        ys = self.y0 + np.arange(ny) * self.cell
        return np.meshgrid(xs, ys, indexing="ij")

    def cut(self, prog, *, rapids: bool = False, chunk: int = 2000, err_mm: float = 5e-4) -> None:
        """Stamp the ball along the program's moves (fed moves, and rapids if asked), at a spacing
        whose envelope between two stamps is within ``err_mm`` of the swept ball (ds^2 / 8R)."""
        R = prog.tool.radius_mm
        a, b = prog.xyz[:-1], prog.xyz[1:]
        sel = np.ones(len(a), bool) if rapids else prog.kind != RAPID
        # only the moves that come within R of the map
        nx, ny = self.z.shape
        x1, y1 = self.x0 + (nx - 1) * self.cell, self.y0 + (ny - 1) * self.cell
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        sel &= (
            (hi[:, 0] >= self.x0 - R)
            & (lo[:, 0] <= x1 + R)
            & (hi[:, 1] >= self.y0 - R)
            & (lo[:, 1] <= y1 + R)
        )
        pts = sample_moves(a[sel], b[sel], min(math.sqrt(8.0 * R * err_mm), 0.5 * R))
        pts = pts[
            (pts[:, 0] >= self.x0 - R)
            & (pts[:, 0] <= x1 + R)
            & (pts[:, 1] >= self.y0 - R)
            & (pts[:, 1] <= y1 + R)
        ]
        k = int(math.ceil(R / self.cell))
        di, dj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
        di, dj = di.ravel(), dj.ravel()
        for s in range(0, len(pts), chunk):
            p = pts[s : s + chunk]
            ic = np.round((p[:, 0] - self.x0) / self.cell).astype(int)
            jc = np.round((p[:, 1] - self.y0) / self.cell).astype(int)
            ii, jj = ic[:, None] + di[None], jc[:, None] + dj[None]
            dx = self.x0 + ii * self.cell - p[:, :1]
            dy = self.y0 + jj * self.cell - p[:, 1:2]
            d2 = dx * dx + dy * dy
            ok = (d2 <= R * R) & (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
            zb = p[:, 2:3] + R - np.sqrt(np.maximum(R * R - d2, 0.0))
            np.minimum.at(self.z, (ii[ok], jj[ok]), zb[ok])


SMALL_SIZE = 24.0
SMALL_SCALLOP = 0.1
SMALL_SITES = np.array([[6.0, 6.0], [18.0, 5.0], [12.0, 13.0], [4.0, 19.0], [19.0, 19.0]])


@functools.cache
def small_plan():
    """The 24 mm `peaks` part cut into five Voronoi regions, planned with tool paths and baselines
    (shared by the CAM test modules of one pytest run)."""
    from freeseg_cad.cam import plan_cam
    from freeseg_cad.workpieces import workpiece

    wp = workpiece("peaks", SMALL_SIZE)
    surf = surface_of(wp, 0.2)
    regions, locate = site_regions(wp, SMALL_SITES)
    plan = plan_cam(surf, regions, locate, tools="default", machine="default", scallop_mm=SMALL_SCALLOP)
    return wp, surf, regions, locate, plan


def gcode_moves(text: str) -> list[tuple[str, tuple]]:
    """``(G0|G1, (x, y, z))`` per line that moves, with modal axes filled in (None until known)."""
    pos = [None, None, None]
    motion, out = None, []
    for raw in text.splitlines():
        line = re.sub(r"\([^)]*\)", " ", raw).strip()
        words = re.findall(r"([A-Z])([-+]?\d*\.?\d+)", line)
        moved = False
        for letter, val in words:
            if letter == "G" and int(float(val)) in (0, 1):
                motion = f"G{int(float(val))}"
            elif letter in "XYZ":
                pos["XYZ".index(letter)] = float(val)
                moved = True
        if moved:
            out.append((motion, tuple(pos)))
    return out
