"""What every stage of the CAM plan shares: the checked request, the analysis grid, the datum.

:func:`build_context` turns the planner's inputs into a :class:`Context` (read-only): the tool library
and machine, the target scallop, the analysis grid (:mod:`freeseg_cad.cam.analysis`), the regions'
shapes (:mod:`freeseg_cad.cam.shapes`), the part, and the job's datum (:func:`make_datum`: program
zero, work offset, safe height).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..constants import KINDS
from ..errors import InputError
from ..surface import BSplineSurface
from .analysis import Analysis, analyse_surface
from .choice import Settings
from .formulas import check_scallop_mm
from .gcode import Datum
from .library import Machine, ToolLibrary, load_machine, load_tools
from .shapes import contour_polylines, part_shape, region_shapes

__all__ = [
    "WORK_ZEROS",
    "Tolerances",
    "TOL",
    "Context",
    "GridIn",
    "build_context",
    "check_request",
    "make_datum",
    "cells_xy",
    "contour_length",
]

#: The ``work_zero`` options (see :class:`~freeseg_cad.cam.gcode.Datum`).
WORK_ZEROS = ("cloud", "top-centre", "corner")


@dataclass(frozen=True)
class Tolerances:
    """How the scallop budget is shared, as fractions of the target scallop height ``h``.

    The passes are spaced for a cusp of ``h (1 - mesh - path - model)``: the surface mesh may lie up
    to ``mesh h`` above the surface (it is lifted so that it never lies below it), the programmed
    polyline up to ``path h`` above the dropped path, and the step-over's cross-section model
    (exact for cylinders along the passes and for spheres) underestimates the cusp on doubly
    curved slopes by up to ``model h`` (measured by simulation on the shipped samples,
    docs/cam.md), so that what is left stays within ``h``. Below the dropped path a programmed
    move may dip ``gouge_mm`` at most (a dip is a gouge).
    """

    mesh: float = 0.05
    path: float = 0.04
    model: float = 0.06
    gouge_mm: float = 0.001

    def cusp(self, h: float) -> float:
        return h * (1.0 - self.mesh - self.path - self.model)


TOL = Tolerances()


# -- the request -----------------------------------------------------------------------------------


def check_request(tools, machine, scallop_mm, choice, regions, work_zero, work_offset):
    lib = tools if isinstance(tools, ToolLibrary) else load_tools(tools)
    mach = machine if isinstance(machine, Machine) else load_machine(machine)
    if choice not in ("fastest", "largest"):
        raise InputError(f"choice {choice!r}: give 'fastest' or 'largest'")
    h = check_scallop_mm(scallop_mm, lib)
    if work_zero not in WORK_ZEROS:
        raise InputError(f"--work-zero {work_zero!r}: give one of {', '.join(WORK_ZEROS)}")
    if work_offset not in tuple(f"G{n}" for n in range(54, 60)):
        raise InputError(f"work offset {work_offset!r}: give one of G54 to G59")
    regions = list(regions)
    if not regions:
        raise InputError("no regions to plan")
    ids = [r.id for r in regions]
    if len(set(ids)) != len(ids):
        raise InputError(f"region ids repeat: {ids}")
    for r in regions:
        if r.kind not in KINDS:
            raise InputError(f"region {r.id}: kind {r.kind!r} is not one of {', '.join(KINDS)}")
    return lib, mach, h, regions


def analysis_grid(surface: BSplineSurface, locate, n: int, pitch: float | None) -> Analysis:
    """The analysis grid, refined (twice at most) until every region holds a cell."""
    x0, x1, y0, y1 = surface.domain
    p = pitch or float(np.clip(max(x1 - x0, y1 - y0) / 250.0, 0.05, 0.5))
    an = analyse_surface(surface, locate, n, p)
    for _ in range(2):
        if np.bincount(an.labels[an.labels >= 0], minlength=n).min() > 0:
            break
        p /= 2
        an = analyse_surface(surface, locate, n, p)
    if not an.inside.any():
        raise InputError("locate puts no point of the surface's domain inside the part: check the outline")
    return an


def top_z(surface: BSplineSurface, an: Analysis) -> float:
    """The surface's highest point inside the part: the grid's best cell, refined on a fine grid."""
    z = np.where(an.inside, an.z, -np.inf)
    i, j = np.unravel_index(int(np.argmax(z)), z.shape)
    x0, x1, y0, y1 = surface.domain
    xs = np.clip(np.linspace(an.xs[i] - an.px, an.xs[i] + an.px, 41), x0, x1)
    ys = np.clip(np.linspace(an.ys[j] - an.py, an.ys[j] + an.py, 41), y0, y1)
    return float(max(z[i, j], surface.grid_derivatives(xs, ys, 0)["S"][..., 2].max()))


def make_datum(
    surface: BSplineSurface,
    an: Analysis,
    part,
    *,
    stock_mm: float,
    machine: Machine,
    work_zero: str = "cloud",
    work_offset: str = "G54",
) -> Datum:
    """The job's datum: program zero, work offset and the safe height.

    ``top-centre``: xy centre of the part's extent and its highest point; ``corner``: the extent's
    (x min, y min) corner at the highest point; ``cloud``: the cloud's origin. The safe height is
    the highest point + ``stock_mm`` + the machine's clearance (+1 µm for the sampling of the top).
    """
    top = top_z(surface, an)
    bx0, by0, bx1, by1 = part.bounds
    zero = {
        "cloud": (0.0, 0.0, 0.0),
        "top-centre": (0.5 * (bx0 + bx1), 0.5 * (by0 + by1), top),
        "corner": (bx0, by0, top),
    }[work_zero]
    zero = tuple(float(round(v, 4)) for v in zero)
    safe = top + stock_mm + machine.clearance_mm + 1e-3
    return Datum(
        work_offset, work_zero, zero, float(safe), float(top), float(stock_mm), float(machine.clearance_mm)
    )


@dataclass(frozen=True)
class Context:
    """What every stage after the request needs (the planner's shared, read-only inputs)."""

    surface: BSplineSurface
    lib: ToolLibrary
    mach: Machine
    h: float
    st: Settings
    an: Analysis
    regions: list
    locate: Callable
    shapes: list
    part: object
    outline: object
    datum: Datum
    choice: str

    @property
    def stock(self) -> float:
        return self.lib.depth_of_cut_mm

    def cells(self, k: int | None) -> np.ndarray:
        return self.an.inside if k is None else self.an.labels == k

    def tol_mm(self) -> float:
        return max(TOL.path * self.h, 1e-4)


@dataclass(frozen=True)
class GridIn:
    """The grid's cells of region ``k`` (all of the part for None): the estimates' fast ``inside``."""

    an: Analysis
    k: int | None

    def __call__(self, xy) -> np.ndarray:
        lab = self.an.lookup(xy)
        return lab >= 0 if self.k is None else lab == self.k


def cells_xy(an: Analysis, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    X, Y = np.meshgrid(an.xs, an.ys, indexing="ij")
    return X[sel], Y[sel]


def contour_length(shape):
    def length(angle: float) -> float:
        return float(
            sum(
                np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
                for p in contour_polylines(shape, angle_deg=angle)
            )
        )

    return length


def build_context(
    surface,
    regions,
    locate,
    lib,
    mach,
    h,
    *,
    outline,
    work_zero,
    work_offset,
    choice,
    pitch,
    slope_correction,
    curvature_correction,
) -> Context:
    if outline is None:  # a Locator knows the part's outline: the paths must reach it, not the box
        outline = getattr(locate, "outline", None)
        outline = getattr(outline, "polygon", outline)
    an = analysis_grid(surface, locate, len(regions), pitch)
    part = part_shape(an.domain, outline)
    shapes = region_shapes(regions, locate, domain=an.domain, outline=outline)
    datum = make_datum(
        surface,
        an,
        part,
        stock_mm=lib.depth_of_cut_mm,
        machine=mach,
        work_zero=work_zero,
        work_offset=work_offset,
    )
    st = Settings(mach, TOL.cusp(h), lib.gouge_safety_factor, slope_correction, curvature_correction)
    return Context(surface, lib, mach, h, st, an, regions, locate, shapes, part, outline, datum, choice)
