"""Rest areas: the spots of an area that its ball cannot finish, and the notices about them.

A spot is *tight* for a ball of radius ``R`` where the surface's largest concave curvature exceeds
``1 / R`` (the ball does not fit its section). Around each connected group of tight cells of the
analysis grid the ball's closing of the surface (:func:`~freeseg_cad.cam.analysis.rest_map`, on a
grid fine for the ball) gives the material it leaves; where that exceeds the target scallop the
area is rest material: its area, the most material left, and the largest ball of the library that
would reach it (gouge-free at its tightest radius), or none.
"""

from __future__ import annotations

import math

import numpy as np

from ..notices import Notice
from ..surface import BSplineSurface
from .analysis import Analysis, RestMap, rest_map
from .library import Tool, ToolLibrary
from .results import RestFigures

__all__ = ["tight_groups", "rest_maps", "covered_by_neighbours", "rest_figures", "rest_notice", "zone_cells"]


def tight_groups(an: Analysis, sel: np.ndarray, radius_mm: float) -> list[tuple[float, float, float, float]]:
    """Bounding boxes (x0, x1, y0, y1) of the connected groups of cells of ``sel`` where a ball of
    ``radius_mm`` does not fit (``k1 R > 1``), each grown by two cells."""
    from scipy import ndimage

    tight = sel & (an.k1 * radius_mm > 1.0)
    if not tight.any():
        return []
    lab, n = ndimage.label(ndimage.binary_dilation(tight, iterations=2))
    boxes = []
    for sl in ndimage.find_objects(lab):
        i0, i1 = sl[0].start, sl[0].stop - 1
        j0, j1 = sl[1].start, sl[1].stop - 1
        boxes.append(
            (
                float(an.xs[i0] - an.px),
                float(an.xs[i1] + an.px),
                float(an.ys[j0] - an.py),
                float(an.ys[j1] + an.py),
            )
        )
    return boxes


def rest_maps(
    surface: BSplineSurface,
    an: Analysis,
    sel: np.ndarray,
    area,
    radius_mm: float,
    *,
    threshold_mm: float,
    covered: np.ndarray | None = None,
) -> list[RestMap]:
    """The rest maps of the tight groups of an area (see the module notes).

    ``covered`` : (nx, ny) bool, optional
        Cells another program's ball finishes (a neighbour's smaller ball that fits there and comes
        within its radius): they are no rest material of this area.
    """
    if covered is not None and covered.any():
        from .baselines import CellMask
        from .shapes import InAll

        sel = sel & ~covered
        free = CellMask(an.xs[0] - 0.5 * an.px, an.ys[0] - 0.5 * an.py, an.px, an.py, ~covered)
        area = InAll((area, free))
    return [
        rest_map(surface, area, box, radius_mm, threshold_mm=threshold_mm)
        for box in tight_groups(an, sel, radius_mm)
    ]


def covered_by_neighbours(an: Analysis, radii: list[float]) -> list[np.ndarray]:
    """Per region, its cells that another region's ball (radius ``radii[j]``) fits and comes within
    its radius of (the neighbour's contour runs on the shared boundary), (nx, ny) bool each."""
    from scipy import ndimage

    reach = []
    for j, R in enumerate(radii):
        it = max(1, int(0.9 * R / max(an.px, an.py)))
        near = ndimage.binary_dilation(an.labels == j, iterations=it)
        reach.append(near & (an.k1 * R <= 1.0))
    out = []
    for k in range(len(radii)):
        others = [reach[j] for j in range(len(radii)) if j != k]
        out.append(np.logical_or.reduce(others) & (an.labels == k) if others else np.zeros_like(an.inside))
    return out


def rest_figures(
    maps: list[RestMap], an: Analysis, sel: np.ndarray, tool: Tool, library: ToolLibrary
) -> RestFigures:
    """Area, height and reaching ball of an area's rest maps (zeros and None without rest)."""
    area = float(sum(m.area_mm2 for m in maps))
    if area <= 0.0:
        return RestFigures()
    kmax = float(an.k1[sel & (an.k1 * tool.radius_mm > 1.0)].max(initial=0.0))
    rho = 1.0 / kmax if kmax > 0 else None
    reach = [t for t in library.tools if rho is not None and t.radius_mm <= library.gouge_safety_factor * rho]
    spots = tuple(m.spot_xy for m in maps if m.spot_xy is not None)
    return RestFigures(
        area, float(max(m.max_height_mm for m in maps)), reach[-1].radius_mm if reach else None, rho, spots
    )


def zone_cells(maps: list[RestMap], an: Analysis) -> np.ndarray:
    """The analysis grid's cells whose centres fall in a rest map's zone, (nx, ny) bool."""
    X, Y = np.meshgrid(an.xs, an.ys, indexing="ij")
    xy = np.column_stack([X.ravel(), Y.ravel()])
    out = np.zeros(len(xy), bool)
    for m in maps:
        out |= m.contains(xy)
    return out.reshape(X.shape)


def rest_notice(region_id: str, rest: RestFigures, tool: Tool, library: ToolLibrary) -> Notice:
    """The ``rest_area`` warning of a region."""
    need = library.gouge_safety_factor * rest.min_radius_mm if rest.min_radius_mm else math.nan
    if rest.ball_radius_mm is not None:
        fix = f"finish it with a ball of radius {rest.ball_radius_mm:g} mm from the library"
    else:
        fix = (
            f"no ball of {library.name} fits (a radius of at most {need:.3g} mm would): add a smaller "
            "ball, or finish it by other means"
        )
    return Notice(
        "rest_area",
        f"{rest.area_mm2:.3g} mm² of region {region_id} cannot be finished with its ball {tool.id} "
        f"(D{tool.diameter_mm:g}): concave radius down to {rest.min_radius_mm:.3g} mm, up to "
        f"{rest.max_height_mm * 1e3:.0f} µm of material left there; {fix}",
        region_id,
    )
