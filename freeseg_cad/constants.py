"""Tolerances and defaults, in one documented place (units in the names)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Tolerances", "TOL", "KINDS", "KIND_CODES", "KIND_COLOURS", "SOLID_COLOUR"]

#: The three kinds of the paper (section 4.2); planar points are reported as convex.
KINDS = ("convex", "concave", "saddle")
KIND_CODES = {name: code for code, name in enumerate(KINDS)}

#: Colour per kind (sRGB, 0..1), of the STEP faces and the report's maps: the Okabe-Ito palette's
#: blue, orange and bluish green, which stay apart for the common colour-vision deficiencies
#: (deuteranopia, protanopia, tritanopia).
KIND_COLOURS: dict[str, tuple[float, float, float]] = {
    "convex": (0.0, 0.447, 0.698),  # blue    #0072B2
    "concave": (0.902, 0.624, 0.0),  # orange  #E69F00
    "saddle": (0.0, 0.620, 0.451),  # bluish green #009E73
}
#: Colour of the workpiece solid in the assembly (neutral light grey, sRGB).
SOLID_COLOUR: tuple[float, float, float] = (0.75, 0.75, 0.75)


@dataclass(frozen=True)
class Tolerances:
    """Numerical tolerances.

    Attributes
    ----------
    planar_radius_factor : float
        A point is *planar* (reported as convex) when both principal radii exceed
        ``planar_radius_factor * L``, with ``L`` the diagonal of the part's xy extent: the
        tolerance is scale-aware, so a 10 mm lens and a 1 m mould are judged alike. With the
        default 5, a 100 x 100 mm part calls radii over ~707 mm planar (curvature under
        1.4e-3 /mm); the fitted surface's curvature noise at 3.5 µm of CMM noise is far below.
    umbilic_factor : float
        The same scale on ``|K|``: K counts as zero (the sign of H decides convex/concave)
        where the smaller principal curvature in magnitude is under the planar curvature;
        a point is a saddle only where both principal curvatures are significant and of opposite
        sign. This keeps cylinder-like (parabolic) areas from flickering between concave and
        saddle on noise.
    edge_tol_mm : float
        Tolerance of the 3D edge curves built on trimmed faces: at ~1e-7 mm a face's area survives a
        STEP round trip; curves built at OpenCascade's default tolerance changed it by ~2e-6
        (docs/step.md).
    """

    planar_radius_factor: float = 5.0
    umbilic_factor: float = 0.0
    edge_tol_mm: float = 1e-7


TOL = Tolerances()
