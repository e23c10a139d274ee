"""The residual-material map of a :class:`~freeseg_cad.verify.check.Verification` as a PNG."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

__all__ = ["render_residual", "display_map"]

_MAX_PX = 1000


def display_map(residual_mm: np.ndarray, *, gouge_mm: float, max_px: int = _MAX_PX) -> np.ndarray:
    """The residual reduced to at most ``max_px`` pixels a side without hiding a defect: each pixel
    shows the deepest gouge of its block when one is deeper than ``gouge_mm``, else the most
    material left in it (NaN where the block is all outside the part)."""
    ny, nx = residual_mm.shape
    b = max(1, int(np.ceil(max(ny, nx) / max_px)))
    py, px = (-ny) % b, (-nx) % b
    r = np.pad(residual_mm.astype(np.float64), ((0, py), (0, px)), constant_values=np.nan)
    blocks = r.reshape(r.shape[0] // b, b, r.shape[1] // b, b)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # blocks all outside the part
        hi = np.nanmax(blocks, axis=(1, 3))
        lo = np.nanmin(blocks, axis=(1, 3))
    return np.where(lo < -gouge_mm, lo, hi)


def render_residual(
    verification, path: str | Path, *, which: str = "segmented", title: str | None = None
) -> Path:
    """Write the material left after the programs as a PNG map, with the region outlines.

    Parameters
    ----------
    verification : Verification
    path : str or Path
    which : {"segmented", "whole"}
        The region programs together, or whole.nc.
    title : str, optional

    Returns
    -------
    Path

    Notes
    -----
    Classes (h = the largest target scallop): gouge deeper than the target (red), 0..h (light to
    mid blue), h..1.1 h (dark blue), 1.1 h..2 h (orange), more than 2 h, uncut (black).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.figure import Figure

    run = verification.segmented if which == "segmented" else verification.whole
    if run is None:
        raise ValueError(f"the verification has no {which!r} run")
    g = verification.grid
    t = verification.targets
    h = max(r.target_scallop_mm for r in verification.regions.values())
    img = display_map(run.residual_mm, gouge_mm=t.gouge_mm)
    levels = [-1e9, -t.gouge_mm, 0.25 * h, 0.5 * h, h, t.scallop_factor * h, t.uncut_factor * h, 1e9]
    colours = ["#D55E00", "#DCEBF7", "#9CC5E8", "#4A90C8", "#0B3C78", "#E69F00", "#000000"]
    cmap = ListedColormap(colours).with_extremes(bad="white")
    norm = BoundaryNorm(levels, cmap.N)
    fig = Figure(figsize=(7.5, 6.6), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0.08, 0.08, 0.68, 0.8])
    ext = (g.x0 - g.dx / 2, g.x0 + g.dx * (g.nx - 0.5), g.y0 - g.dy / 2, g.y0 + g.dy * (g.ny - 0.5))
    ax.imshow(
        np.ma.masked_invalid(img), origin="lower", extent=ext, cmap=cmap, norm=norm, interpolation="nearest"
    )
    for rid, rings in verification.region_rings.items():
        for k, ring in enumerate(rings):
            ring = np.asarray(ring, float)
            ax.plot(
                np.r_[ring[:, 0], ring[:1, 0]],
                np.r_[ring[:, 1], ring[:1, 1]],
                color="0.25",
                lw=0.8 if k == 0 else 0.6,
            )
        c = np.asarray(rings[0], float).mean(axis=0)
        ax.text(c[0], c[1], rid, ha="center", va="center", fontsize=7, color="0.1")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_aspect("equal")
    f = run.figures
    verdict = "PASS" if run.passed else "FAIL"
    ax.set_title(
        title
        or f"Material left ({which}): {verdict}; gouge {f.max_gouge_mm * 1000:.1f} µm, "
        f"p99 {f.scallop_p99_mm * 1000:.0f} µm, uncut {f.uncut_fraction:.2%}",
        fontsize=9,
    )
    labels = [
        f"gouge > {t.gouge_mm * 1000:g} µm",
        f"< {0.25 * h * 1000:g} µm",
        f"< {0.5 * h * 1000:g} µm",
        f"< {h * 1000:g} µm (target)",
        f"< {t.scallop_factor * h * 1000:g} µm",
        f"< {t.uncut_factor * h * 1000:g} µm",
        "uncut",
    ]
    from matplotlib.patches import Patch as Swatch

    fig.legend(
        handles=[Swatch(color=c, label=s) for c, s in zip(colours, labels, strict=True)],
        loc="center right",
        fontsize=8,
        title="left above the surface",
        title_fontsize=8,
        frameon=False,
    )
    path = Path(path)
    fig.savefig(path, format="png")
    return path
