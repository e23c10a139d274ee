"""The planner's formulas: spindle, feed, gouge-free balls, step-over from the scallop height.

Formulas (derived in docs/cam.md):

- spindle ``n = 1000 vc / (pi D)`` rpm, rounded to the machine's ``spindle_step_rpm`` and capped
  at ``max_spindle_rpm``; feed ``F = fz z n`` capped at ``max_feed_mm_min``;
- gouge-free ball: ``R <= gouge_safety_factor * min concave radius`` of the region (None: no
  limit);
- step-over from the scallop height ``h`` by the two-circle geometry in the plane across the pass:
  on a section of radius ``rho`` the ball centres of two passes lie on the circle of radius
  ``A = rho + R`` (convex) or ``rho - R`` (concave) and the cusp at ``B = rho + h`` or
  ``rho - h``; ``1 - cos(theta/2) = h (2R - h) / (2 A B)``; the pass spacing of the tool centres
  (what a 3-axis raster programs, in xy) is ``2 A sin(theta/2) cos(alpha)`` with ``alpha`` the
  slope across the pass. The arc on the surface, ``rho * theta``, is the textbook step-over
  (smaller on convex, larger on concave); the xy spacing of the centres goes the other way
  because the centres move on a larger (convex) or smaller (concave) circle. A region's step-over
  is the smallest over its points, for the raster direction planned.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from ..errors import InputError
from .library import Machine, Tool, ToolLibrary

__all__ = [
    "RegionLike",
    "spindle_rpm",
    "feed_mm_min",
    "stepover_mm",
    "surface_stepover_mm",
    "scallop_height_mm",
    "cross_curvature",
    "gouge_free_tools",
    "whole_surface_tool",
    "check_scallop_mm",
    "SCALLOP_RANGE_MM",
]


class RegionLike(Protocol):
    """What the planner needs of a region (the segmentation's regions satisfy it)."""

    id: str
    kind: str
    area_mm2: float
    min_radius_of_curvature_mm: float | None


def spindle_rpm(tool: Tool, machine: Machine) -> float:
    """``n = 1000 vc / (pi D)``, rounded to ``spindle_step_rpm`` (nearest), capped at the machine.

    >>> from freeseg_cad.cam import load_tools, load_machine
    >>> lib, m = load_tools("paper"), load_machine("paper")
    >>> [spindle_rpm(t, m) for t in lib.tools]
    [15900.0, 6400.0, 4000.0]
    """
    n = 1000.0 * tool.cutting_speed_m_min / (math.pi * tool.diameter_mm)
    if machine.spindle_step_rpm > 0:
        n = round(n / machine.spindle_step_rpm) * machine.spindle_step_rpm
    n = min(n, machine.max_spindle_rpm)
    if machine.spindle_step_rpm <= 0:
        n = round(n, 1)
    return float(n)


def feed_mm_min(tool: Tool, rpm: float, machine: Machine) -> float:
    """``F = fz z n``, capped at ``max_feed_mm_min``, rounded to 0.1 mm/min (as written)."""
    return float(round(min(tool.feed_per_tooth_mm * tool.flutes * rpm, machine.max_feed_mm_min), 1))


def _two_circle(radius_mm, scallop_mm, curvature_per_mm):
    """Centre-circle radius A and sin(theta/2) of the two-circle geometry (arrays)."""
    R = np.asarray(radius_mm, float)
    h = np.asarray(scallop_mm, float)
    k = np.asarray(curvature_per_mm, float)
    R, h, k = np.broadcast_arrays(R, h, k)
    flat = np.abs(k) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(flat, np.inf, 1.0 / np.abs(np.where(flat, 1.0, k)))
        convex = k < 0
        A = np.where(convex, rho + R, rho - R)
        B = np.where(convex, rho + h, rho - h)
        u = h * (2 * R - h) / (2 * A * B)  # 1 - cos(theta/2)
    u = np.clip(np.where(A > 0, u, 1.0), 0.0, 1.0)
    sin_half = np.sqrt(u * (2.0 - u))
    return R, h, flat, rho, A, sin_half


def stepover_mm(radius_mm, scallop_mm, curvature_per_mm=0.0, cos_slope=1.0) -> np.ndarray:
    """Pass spacing of the tool centres in xy for a scallop height (two-circle geometry).

    Parameters
    ----------
    radius_mm : float or array
        Ball radius R.
    scallop_mm : float or array
        Scallop (cusp) height h, measured along the surface normal.
    curvature_per_mm : float or array
        Normal curvature across the pass, 1/mm; positive concave (upward normal), negative convex.
    cos_slope : float or array
        Cosine of the surface slope across the pass (the centres' chord is tilted by it).

    Returns
    -------
    ndarray
        ``2 A sin(theta/2) cos(alpha)``, mm; ``2 sqrt(h (2R - h)) cos(alpha)`` on a plane. Capped
        at R. NaN where the section is concave with ``rho <= R``: the ball does not fit there
        (callers take ``nanmin`` over the points a gouge-free ball can reach). Near that limit
        the spacing falls to 0: the centres crowd as the ball conforms to the section.

    Examples
    --------
    >>> float(stepover_mm(1.0, 0.05))        # plane
    0.6244997998398398
    >>> bool(stepover_mm(1.0, 0.05, -0.1) > stepover_mm(1.0, 0.05) > stepover_mm(1.0, 0.05, 0.1))
    True
    """
    R, h, flat, rho, A, sin_half = _two_circle(radius_mm, scallop_mm, curvature_per_mm)
    plane = 2.0 * np.sqrt(np.maximum(h * (2 * R - h), 0.0))
    with np.errstate(invalid="ignore"):
        d = np.where(flat, plane, np.where(A > 0, 2.0 * A * sin_half, np.nan))
    d = np.minimum(d, R) * np.asarray(cos_slope, float)
    return d


def surface_stepover_mm(radius_mm, scallop_mm, curvature_per_mm=0.0) -> np.ndarray:
    """Step-over measured on the surface (the arc ``rho * theta`` between the contact paths), mm.

    Smaller than on a plane on a convex section, larger on a concave one: the textbook form of
    the curvature correction (``~ sqrt(8 h R rho / (rho +- R))``).
    """
    R, h, flat, rho, A, sin_half = _two_circle(radius_mm, scallop_mm, curvature_per_mm)
    plane = 2.0 * np.sqrt(np.maximum(h * (2 * R - h), 0.0))
    with np.errstate(invalid="ignore"):
        arc = rho * 2.0 * np.arcsin(np.clip(sin_half, 0, 1))
    return np.where(flat, plane, arc)


def scallop_height_mm(radius_mm, spacing_mm, curvature_per_mm=0.0, cos_slope=1.0) -> np.ndarray:
    """Scallop height left by passes ``spacing_mm`` apart in xy (the inverse of :func:`stepover_mm`).

    Returns
    -------
    ndarray
        Cusp height along the normal, mm: on a convex section ``A cos - sqrt(R^2 - A^2 sin^2) - rho``,
        on a concave one ``rho - A cos - sqrt(R^2 - A^2 sin^2)``, with ``sin = chord / (2A)``.
    """
    R = np.asarray(radius_mm, float)
    k = np.asarray(curvature_per_mm, float)
    chord = np.asarray(spacing_mm, float) / np.asarray(cos_slope, float)
    R, k, chord = np.broadcast_arrays(R, k, chord)
    flat = np.abs(k) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(flat, np.inf, 1.0 / np.abs(np.where(flat, 1.0, k)))
        convex = k < 0
        A = np.where(convex, rho + R, rho - R)
        s = np.clip(chord / (2 * A), 0.0, 1.0)
        c = np.sqrt(1 - s * s)
        root = np.sqrt(np.maximum(R * R - (A * s) ** 2, 0.0))
        hc = A * c - root - rho
        hv = rho - A * c - root
        hp = R - np.sqrt(np.maximum(R * R - (chord / 2) ** 2, 0.0))
    return np.where(flat, hp, np.where(convex, hc, hv))


def cross_curvature(fx, fy, fxx, fxy, fyy, angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Normal curvature across passes at ``angle_deg`` and the cosine of the slope across them.

    Parameters
    ----------
    fx, fy, fxx, fxy, fyy : (n,) float
        Partial derivatives of the graph ``z = f(x, y)``.
    angle_deg : float
        Pass direction from +x.

    Returns
    -------
    kappa : (n,) float
        Normal curvature (1/mm, positive concave) in the surface direction B perpendicular to the
        pass tangent T = (t, f_t): ``B_xy = c - f_c f_t / (1 + f_t^2) t``.
    cos_slope : (n,) float
        ``1 / |B|`` with ``B = (B_xy, f_c - ...)``: the cosine of the angle between B and the
        horizontal cross direction c (the xy spacing of the centres is the chord times this).
        Exact for a cylinder ``z = g(c)`` (then ``kappa = g'' / (1 + g'^2)^1.5``).
    """
    t = math.radians(angle_deg)
    tx, ty = math.cos(t), math.sin(t)
    cx, cy = -ty, tx
    ft = fx * tx + fy * ty
    fc = fx * cx + fy * cy
    w = fc * ft / (1.0 + ft * ft)
    bx, by = cx - w * tx, cy - w * ty
    b2 = (1.0 + ft * ft + fc * fc) / (1.0 + ft * ft)
    hb = bx * bx * fxx + 2 * bx * by * fxy + by * by * fyy
    kappa = hb / (np.sqrt(1.0 + fx * fx + fy * fy) * b2)
    return kappa, 1.0 / np.sqrt(b2)


def gouge_free_tools(
    library: ToolLibrary, min_radius_mm: float | None, *, safety: float | None = None
) -> tuple[Tool, ...]:
    """Tools whose ball radius is at most ``safety * min_radius_mm`` (all tools when None)."""
    f = library.gouge_safety_factor if safety is None else float(safety)
    if min_radius_mm is None or not math.isfinite(min_radius_mm):
        return library.tools
    return tuple(t for t in library.tools if t.radius_mm <= f * float(min_radius_mm) * (1 + 1e-12))


def whole_surface_tool(
    library: ToolLibrary, regions: Sequence[RegionLike], *, safety: float | None = None
) -> Tool:
    """The largest ball gouge-free in every region; the smallest ball when none is (its spots that
    no ball reaches are rest areas)."""
    radii = [r.min_radius_of_curvature_mm for r in regions if r.min_radius_of_curvature_mm is not None]
    cands = gouge_free_tools(library, min(radii) if radii else None, safety=safety)
    return cands[-1] if cands else library.tools[0]


#: The scallop heights accepted, mm (and always below the smallest ball's radius).
SCALLOP_RANGE_MM = (0.0005, 5.0)


def check_scallop_mm(scallop_mm, library: ToolLibrary | None = None) -> float:
    """The one rule for a scallop height: a number in :data:`SCALLOP_RANGE_MM`, below the smallest
    ball's radius of ``library`` when given.

    Raises
    ------
    InputError
        Naming the value, the rule and what to give instead.
    """
    lo, hi = SCALLOP_RANGE_MM
    ok = (
        isinstance(scallop_mm, (int, float))
        and not isinstance(scallop_mm, bool)
        and math.isfinite(scallop_mm)
    )
    if not ok or not lo <= scallop_mm <= hi:
        raise InputError(
            f"--scallop-mm {scallop_mm!r}: give a scallop height from {lo:g} to {hi:g} mm, such as 0.05"
        )
    if library is not None and scallop_mm >= library.tools[0].radius_mm:
        t = library.tools[0]
        raise InputError(
            f"--scallop-mm {scallop_mm:g}: not below the smallest ball radius {t.radius_mm:g} mm ({t.id} of "
            f"{library.path}): give a smaller scallop height"
        )
    return float(scallop_mm)
