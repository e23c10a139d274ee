"""freeseg_cad: segment a measured free-form surface into machining regions.

The paper's method (Jiang et al. 2024): fit the cloud with a B-spline surface, classify every
point as convex (incl. planar), concave or saddle from K and H, subdivide each kind with fuzzy
c-means, bound the regions with the Voronoi diagram of the cluster centres, split the surface into
trimmed sub-faces, and plan per-region finishing (tool, spindle, feed, step-over).

>>> import freeseg_cad as fs                                  # doctest: +SKIP
>>> result = fs.segment(fs.read_cloud("part.txt"))            # doctest: +SKIP
>>> result.export("out/")                                     # doctest: +SKIP

Heavy modules (cadquery/OCP, scikit-fuzzy, opencamlib) are imported only when needed.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .cloud import PointCloud, read_cloud
from .errors import CamError, ExportError, FitError, FreesegError, InputError, TrimError
from .fit import FitOptions, FitResult, fit_surface
from .pipeline import SegmentationResult, analyse, segment
from .surface import BSplineSurface
from .workpieces import WORKPIECES, sample_points, workpiece

__all__ = [
    "BSplineSurface",
    "CamError",
    "ExportError",
    "FitError",
    "FitOptions",
    "FitResult",
    "FreesegError",
    "InputError",
    "PointCloud",
    "SegmentationResult",
    "TrimError",
    "WORKPIECES",
    "analyse",
    "fit_surface",
    "read_cloud",
    "sample_points",
    "segment",
    "workpiece",
]
