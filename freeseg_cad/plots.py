"""The report's plots: :class:`freeseg_cad.plotdata.PlotData` -> ``plots/*.png`` (matplotlib, no OCP).

Matplotlib is imported inside the functions, through its object API (``Figure`` with an Agg
canvas): no pyplot, no global backend switch, nothing changes for a host application that runs
its own matplotlib (CQ-editor, Jupyter).

Maps are drawn on the parameter domain (u = x, v = y, mm), every map with the same axes box, so
one raster serves them all. The raster is no finer than that box's pixels: a cloud on a regular
grid shows the grid node nearest to each pixel's centre (one pixel per node when the grid is
coarser than the screen), a scattered cloud the nearest point (pixels farther than twice the mean
spacing from every point stay blank). Kind, region and tool colours are looked up in small
palettes (uint8), region outlines are one ``LineCollection``.

Region labels never overlap (:mod:`freeseg_cad.plot_labels`): a label that does not fit in its
region stands beside it on a leader line, and with many regions the labels are the ids' numbers.
docs/benchmarks.md has the figures that shaped the drawing (one raster, one frame, no pyplot).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .constants import KINDS
from .plot_labels import place_labels, short_label
from .plotdata import PlotData

__all__ = ["PLOT_FILES", "write_plots", "Raster", "raster", "map_extent", "label_segments", "NUMBERED_ABOVE"]

#: Every plot the report can hold, in page order (a plot without its data is left out).
PLOT_FILES = (
    "kind_map.png",
    "regions.png",
    "residual.png",
    "clusters.png",
    "tools.png",
    "comparison.png",
    "K_map.png",
    "H_map.png",
    "deviation.png",
)
DPI = 110
#: The map canvas (in) and the rectangle its axes box fits in (px from the lower left): room for
#: the title above and a legend or colour bar on the right (the PNG is cropped to what is drawn).
_MAP_CANVAS_IN = (9.0, 5.6)
_MAP_AXES_PX = (110, 80, 545, 457)
_PAD_IN = 0.08
_PNG_LEVEL = 3
_BLANK = (255, 255, 255, 0)
#: With more regions than this the maps label them with the ids' numbers (``R07`` -> ``7``).
NUMBERED_ABOVE = 40


# ------------------------------------------------------------------------------------------------
# manifest pieces
# ------------------------------------------------------------------------------------------------
def _sites(raw) -> list[tuple[float, float, str, str]] | None:
    """``[{"uv": [u, v], "kind": k, "region": id}, ...]`` -> tuples; None if absent or malformed."""
    if not isinstance(raw, list) or not raw:
        return None
    out = []
    for s in raw:
        try:
            u, v = (float(x) for x in s["uv"])
        except (TypeError, KeyError, ValueError):
            return None
        out.append((u, v, str(s.get("kind", "")), str(s.get("region", ""))))
    return out


def _cam(r) -> dict:
    return r.cam or {}


# ------------------------------------------------------------------------------------------------
# rasterising the points onto the axes' pixels
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Raster:
    """Which point each pixel shows: ``index[row, col]`` (rows along v, row 0 at v min), -1 for none.

    ``exact`` is True when every grid node has its own pixel (the grid is no finer than the screen).
    """

    index: np.ndarray
    extent: tuple[float, float, float, float]
    exact: bool

    def image(self, values: np.ndarray, fill=np.nan) -> np.ndarray:
        """``values[index]`` per pixel, ``fill`` where no point is shown; (rows, cols)."""
        values = np.asarray(values)
        dtype = float if values.dtype.kind == "f" else np.result_type(values.dtype, np.asarray(fill).dtype)
        out = np.full(self.index.shape, fill, dtype=dtype)
        m = self.index >= 0
        out[m] = values[self.index[m]]
        return out

    def rgba(self, codes: np.ndarray, palette: np.ndarray) -> np.ndarray:
        """(rows, cols, 4) uint8: ``palette[codes[index]]``; codes < 0 and blank pixels transparent."""
        lut = np.vstack([np.asarray(palette, np.uint8).reshape(-1, 4), np.array([_BLANK], np.uint8)])
        c = self.image(codes, fill=-1).astype(np.int64)
        c[(c < 0) | (c >= len(lut) - 1)] = len(lut) - 1
        return lut[c]


def _grid_extent(grid) -> tuple[float, float, float, float]:
    du = (grid.x[-1] - grid.x[0]) / max(len(grid.x) - 1, 1)
    dv = (grid.y[-1] - grid.y[0]) / max(len(grid.y) - 1, 1)
    return tuple(
        float(e) for e in (grid.x[0] - du / 2, grid.x[-1] + du / 2, grid.y[0] - dv / 2, grid.y[-1] + dv / 2)
    )


def map_extent(d: PlotData) -> tuple[float, float, float, float]:
    """The (u0, u1, v0, v1) the maps show, mm: the grid's cells, or the points' bounding box."""
    if d.grid is not None:
        return _grid_extent(d.grid)
    return float(d.u.min()), float(d.u.max()), float(d.v.min()), float(d.v.max())


def raster(d: PlotData, width_px: int, height_px: int) -> Raster:
    """The points on an image of at most ``width_px`` x ``height_px`` pixels over :func:`map_extent`.

    Nearest-neighbour, never averaged (a kind or a region id has no mean; the deviation map keeps
    the points' own scatter). On a grid: the node nearest to each pixel centre, by index arithmetic;
    scattered: a KD-tree query per pixel.
    """
    key = ("raster", width_px, height_px)
    if key in d._cache:
        return d._cache[key]
    ext = map_extent(d)
    g = d.grid
    if g is not None:
        nx, ny = len(g.x), len(g.y)
        node = np.full((ny, nx), -1, dtype=np.int64)
        node[g.iy, g.ix] = np.arange(d.n)
        nu, nv = min(nx, max(width_px, 1)), min(ny, max(height_px, 1))
        cols = ((np.arange(nu) + 0.5) * (nx / nu)).astype(np.int64)
        rows = ((np.arange(nv) + 0.5) * (ny / nv)).astype(np.int64)
        out = Raster(node[np.ix_(rows, cols)], ext, nu == nx and nv == ny)
    else:
        from scipy.spatial import cKDTree

        u0, u1, v0, v1 = ext
        span = max(u1 - u0, v1 - v0, 1e-9)
        nb = float(np.clip(1.5 * math.sqrt(d.n), 60, max(width_px, height_px, 1)))
        h = max(span / nb, (u1 - u0) / max(width_px, 1), (v1 - v0) / max(height_px, 1))
        nu, nv = max(int(math.ceil((u1 - u0) / h)), 1), max(int(math.ceil((v1 - v0) / h)), 1)
        cu = u0 + (np.arange(nu) + 0.5) * (u1 - u0) / nu
        cv = v0 + (np.arange(nv) + 0.5) * (v1 - v0) / nv
        centres = np.column_stack([np.tile(cu, nv), np.repeat(cv, nu)])
        spacing = math.sqrt(max((u1 - u0) * (v1 - v0), h * h) / d.n)
        dist, i = cKDTree(np.column_stack([d.u, d.v])).query(
            centres, distance_upper_bound=max(2.0 * spacing, 1.5 * h)
        )
        i = np.where(np.isfinite(dist), i, -1).reshape(nv, nu)
        out = Raster(i.astype(np.int64), ext, False)
    d._cache[key] = out
    return out


def label_segments(labels: np.ndarray, extent) -> np.ndarray:
    """Pixel-edge segments where neighbouring pixels hold different labels (>= 0), (k, 2, 2).

    Runs of edges along one pixel row or column are joined into one segment.
    """
    u0, u1, v0, v1 = extent
    ny, nx = labels.shape
    xe = np.linspace(u0, u1, nx + 1)
    ye = np.linspace(v0, v1, ny + 1)
    out = []
    # vertical edges between columns c and c + 1, runs along rows
    diff = (labels[:, :-1] != labels[:, 1:]) & (labels[:, :-1] >= 0) & (labels[:, 1:] >= 0)
    c, r0, r1 = _runs(diff.T)
    out.append(np.stack([np.column_stack([xe[c + 1], ye[r0]]), np.column_stack([xe[c + 1], ye[r1]])], 1))
    # horizontal edges between rows r and r + 1, runs along columns
    diff = (labels[:-1, :] != labels[1:, :]) & (labels[:-1, :] >= 0) & (labels[1:, :] >= 0)
    r, c0, c1 = _runs(diff)
    out.append(np.stack([np.column_stack([xe[c0], ye[r + 1]]), np.column_stack([xe[c1], ye[r + 1]])], 1))
    return np.concatenate(out, axis=0)


def _runs(mask: np.ndarray):
    """Runs of True along the rows of ``mask``: (row, first, one past last) index arrays."""
    p = np.zeros((mask.shape[0], mask.shape[1] + 2), dtype=np.int8)
    p[:, 1:-1] = mask
    dp = np.diff(p, axis=1)
    rs, starts = np.nonzero(dp == 1)
    _, stops = np.nonzero(dp == -1)  # row-major order: the k-th stop closes the k-th start
    return rs, starts, stops


# ------------------------------------------------------------------------------------------------
# figures
# ------------------------------------------------------------------------------------------------
def _new_figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _write_png(fig, path: Path) -> None:
    """The canvas as drawn, cropped to what is drawn on it (plus a margin), as an RGB PNG.

    The same picture as ``savefig(bbox_inches="tight")``, which draws the figure twice (once to
    measure); the canvas has to be large enough for everything (the map canvas is).
    """
    from PIL import Image

    rgba = np.asarray(fig.canvas.buffer_rgba())
    rgb = rgba[..., :3]
    ink = rgba.view(np.uint32)[..., 0] != np.uint32(0xFFFFFFFF)  # not opaque white
    rows, cols = np.nonzero(ink.any(axis=1))[0], np.nonzero(ink.any(axis=0))[0]
    pad = int(round(_PAD_IN * fig.dpi))
    if len(rows):
        r0, r1 = max(rows[0] - pad, 0), min(rows[-1] + 1 + pad, rgb.shape[0])
        c0, c1 = max(cols[0] - pad, 0), min(cols[-1] + 1 + pad, rgb.shape[1])
        rgb = rgb[r0:r1, c0:c1]
    Image.fromarray(np.ascontiguousarray(rgb)).save(
        path, format="PNG", compress_level=_PNG_LEVEL, dpi=(fig.dpi, fig.dpi)
    )


def _save(fig, path: Path) -> None:
    """Draw the whole figure once and write it (:func:`_write_png`)."""
    fig.canvas.draw()
    _write_png(fig, path)


class _Maps:
    """One canvas for every map: the frame (axes, ticks, axis labels) is drawn once.

    Each map adds its artists (image, outlines, labels, legend, colour bar), :meth:`save` draws
    just those over a copy of the frame (matplotlib's blitting: ``copy_from_bbox`` /
    ``restore_region`` / ``draw_artist``) and removes them again: the ticks are laid out once,
    not once per map and again for the tight bounding box.
    """

    def __init__(self, d: PlotData):
        self.d = d
        self.extent = u0, u1, v0, v1 = map_extent(d)
        self.fig = fig = _new_figure(*_MAP_CANVAS_IN)
        w, h = fig.get_size_inches() * fig.dpi
        x, y, bw, bh = _MAP_AXES_PX
        self.ax = ax = fig.add_axes((x / w, y / h, bw / w, bh / h))
        ax.set_aspect("equal")
        ax.set_xlim(u0, u1)
        ax.set_ylim(v0, v1)
        ax.set_autoscale_on(False)
        ax.set_xlabel("u = x (mm)")
        ax.set_ylabel("v = y (mm)")
        fig.canvas.draw()
        self.frame = fig.canvas.copy_from_bbox(fig.bbox)
        self.base = set(ax.get_children())
        bb = ax.get_position()
        self.raster = raster(d, int(round(bb.width * w)), int(round(bb.height * h)))
        self.cbar, self.cbar_on = None, False

    def axes(self, title: str):
        self.ax.set_title(title, fontsize=10)
        return self.ax

    def show(self, img, **kw):
        return self.ax.imshow(img, origin="lower", extent=self.extent, interpolation="nearest", **kw)

    def colorbar(self, norm, cmap, *, ticks, format, label: str):
        """The colour bar right of the map, for this map only (one bar, updated from map to map)."""
        from matplotlib.cm import ScalarMappable

        sm = ScalarMappable(norm=norm, cmap=cmap)
        if self.cbar is None:
            bb = self.ax.get_position()
            cax = self.fig.add_axes((bb.x1 + 0.025, bb.y0 + 0.075 * bb.height, 0.025, 0.85 * bb.height))
            self.cbar = self.fig.colorbar(sm, cax=cax, extend="both")
        else:
            self.cbar.update_normal(sm)
        cb = self.cbar
        if ticks is not None:
            cb.set_ticks(ticks)
        if format is not None:
            cb.formatter = format
        cb.minorticks_off()
        cb.set_label(label)
        self.cbar_on = True
        return cb

    def save(self, path: Path) -> None:
        fig, ax = self.fig, self.ax
        fig.canvas.restore_region(self.frame)
        new = [a for a in ax.get_children() if a not in self.base]
        # the image covers half of each spine: draw them again, in z-order with the rest
        for a in sorted([*new, *ax.spines.values(), ax.title], key=lambda a: a.get_zorder()):
            fig.draw_artist(a)
        if self.cbar_on:
            fig.draw_artist(self.cbar.ax)
        _write_png(fig, path)
        for a in new:
            a.remove()
        ax.set_title("")
        self.cbar_on = False


def _side_legend(ax, **kw) -> None:
    """A legend right of the axes (the bounding box of the PNG takes it in)."""
    if "handles" not in kw and not ax.get_legend_handles_labels()[0]:
        return
    ax.legend(
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        borderaxespad=0.0,
        fontsize=8,
        frameon=False,
        title_fontsize=8,
        **kw,
    )


def _lighten(rgb, f: float = 0.55):
    return tuple(1.0 - (1.0 - c) * (1.0 - f) for c in rgb[:3])


def _rgba8(rgb, alpha: float = 1.0) -> tuple[int, int, int, int]:
    return tuple(int(round(255 * c)) for c in (*tuple(rgb)[:3], alpha))


def _kind_palette(d: PlotData, lighten: float = 0.0) -> np.ndarray:
    return np.array([_rgba8(_lighten(d.colours[k], lighten)) for k in KINDS], np.uint8)


def _draw_boundaries(ax, d: PlotData, r: Raster, colour="black", lw=0.9) -> str:
    """Region outlines (one LineCollection); from the pixels when the manifest has none."""
    from matplotlib.collections import LineCollection

    rings = [d.outlines(i) for i in range(len(d.regions))]
    if d.regions and all(x is not None for x in rings):
        lines = [np.vstack([ring, ring[:1]]) for rs in rings for ring in rs]
        ax.add_collection(LineCollection(lines, colors=colour, linewidths=lw))
        return "outline"
    segs = label_segments(r.image(d.region_code, fill=-1), r.extent)
    if len(segs):
        ax.add_collection(LineCollection(segs, colors=colour, linewidths=lw * 0.8))
    return "pixels"


def _label_regions(mp: _Maps, text: Callable | None = None) -> list:
    """Every region's label, placed by :func:`~freeseg_cad.plot_labels.place_labels` (no overlaps;
    leader lines for the regions too small for theirs); the matplotlib ``Text`` objects drawn."""
    from matplotlib import patheffects

    d, ax, r = mp.d, mp.ax, mp.raster
    n = len(d.regions)
    if not n:
        return []
    numbered = n > NUMBERED_ABOVE
    fs = float(np.clip(10.0 - n / 8.0, 6.0, 9.0))
    renderer = mp.fig.canvas.get_renderer()
    u0, u1, v0, v1 = r.extent
    mm_per_px = (u1 - u0) / max(ax.get_window_extent().width, 1.0)
    pad_px = 0.15 * fs * mp.fig.dpi / 72.0
    texts, sizes, measured = [], [], {}
    for reg in d.regions:
        s = short_label(reg.id) if numbered else (text(reg) if text else reg.id)
        t = ax.text(
            0.0,
            0.0,
            s,
            ha="center",
            va="center",
            fontsize=fs,
            zorder=5,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
        )
        shape = re.sub(r"\d", "0", s)  # the font's digits share one advance: measure each shape once
        if shape not in measured:
            bb = t.get_window_extent(renderer)
            measured[shape] = ((bb.width + 2 * pad_px) * mm_per_px, (bb.height + 2 * pad_px) * mm_per_px)
        texts.append(t)
        sizes.append(measured[shape])
    pref = [d.region_centroid(i) for i in range(n)]
    drawn = []
    for t, p in zip(
        texts, place_labels(r.image(d.region_code, fill=-1), r.extent, sizes, preferred=pref), strict=True
    ):
        if p is None:
            t.remove()
            continue
        drawn.append(t)
        t.set_position(p.at)
        if p.leader:  # dark on a white halo: seen on light and dark maps alike
            halo = [patheffects.withStroke(linewidth=1.8, foreground="white")]
            ax.plot(
                [p.anchor[0], p.at[0]],
                [p.anchor[1], p.at[1]],
                "-",
                color="0.1",
                lw=0.6,
                zorder=4,
                path_effects=halo,
            )
            ax.plot([p.anchor[0]], [p.anchor[1]], "o", color="0.1", ms=1.8, zorder=4, path_effects=halo)
    return drawn


def _kind_legend(ax, d: PlotData, *, fractions=True) -> None:
    from matplotlib.patches import Patch

    fr = d.manifest.classification.get("fractions") or {}
    handles = []
    for name in KINDS:
        share = fr.get(name)
        if share is None:
            share = float(np.mean(d.kind_code == KINDS.index(name)))
        label = f"{name} ({share:.1%})" if fractions else name
        handles.append(Patch(facecolor=d.colours[name], edgecolor="black", linewidth=0.4, label=label))
    _side_legend(ax, handles=handles)


# ------------------------------------------------------------------------------------------------
# the plots
# ------------------------------------------------------------------------------------------------
def _plot_kinds(mp: _Maps, path: Path) -> None:
    d = mp.d
    ax = mp.axes("Kind of every point (upward normal)")
    r = mp.raster
    mp.show(r.rgba(d.kind_code, _kind_palette(d)))
    _kind_legend(ax, d)
    mp.save(path)


def _plot_regions(mp: _Maps, path: Path) -> None:
    d = mp.d
    boundary = d.segmentation().get("boundary")
    ax = mp.axes(f"Region boundaries{f' ({boundary} mode)' if boundary else ''} over the kinds")
    r = mp.raster
    mp.show(r.rgba(d.kind_code, _kind_palette(d, 0.45)))
    how = _draw_boundaries(ax, d, r)
    sites = _sites(d.segmentation().get("sites"))
    if sites is not None and len(sites) <= 3000:
        ax.scatter(
            [s[0] for s in sites], [s[1] for s in sites], s=3, c="black", linewidths=0, label="Voronoi sites"
        )
    _label_regions(mp)
    _kind_legend(ax, d, fractions=False)
    if how == "pixels":
        ax.annotate(
            "boundaries from the per-point regions (no outlines in the manifest)",
            (0.0, 0.0),
            xycoords="axes fraction",
            xytext=(0.0, -38.0),
            textcoords="offset points",
            va="top",
            fontsize=7,
            color="0.35",
        )  # below the axis label, whatever the box's height
    mp.save(path)


def _cluster_centres(d: PlotData):
    """Cluster centres ``[(u, v, kind, label)]`` and what they are, from the best source there is."""
    seg = d.segmentation()
    centres = _sites(seg.get("cluster_centres"))
    if centres is not None:
        return centres, "cluster centres"
    out = []
    for rep in seg.get("clusters") or []:
        if isinstance(rep, dict) and rep.get("kind") in KINDS:
            for c in rep.get("centres_uv") or []:
                if isinstance(c, (list, tuple)) and len(c) == 2:
                    out.append((float(c[0]), float(c[1]), rep["kind"], ""))
    if out:
        return out, "cluster centres"
    sites = _sites(seg.get("sites"))
    if sites is not None:
        return sites, "sites"
    for i, reg in enumerate(d.regions):
        c = d.region_centroid(i)
        if c is not None:
            out.append((c[0], c[1], reg.kind, reg.id))
    return out, "region centroids (no centres in the manifest)"


def _plot_clusters(mp: _Maps, path: Path) -> None:
    from matplotlib.collections import LineCollection
    from scipy.spatial import cKDTree

    d = mp.d
    centres, what = _cluster_centres(d)
    ck = np.array([KINDS.index(c[2]) if c[2] in KINDS else -1 for c in centres], dtype=np.int64)
    cuv = np.array([(c[0], c[1]) for c in centres], float).reshape(-1, 2)
    ax = mp.axes("Fuzzy c-means clusters per kind and their centres")
    r = mp.raster
    # hard clusters, for the points the pixels show: the nearest centre of the point's own kind
    shown = r.index[r.index >= 0]
    pk = d.kind_code[shown]
    lab = np.full(len(shown), -1, dtype=np.int64)
    for k in range(len(KINDS)):
        sel, mine = np.nonzero(pk == k)[0], np.nonzero(ck == k)[0]
        if len(sel) and len(mine):
            q = np.column_stack([d.u[shown[sel]], d.v[shown[sel]]])
            lab[sel] = mine[cKDTree(cuv[mine]).query(q)[1]]
    img = np.full(r.index.shape, -1, dtype=np.int64)
    img[r.index >= 0] = lab
    # shades of the kind's colour, neighbours told apart by white lines
    pal = np.array(
        [
            _rgba8(_lighten(d.colours[KINDS[k]], (0.15, 0.4, 0.6, 0.28, 0.5)[i % 5])) if k >= 0 else _BLANK
            for i, k in enumerate(ck)
        ],
        np.uint8,
    ).reshape(-1, 4)
    lut = np.vstack([pal, np.array([_BLANK], np.uint8)])
    mp.show(lut[np.where(img >= 0, img, len(pal))])
    ax.add_collection(LineCollection(label_segments(img, r.extent), colors="white", linewidths=0.6))
    size = float(np.clip(2000.0 / max(len(centres), 1), 4.0, 30.0))
    for k, name in enumerate(KINDS):
        m = ck == k
        if m.any():
            ax.scatter(
                cuv[m, 0],
                cuv[m, 1],
                s=size,
                c=[d.colours[name]],
                edgecolors="black",
                linewidths=0.7,
                label=f"{name} ({int(m.sum())})",
                zorder=3,
            )
    _side_legend(ax, title=what)
    mp.save(path)


def _plot_tools(mp: _Maps, path: Path) -> bool:
    from matplotlib import colormaps
    from matplotlib.patches import Patch

    d = mp.d
    dia = [_cam(reg).get("tool_diameter_mm") for reg in d.regions]
    if not d.regions or any(not isinstance(x, (int, float)) for x in dia):
        return False
    sizes = sorted(set(float(x) for x in dia))
    cmap = colormaps["viridis"]
    col = {s: cmap(0.15 + 0.75 * (k / max(len(sizes) - 1, 1))) for k, s in enumerate(sizes)}
    ax = mp.axes("Ball-end tool per region (diameter)")
    r = mp.raster
    mp.show(r.rgba(d.region_code, np.array([_rgba8(col[float(x)]) for x in dia], np.uint8)))
    _draw_boundaries(ax, d, r, colour="white", lw=0.8)
    _label_regions(mp, text=lambda reg: f"{reg.id}\n⌀{_cam(reg)['tool_diameter_mm']:g}")
    ids = {}
    for reg in d.regions:
        ids.setdefault(float(_cam(reg)["tool_diameter_mm"]), _cam(reg).get("tool_id", ""))
    handles = [Patch(facecolor=col[s], label=f"⌀ {s:g} mm {ids.get(s) or ''}".rstrip()) for s in sizes]
    _side_legend(ax, handles=handles, title="tool")
    mp.save(path)
    return True


def _ways(c: dict) -> list[tuple[str, dict]]:
    """The ways to finish the whole part the segmented programs are compared with: (label, figures)."""
    out = []
    for b in c.get("baselines") or []:
        if isinstance(b, dict) and isinstance(b.get("name"), str):
            tool = " + ".join(str(t) for t in (b.get("tool"), b.get("rest_tool")) if t)
            out.append((f"{b['name'].replace('_', ' ')}\n{tool}".rstrip(), b))
    if not out and isinstance(c.get("whole"), dict):
        wd = c["whole"].get("tool_diameter_mm")
        out.append((f"whole\n(⌀{wd:g} mm)" if isinstance(wd, (int, float)) else "whole", c["whole"]))
    return out


def _segmented_bar(ax, d: PlotData, x: float, key: str, scale: float, total: float) -> None:
    """The segmented programs as one bar stacked per region (kind colours), transfers hatched on top."""
    stack = []  # (height, colour) per region with a tool path, stacked in one bar call
    for reg in d.regions:
        h = float((reg.toolpath or {}).get(key) or 0.0) * scale
        if h > 0:
            stack.append((h, d.colours.get(reg.kind, (0.7, 0.7, 0.7))))
    heights = np.array([h for h, _ in stack])
    bottom = float(heights.sum())
    if len(stack):
        ax.bar(
            np.full(len(stack), x),
            heights,
            bottom=np.cumsum(heights) - heights,
            color=[c for _, c in stack],
            edgecolor="white",
            linewidth=0.4,
            width=0.6,
        )
    if total > bottom * (1 + 1e-9):
        ax.bar(
            x,
            total - bottom,
            bottom=bottom,
            color="white",
            edgecolor="black",
            hatch="///",
            linewidth=0.5,
            width=0.6,
        )


def _plot_comparison(d: PlotData, path: Path) -> bool:
    c = d.manifest.comparison
    ways = _ways(c) if isinstance(c, dict) and isinstance(c.get("segmented"), dict) else []
    if not ways:
        return False
    from matplotlib.patches import Patch

    s, nb = c["segmented"], len(ways)
    fig = _new_figure(max(7.6, 2.4 + 2.2 * (nb + 1)), 4.4)
    axes = fig.subplots(1, 2)
    greys = ("0.55", "0.7", "0.82", "0.9")
    for ax, key, unit, scale, label in (
        (axes[0], "length_mm", "m", 1e-3, "tool path length"),
        (axes[1], "time_s", "min", 1 / 60, "finishing time"),
    ):
        seg = float(s.get(key) or 0.0) * scale
        top = seg
        for k, (_, b) in enumerate(ways):
            val = float(b.get(key) or 0.0) * scale
            top = max(top, val)
            ax.bar(k, val, color=greys[k % len(greys)], edgecolor="black", linewidth=0.5, width=0.6)
            red = 1.0 - seg / val if val > 0 else None
            worse = red is not None and red < 0
            note = "" if red is None else f"\nsegmented {-red:+.0%}"
            ax.text(
                k,
                val,
                f"{val:.3g}{note}",
                ha="center",
                va="bottom",
                fontsize=7.5,
                color="#D55E00" if worse else "black",
                fontweight="bold" if worse else "normal",
            )
        _segmented_bar(ax, d, nb, key, scale, seg)
        ax.text(nb, seg, f"{seg:.3g}", ha="center", va="bottom", fontsize=7.5)
        ax.set_xticks(range(nb + 1))
        ax.set_xticklabels([w for w, _ in ways] + [f"segmented\n({len(d.regions)} regions)"], fontsize=7.5)
        ax.set_ylabel(f"{label} ({unit})")
        ax.set_ylim(0, top * 1.3 if top > 0 else 1)
        ax.set_title(label, fontsize=10)
    handles = [Patch(facecolor=d.colours[k], label=k) for k in KINDS]
    handles.append(Patch(facecolor="white", edgecolor="black", hatch="///", label="transfers, tool changes"))
    fig.subplots_adjust(bottom=0.24, wspace=0.3)
    fig.legend(
        handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncols=4, fontsize=8, frameon=False
    )
    what = "the baselines" if c.get("baselines") else "the whole surface with one tool"
    fig.suptitle(f"Segmented (per region, its own tool) vs {what}", fontsize=10)
    _save(fig, path)
    return True


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _power_label(x: float, _pos=None) -> str:
    """Tick label ``10⁻³``, ``−10²``, ``0`` in plain Unicode (no mathtext: docs/benchmarks.md, "Report")."""
    if x == 0:
        return "0"
    e = int(round(math.log10(abs(x))))
    sign = "−" if x < 0 else ""
    if abs(abs(x) - 10.0**e) > 1e-9 * abs(x):
        return sign + f"{abs(x):.2g}"
    return sign + "10" + str(e).translate(_SUPERSCRIPT)


def _plot_signed(
    mp: _Maps, values, path: Path, title: str, unit: str, linthresh: float | None, *, boundaries: bool = True
) -> bool:
    from matplotlib import colormaps
    from matplotlib.colors import Normalize, SymLogNorm
    from matplotlib.ticker import FuncFormatter

    d = mp.d
    vals = np.asarray(values, float)
    finite = np.isfinite(vals)
    if not finite.any():
        return False
    mag = np.abs(vals[finite])
    top = float(np.percentile(mag, 99.5)) or float(mag.max()) or 1.0
    ticks, fmt = None, None
    if linthresh is not None:
        lt = float(min(max(linthresh, top * 1e-4), top * 0.5))
        norm = SymLogNorm(linthresh=lt, linscale=0.6, vmin=-top, vmax=top, base=10)
        dec = 10.0 ** np.arange(math.ceil(math.log10(2.0 * lt)), math.floor(math.log10(top)) + 1)
        ticks = np.r_[-dec[::-1], 0.0, dec] if len(dec) else None
        fmt = FuncFormatter(_power_label)
        scale = f"symmetric log scale, linear within ±{lt:.2g}"
    else:
        norm = Normalize(-top, top)
        scale = "linear scale"
    ax = mp.axes(f"{title}\n({scale}, clipped at ±{top:.2g} = 99.5th percentile of |value|)")
    r = mp.raster
    cmap = colormaps["RdBu_r"].with_extremes(bad=(1.0, 1.0, 1.0, 0.0))
    # colours looked up here, once per pixel (the image of a masked array made matplotlib rescan it
    # on every draw); the colour bar gets the same norm and map
    mp.show(cmap(norm(np.ma.masked_invalid(r.image(vals))), bytes=True))
    mp.colorbar(norm, cmap, ticks=ticks, format=fmt, label=unit)
    if boundaries:
        _draw_boundaries(ax, d, r, colour="black", lw=0.4)
    mp.save(path)
    return True


def write_plots(d: PlotData, folder: Path, *, residual: Callable[[Path], object] | None = None) -> list[str]:
    """Draw every plot the data allows into ``folder`` (created); the file names.

    In :data:`PLOT_FILES` order; ``comparison.png`` needs ``manifest.comparison``, ``tools.png``
    a tool diameter for every region, ``deviation.png`` the ``z_fit`` column, ``residual.png`` the
    ``residual`` hook: ``residual(path)`` writes the simulation's residual-material map there (the
    verification draws it; this module does not know the simulation).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pk = d.manifest.classification.get("planar_curvature_per_mm")
    pk = float(pk) if isinstance(pk, (int, float)) and pk > 0 else None
    mp = _Maps(d)
    made = []

    def add(name, ok=True):
        if ok is not False:
            made.append(name)

    add("kind_map.png", _plot_kinds(mp, folder / "kind_map.png"))
    add("regions.png", _plot_regions(mp, folder / "regions.png"))
    if residual is not None:
        residual(folder / "residual.png")
        add("residual.png", (folder / "residual.png").is_file())
    add("clusters.png", _plot_clusters(mp, folder / "clusters.png"))
    add("tools.png", _plot_tools(mp, folder / "tools.png"))
    add("comparison.png", _plot_comparison(d, folder / "comparison.png"))
    col = d.columns
    add(
        "K_map.png",
        _plot_signed(
            mp,
            col["K"],
            folder / "K_map.png",
            "Gaussian curvature K",
            "K (1/mm²)",
            None if pk is None else pk * pk,
        ),
    )
    add("H_map.png", _plot_signed(mp, col["H"], folder / "H_map.png", "Mean curvature H", "H (1/mm)", pk))
    if "z_fit" in col:
        dev = (np.asarray(col["z"], float) - np.asarray(col["z_fit"], float)) * 1e3
        add(
            "deviation.png",
            _plot_signed(
                mp,
                dev,
                folder / "deviation.png",
                "Deviation of the points from the fit",
                "z − z_fit (µm)",
                None,
                boundaries=False,
            ),
        )
    return made
