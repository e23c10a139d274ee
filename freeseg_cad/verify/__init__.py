"""Verification by simulation: the written G-code swept through a z-map of the stock (issue 11).

- :mod:`.nc` reads our RS-274 programs as tool-tip polylines (file and line in every error);
- :mod:`.zmap` the height field and the exact lower envelope of a ball swept along straight moves;
- :mod:`.masks` the regions' polygons on the grid (shapely);
- :mod:`.check` the figures per region, per program and for the programs together, and the verdict
  (:mod:`.results` its dataclasses, :mod:`.jobs` the sweeps an executor runs);
- :mod:`.outdir` the same from an OUTDIR (manifest.json, surface.npz, toolpaths/);
- :mod:`.render` the residual-material map as a PNG.

No OpenCascade here.
"""

from __future__ import annotations

from .check import (
    Figures,
    ProgramCheck,
    RegionCheck,
    RunCheck,
    Targets,
    Verification,
    choose_cell_mm,
    verify_programs,
)
from .nc import NcProgram, read_program
from .outdir import outdir_inputs, verify_outdir
from .render import render_residual

__all__ = [
    "Figures",
    "NcProgram",
    "ProgramCheck",
    "RegionCheck",
    "RunCheck",
    "Targets",
    "Verification",
    "choose_cell_mm",
    "outdir_inputs",
    "read_program",
    "render_residual",
    "verify_outdir",
    "verify_programs",
]
