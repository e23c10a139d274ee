"""The verification's results: frozen dataclasses with ``to_json()`` for the manifest's ``verification``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..notices import Notice
from .zmap import (
    Grid,
)

__all__ = ["Targets", "Figures", "RegionCheck", "ProgramCheck", "RunCheck", "Verification"]

_AGAINST = (
    "unmachined stock (fitted surface + stock_mm), whole ball along each G0 move except straight up; "
    "where it touches that, the material the program's earlier moves left"
)


@dataclass(frozen=True)
class Targets:
    """What a finish must meet (issue 11).

    Attributes
    ----------
    gouge_mm : float
        Deepest allowed point below the fitted surface (2 µm).
    scallop_factor : float
        Scallop p99 <= this x the region's target scallop, in every region.
    uncut_factor : float
        A node is uncut when its material is more than this x its target scallop.
    uncut_fraction_max : float
        Uncut share of the part's nodes allowed (0.1 %), none within ``edge_band_mm`` of the outline.
    edge_band_mm : float or None
        None: two node spacings.
    rapid_clearance_mm : float
        Least height of a rapid's ball above the unmachined stock.
    """

    gouge_mm: float = 0.002
    scallop_factor: float = 1.1
    uncut_factor: float = 2.0
    uncut_fraction_max: float = 0.001
    edge_band_mm: float | None = None
    rapid_clearance_mm: float = 0.0

    def to_json(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class Figures:
    """Material figures over a set of nodes (mm, mm², fractions of the nodes)."""

    max_gouge_mm: float
    scallop_p99_mm: float
    scallop_max_mm: float
    uncut_area_mm2: float
    uncut_fraction: float
    area_xy_mm2: float

    def to_json(self) -> dict:
        return {k: _num(getattr(self, k)) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class RegionCheck:
    """One region after all region programs (``figures``) and with its own program alone (``alone``)."""

    id: str
    target_scallop_mm: float
    figures: Figures
    alone: Figures | None
    program: str | None
    passed: bool
    failures: tuple[str, ...] = ()

    def to_json(self) -> dict:
        out = {
            "target_scallop_mm": self.target_scallop_mm,
            **self.figures.to_json(),
            "passed": self.passed,
            "failures": list(self.failures),
            "program": self.program,
            "alone": None if self.alone is None else self.alone.to_json(),
        }
        return out


@dataclass(frozen=True)
class ProgramCheck:
    """One program's moves: its own gouge over the part and its rapids' clearance above the stock.

    ``min_rapid_clearance_mm`` is against the material at that moment (the unmachined stock less
    what this program's earlier moves removed, see :func:`sweep_job`); ``min_rapid_stock_clearance_mm``
    against the unmachined stock alone, the stricter rule (a retract traverse should clear it);
    ``transfer_in_clearance_mm`` of the moves from the previous program's end into this one.
    """

    name: str
    source: str
    tools_mm: dict
    moves: int
    rapids: int
    max_gouge_mm: float
    min_rapid_clearance_mm: float | None
    worst_rapid_line: int | None
    worst_rapid_xy_mm: tuple[float, float] | None
    rapids_into_stock: int
    transfer_in_clearance_mm: float | None = None
    min_rapid_stock_clearance_mm: float | None = None

    def to_json(self) -> dict:
        return {
            "source": self.source,
            "tools_mm": {f"T{k}": v for k, v in self.tools_mm.items()},
            "moves": self.moves,
            "rapids": self.rapids,
            "max_gouge_mm": _num(self.max_gouge_mm),
            "min_rapid_clearance_mm": _num(self.min_rapid_clearance_mm),
            "worst_rapid_line": self.worst_rapid_line,
            "worst_rapid_xy_mm": None if self.worst_rapid_xy_mm is None else list(self.worst_rapid_xy_mm),
            "rapids_into_stock": self.rapids_into_stock,
            "transfer_in_clearance_mm": _num(self.transfer_in_clearance_mm),
            "min_rapid_stock_clearance_mm": _num(self.min_rapid_stock_clearance_mm),
        }


@dataclass(frozen=True)
class RunCheck:
    """A set of programs run together: the part's figures, the rapids, the verdict, the residual map."""

    figures: Figures
    uncut_edge_mm2: float
    min_rapid_clearance_mm: float | None
    rapids_into_stock: int
    passed: bool
    failures: tuple[str, ...]
    residual_mm: np.ndarray = field(repr=False)

    def to_json(self) -> dict:
        return {
            **self.figures.to_json(),
            "uncut_edge_mm2": _num(self.uncut_edge_mm2),
            "min_rapid_clearance_mm": _num(self.min_rapid_clearance_mm),
            "rapids_into_stock": self.rapids_into_stock,
            "passed": self.passed,
            "failures": list(self.failures),
        }


@dataclass(frozen=True)
class Verification:
    """The simulation's result (the manifest's ``verification``).

    Attributes
    ----------
    grid : Grid
        The z-map's nodes; ``cell_mm`` is its larger spacing.
    stock_mm : float
        The finishing allowance the stock had above the fitted surface.
    targets : Targets
    order : tuple of str
        The region programs, in the order run.
    segmented : RunCheck
        All region programs (and the transfers between them).
    whole : RunCheck or None
        ``whole`` on its own.
    regions : dict of str -> RegionCheck
    programs : dict of str -> ProgramCheck
    region_rings : dict of str -> list of (m, 2) arrays
        The regions' outlines (for the residual map).
    notices : tuple of Notice
    timings_s : dict
    """

    grid: Grid
    stock_mm: float
    targets: Targets
    order: tuple[str, ...]
    segmented: RunCheck
    whole: RunCheck | None
    regions: dict
    programs: dict
    region_rings: dict = field(repr=False)
    notices: tuple = ()
    timings_s: dict = field(default_factory=dict)

    @property
    def cell_mm(self) -> float:
        return self.grid.cell_mm

    @property
    def passed(self) -> bool:
        return self.segmented.passed

    @property
    def residual_mm(self) -> np.ndarray:
        """(ny, nx) float32: material left above the fitted surface after the region programs (mm,
        negative = gouge, NaN outside the part); ``[j, i]`` at ``grid.ys[j], grid.xs[i]``."""
        return self.segmented.residual_mm

    def summary(self) -> str:
        """The pass/fail line."""
        s = self.segmented
        f = s.figures
        verdict = "PASS" if s.passed else "FAIL"
        clr = "none" if s.min_rapid_clearance_mm is None else f"{s.min_rapid_clearance_mm:.3f} mm"
        return (
            f"verify: {verdict}: max gouge {f.max_gouge_mm * 1000:.1f} µm, "
            f"scallop p99 {f.scallop_p99_mm:.4f} mm "
            f"(max {f.scallop_max_mm:.4f}), uncut {f.uncut_fraction:.3%} ({f.uncut_area_mm2:.2f} mm², "
            f"{s.uncut_edge_mm2:.2f} mm² along the edges), least rapid clearance {clr} "
            f"(cell {self.cell_mm:.4f} mm)"
        )

    def warnings(self) -> list[Notice]:
        """Notices for the manifest's ``warnings``: the reader's and the cell's, then one
        ``verify_failed`` per failing region (its failures) and one for the part's own failures."""
        out = list(self.notices)
        for rid, r in self.regions.items():
            if not r.passed:
                out.append(Notice("verify_failed", "simulated finish fails: " + "; ".join(r.failures), rid))
        rest = [f for f in self.segmented.failures if not any(f in r.failures for r in self.regions.values())]
        if rest:
            out.append(Notice("verify_failed", "simulated finish fails: " + "; ".join(rest), None))
        return out

    def to_json(self) -> dict:
        """The manifest's ``verification`` object (its keys: docs/format.md)."""
        s = self.segmented
        g = self.grid
        return {
            "cell_mm": self.cell_mm,
            **s.to_json(),
            "stock_mm": self.stock_mm,
            "rapid_clearance_against": _AGAINST,
            "targets": self.targets.to_json(),
            "order": list(self.order),
            "regions": {k: v.to_json() for k, v in self.regions.items()},
            "programs": {k: v.to_json() for k, v in self.programs.items()},
            "whole": None if self.whole is None else self.whole.to_json(),
            "grid": {"x0_mm": g.x0, "y0_mm": g.y0, "dx_mm": g.dx, "dy_mm": g.dy, "nx": g.nx, "ny": g.ny},
            "timings_s": {k: round(float(v), 3) for k, v in self.timings_s.items()},
        }


def _num(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None
