"""The OUTDIR report: ``report.html`` and ``plots/*.png`` (matplotlib, Agg, no OCP).

:func:`write_report` draws the plots from the manifest and the per-point table (taken from the
result when the exporter has it, otherwise from ``points.csv``); :func:`rebuild_report` does the
same from an OUTDIR's ``manifest.json`` and ``points.csv`` alone (``freeseg report OUTDIR``), so
both give the same files. Matplotlib is used through its object API (``Figure`` with an Agg
canvas): no pyplot, no global backend switch, nothing changes for a host application that runs
its own matplotlib (CQ-editor, Jupyter).

Maps are drawn on the parameter domain (u = x, v = y, mm). A cloud on a regular grid becomes an
image with one pixel per point; a scattered cloud is rasterised by nearest point (pixels farther
than twice the mean spacing from every point stay blank).

Manifest keys read (DESIGN.md, all but ``format`` and ``regions`` optional):
``input``, ``fit``, ``classification.fractions``, ``classification.planar_curvature_per_mm``,
``surface_area_mm2``, ``regions[i]`` (``id``, ``kind``, ``area_mm2``, ``points``, ``purity``,
``min_radius_of_curvature_mm``, ``centroid_uv``, ``outline_uv``, ``cam``, ``toolpath``),
``segmentation.boundary``, ``segmentation.sites`` (a list of ``{"uv", "kind", "region"}``),
``segmentation.cluster_centres`` (the same form), ``comparison``, ``timings_s``. Without
``outline_uv`` the region boundaries are drawn where neighbouring pixels change region; without
sites the region centroids stand in.
"""

from __future__ import annotations

import html
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .constants import KINDS
from .errors import InputError

__all__ = ["write_report", "rebuild_report", "read_points_table", "PLOT_FILES", "REQUIRED_COLUMNS"]

#: Columns of points.csv the report needs (DESIGN.md; ``k1``, ``k2``, ``z_fit`` are used if there).
REQUIRED_COLUMNS = ("x", "y", "z", "u", "v", "K", "H", "kind", "region")
_NUMERIC = ("x", "y", "z", "u", "v", "K", "H", "k1", "k2", "z_fit")
#: Every plot the report can hold, in page order (a plot without its data is left out).
PLOT_FILES = ("kind_map.png", "regions.png", "clusters.png", "tools.png", "comparison.png",
              "K_map.png", "H_map.png", "deviation.png")
DPI = 110
_BLANK = (1.0, 1.0, 1.0, 0.0)
_REWRITE = "rewrite the OUTDIR with `freeseg segment`"


# ------------------------------------------------------------------------------------------------
# the per-point table
# ------------------------------------------------------------------------------------------------
def _table_from_result(res) -> dict[str, np.ndarray]:
    """The columns of points.csv, straight from a SegmentationResult."""
    p = res.cloud.points
    c = res.curvature
    seg = res.segmentation
    if seg is not None:
        ids = np.asarray([r.id for r in seg.regions], dtype=object)
        region = ids[np.asarray(seg.point_region)]
    else:
        region = np.full(len(p), "", dtype=object)
    return {
        "x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "u": res.fit.uv[:, 0], "v": res.fit.uv[:, 1],
        "K": c.K, "H": c.H, "kind": np.asarray(KINDS, dtype=object)[res.kinds], "region": region,
        "k1": c.k1, "k2": c.k2, "z_fit": res.fit.z_fit,
    }


def _first_bad_line(path: Path, header: list[str]) -> str:
    """Where points.csv stops making sense (only called once pyarrow has refused the file)."""
    import csv

    numeric = [i for i, name in enumerate(header) if name in _NUMERIC]
    with open(path, newline="", errors="replace") as f:
        for lineno, row in enumerate(csv.reader(f), start=1):
            if lineno == 1:
                continue
            if len(row) != len(header):
                return f"line {lineno}: {len(row)} fields, the header has {len(header)}"
            for i in numeric:
                try:
                    float(row[i])
                except ValueError:
                    return f"line {lineno}: column {header[i]!r} holds {row[i]!r}, not a number"
    return "no single line is at fault"


def read_points_table(path: str | Path) -> dict[str, np.ndarray]:
    """Read an OUTDIR's points.csv (pyarrow's reader) into numpy columns.

    Returns
    -------
    dict
        ``x, y, z, u, v, K, H`` (and ``k1, k2, z_fit`` when present) as (n,) float arrays,
        ``kind`` and ``region`` as (n,) object arrays of str.

    Raises
    ------
    InputError
        The file is missing, lacks a required column, or holds a line that is not numbers.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file; an OUTDIR written by `freeseg segment` holds points.csv")
    try:
        import csv

        with open(path, newline="") as f:
            header = next(csv.reader([f.readline()]), [])
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc}); {_REWRITE}") from exc
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise InputError(f"{path}: line 1: the header lacks column(s) {', '.join(missing)} "
                         f"(it has {', '.join(header)}); " + _REWRITE)
    types = {c: pa.float64() for c in _NUMERIC if c in header}
    types.update({"kind": pa.string(), "region": pa.string()})
    try:
        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(column_types=types,
                                                                          strings_can_be_null=False))
    except (pa.ArrowInvalid, pa.ArrowTypeError, OSError) as exc:
        where = _first_bad_line(path, header)
        raise InputError(f"{path}: {where} ({str(exc).splitlines()[0]}); "
                         + _REWRITE) from exc
    out: dict[str, np.ndarray] = {}
    for name in table.column_names:
        col = table.column(name)
        if name in ("kind", "region"):
            out[name] = np.asarray(col.to_pylist(), dtype=object)
        elif name in types:
            out[name] = col.to_numpy().astype(float, copy=False)
    if len(out["u"]) == 0:
        raise InputError(f"{path}: holds no points; " + _REWRITE)
    return out


# ------------------------------------------------------------------------------------------------
# rasterising the points onto the parameter domain
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Raster:
    """Which point each pixel shows: ``index[row, col]`` (rows along v), -1 for none."""

    index: np.ndarray
    extent: tuple[float, float, float, float]
    exact: bool

    def image(self, values: np.ndarray, fill=np.nan) -> np.ndarray:
        values = np.asarray(values)
        out = np.full(self.index.shape, fill, dtype=float if values.dtype.kind == "f" else values.dtype)
        m = self.index >= 0
        out[m] = values[self.index[m]]
        return out


def _raster(u: np.ndarray, v: np.ndarray, *, max_pixels: int = 500) -> _Raster:
    from .fit import detect_grid

    uv = np.column_stack([u, v])
    grid = detect_grid(uv)
    if grid is not None:
        idx = np.full((len(grid.y), len(grid.x)), -1, dtype=np.int64)
        idx[grid.iy, grid.ix] = np.arange(len(u))
        du = (grid.x[-1] - grid.x[0]) / max(len(grid.x) - 1, 1)
        dv = (grid.y[-1] - grid.y[0]) / max(len(grid.y) - 1, 1)
        ext = (grid.x[0] - du / 2, grid.x[-1] + du / 2, grid.y[0] - dv / 2, grid.y[-1] + dv / 2)
        return _Raster(idx, tuple(float(e) for e in ext), True)
    from scipy.spatial import cKDTree

    u0, u1, v0, v1 = float(u.min()), float(u.max()), float(v.min()), float(v.max())
    span = max(u1 - u0, v1 - v0, 1e-9)
    nb = int(np.clip(1.5 * math.sqrt(len(u)), 60, max_pixels))
    h = span / nb
    nu, nv = max(int(math.ceil((u1 - u0) / h)), 1), max(int(math.ceil((v1 - v0) / h)), 1)
    cu = u0 + (np.arange(nu) + 0.5) * (u1 - u0) / nu
    cv = v0 + (np.arange(nv) + 0.5) * (v1 - v0) / nv
    G = np.column_stack([np.repeat(cv, nu), np.tile(cu, nv)])[:, ::-1]
    spacing = math.sqrt(max((u1 - u0) * (v1 - v0), h * h) / len(u))
    d, i = cKDTree(uv).query(G, distance_upper_bound=max(2.0 * spacing, 1.5 * h))
    i = np.where(np.isfinite(d), i, -1).reshape(nv, nu)
    return _Raster(i.astype(np.int64), (u0, u1, v0, v1), False)


def _label_segments(labels: np.ndarray, extent) -> np.ndarray:
    """Pixel-edge segments where neighbouring pixels hold different labels (>= 0), (k, 2, 2)."""
    u0, u1, v0, v1 = extent
    ny, nx = labels.shape
    xe = np.linspace(u0, u1, nx + 1)
    ye = np.linspace(v0, v1, ny + 1)
    segs = []
    a, b = labels[:, :-1], labels[:, 1:]
    r, c = np.nonzero((a != b) & (a >= 0) & (b >= 0))
    segs.append(np.stack([np.column_stack([xe[c + 1], ye[r]]), np.column_stack([xe[c + 1], ye[r + 1]])], 1))
    a, b = labels[:-1, :], labels[1:, :]
    r, c = np.nonzero((a != b) & (a >= 0) & (b >= 0))
    segs.append(np.stack([np.column_stack([xe[c], ye[r + 1]]), np.column_stack([xe[c + 1], ye[r + 1]])], 1))
    return np.concatenate(segs, axis=0)


# ------------------------------------------------------------------------------------------------
# plots
# ------------------------------------------------------------------------------------------------
def _figure(w: float = 6.4, h: float = 5.4):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> None:
    """PNG with everything in it (legends and labels outside the axes included)."""
    fig.savefig(path, bbox_inches="tight", pad_inches=0.08)


def _side_legend(ax, **kw) -> None:
    """A legend right of the axes (the tight bounding box of the PNG takes it in)."""
    if "handles" not in kw and not ax.get_legend_handles_labels()[0]:
        return
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8, frameon=False,
              title_fontsize=8, **kw)


def _map_axes(fig, title: str):
    ax = fig.add_subplot()
    ax.set_aspect("equal")
    ax.set_xlabel("u = x (mm)")
    ax.set_ylabel("v = y (mm)")
    ax.set_title(title, fontsize=10)
    return ax


def _kind_rgb() -> dict[str, tuple[float, float, float]]:
    from .occ.step import KIND_COLOURS  # plain data; importing it loads no OCP

    return dict(KIND_COLOURS)


def _lighten(rgb, f: float = 0.55):
    return tuple(1.0 - (1.0 - c) * (1.0 - f) for c in rgb[:3])


class _Data:
    """What every plot shares: the table, its raster, region and kind codes, the manifest."""

    def __init__(self, manifest: dict, table: dict):
        self.m = manifest
        self.t = table
        self.regions = [r for r in manifest.get("regions") or [] if isinstance(r, dict)]
        self.ids = [str(r.get("id")) for r in self.regions]
        pos = {rid: i for i, rid in enumerate(self.ids)}
        kpos = {k: i for i, k in enumerate(KINDS)}
        self.region_code = np.array([pos.get(str(s), -1) for s in table["region"]], dtype=np.int64)
        self.kind_code = np.array([kpos.get(str(s), -1) for s in table["kind"]], dtype=np.int64)
        self.raster = _raster(np.asarray(table["u"], float), np.asarray(table["v"], float))
        self.colours = _kind_rgb()
        seg = manifest.get("segmentation") if isinstance(manifest.get("segmentation"), dict) else {}
        self.boundary = seg.get("boundary")
        self.sites = _sites(seg.get("sites"))
        self.centres = _sites(seg.get("cluster_centres"))

    def region_centroid(self, i: int):
        c = self.regions[i].get("centroid_uv")
        if isinstance(c, (list, tuple)) and len(c) == 2 and all(isinstance(x, (int, float)) for x in c):
            return float(c[0]), float(c[1])
        m = self.region_code == i
        if not m.any():
            return None
        return float(np.mean(self.t["u"][m])), float(np.mean(self.t["v"][m]))

    def outlines(self, i: int):
        rings = self.regions[i].get("outline_uv")
        try:
            out = [np.asarray(r, float).reshape(-1, 2) for r in rings or []]
        except (TypeError, ValueError):
            return None
        return out or None

    def kind_image(self, lighten: float = 0.0):
        img = self.raster.image(self.kind_code, fill=-1)
        rgba = np.zeros(img.shape + (4,))
        for k, name in enumerate(KINDS):
            rgba[img == k] = (*_lighten(self.colours[name], lighten), 1.0)
        return rgba

    def show(self, ax, rgba):
        ax.imshow(rgba, origin="lower", extent=self.raster.extent, interpolation="nearest")
        u0, u1, v0, v1 = self.raster.extent
        ax.set_xlim(u0, u1)
        ax.set_ylim(v0, v1)

    def draw_boundaries(self, ax, colour="black", lw=0.9) -> str:
        from matplotlib.collections import LineCollection

        if self.regions and all(self.outlines(i) is not None for i in range(len(self.regions))):
            lines = [np.vstack([r, r[:1]]) for i in range(len(self.regions)) for r in self.outlines(i)]
            ax.add_collection(LineCollection(lines, colors=colour, linewidths=lw))
            return "outline"
        segs = _label_segments(self.raster.image(self.region_code, fill=-1), self.raster.extent)
        if len(segs):
            ax.add_collection(LineCollection(segs, colors=colour, linewidths=lw * 0.8))
        return "pixels"

    def label_regions(self, ax, text=None) -> None:
        n = max(len(self.regions), 1)
        fs = float(np.clip(10.0 - n / 8.0, 5.0, 9.0))
        for i, r in enumerate(self.regions):
            c = self.region_centroid(i)
            if c is None:
                continue
            ax.text(*c, text(r) if text else r.get("id"), ha="center", va="center", fontsize=fs,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.75})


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


def _kind_legend(ax, d: _Data, *, fractions=True) -> None:
    from matplotlib.patches import Patch

    fr = (d.m.get("classification") or {}).get("fractions") or {}
    handles = []
    for name in KINDS:
        share = fr.get(name)
        if share is None:
            share = float(np.mean(d.kind_code == KINDS.index(name)))
        label = f"{name} ({share:.1%})" if fractions else name
        handles.append(Patch(facecolor=d.colours[name], edgecolor="black", linewidth=0.4, label=label))
    _side_legend(ax, handles=handles)


def _plot_kinds(d: _Data, path: Path) -> None:
    fig = _figure()
    ax = _map_axes(fig, "Kind of every point (upward normal)")
    d.show(ax, d.kind_image())
    _kind_legend(ax, d)
    _save(fig, path)


def _plot_regions(d: _Data, path: Path) -> None:
    fig = _figure()
    mode = f" ({d.boundary} mode)" if d.boundary else ""
    ax = _map_axes(fig, f"Region boundaries{mode} over the kinds")
    d.show(ax, d.kind_image(lighten=0.45))
    how = d.draw_boundaries(ax)
    if d.sites is not None and len(d.sites) <= 3000:
        ax.scatter([s[0] for s in d.sites], [s[1] for s in d.sites], s=3, c="black", linewidths=0,
                   label="Voronoi sites")
    d.label_regions(ax)
    _kind_legend(ax, d, fractions=False)
    if how == "pixels":
        ax.text(0.0, -0.12, "boundaries from the per-point regions (no outlines in the manifest)",
                transform=ax.transAxes, fontsize=7, color="0.35")
    _save(fig, path)


def _cluster_centres(d: _Data):
    """Cluster centres ``[(u, v, kind, label)]`` and what they are, from the best source there is."""
    if d.centres is not None:
        return d.centres, "cluster centres"
    seg = d.m.get("segmentation") if isinstance(d.m.get("segmentation"), dict) else {}
    out = []
    for rep in seg.get("clusters") or []:
        if isinstance(rep, dict) and rep.get("kind") in KINDS:
            for c in rep.get("centres_uv") or []:
                if isinstance(c, (list, tuple)) and len(c) == 2:
                    out.append((float(c[0]), float(c[1]), rep["kind"], ""))
    if out:
        return out, "cluster centres"
    if d.sites is not None:
        return d.sites, "sites"
    for i, r in enumerate(d.regions):
        c = d.region_centroid(i)
        if c is not None:
            out.append((c[0], c[1], str(r.get("kind", "")), str(r.get("id"))))
    return out, "region centroids (no centres in the manifest)"


def _plot_clusters(d: _Data, path: Path) -> None:
    from scipy.spatial import cKDTree

    centres, what = _cluster_centres(d)
    label = np.full(len(d.kind_code), -1, dtype=np.int64)
    uv = np.column_stack([d.t["u"], d.t["v"]])
    ck = np.array([KINDS.index(c[2]) if c[2] in KINDS else -1 for c in centres], dtype=np.int64)
    cuv = np.array([(c[0], c[1]) for c in centres], float).reshape(-1, 2)
    for k in range(len(KINDS)):  # hard clusters: the nearest centre of the point's own kind
        sel, mine = np.nonzero(d.kind_code == k)[0], np.nonzero(ck == k)[0]
        if len(sel) and len(mine):
            label[sel] = mine[cKDTree(cuv[mine]).query(uv[sel])[1]]
    img = d.raster.image(label, fill=-1)
    rgba = np.zeros(img.shape + (4,))
    for i in range(len(centres)):  # shades of the kind's colour, neighbours told apart by white lines
        if ck[i] >= 0:
            rgba[img == i] = (*_lighten(d.colours[KINDS[ck[i]]], (0.15, 0.4, 0.6, 0.28, 0.5)[i % 5]), 1.0)
    fig = _figure()
    ax = _map_axes(fig, "Fuzzy c-means clusters per kind and their centres")
    d.show(ax, rgba)
    from matplotlib.collections import LineCollection

    ax.add_collection(LineCollection(_label_segments(img, d.raster.extent), colors="white", linewidths=0.6))
    size = float(np.clip(2000.0 / max(len(centres), 1), 4.0, 30.0))
    for k, name in enumerate(KINDS):
        m = ck == k
        if m.any():
            ax.scatter(cuv[m, 0], cuv[m, 1], s=size, c=[d.colours[name]], edgecolors="black", linewidths=0.7,
                       label=f"{name} ({int(m.sum())})", zorder=3)
    _side_legend(ax, title=what)
    _save(fig, path)


def _cam(r: dict) -> dict:
    return r.get("cam") if isinstance(r.get("cam"), dict) else {}


def _plot_tools(d: _Data, path: Path) -> bool:
    from matplotlib import colormaps
    from matplotlib.patches import Patch

    dia = [_cam(r).get("tool_diameter_mm") for r in d.regions]
    if not d.regions or any(not isinstance(x, (int, float)) for x in dia):
        return False
    sizes = sorted(set(float(x) for x in dia))
    cmap = colormaps["viridis"]
    col = {s: cmap(0.15 + 0.75 * (k / max(len(sizes) - 1, 1))) for k, s in enumerate(sizes)}
    img = d.raster.image(d.region_code, fill=-1)
    rgba = np.zeros(img.shape + (4,))
    for i, x in enumerate(dia):
        rgba[img == i] = col[float(x)]
    fig = _figure()
    ax = _map_axes(fig, "Ball-end tool per region (diameter)")
    d.show(ax, rgba)
    d.draw_boundaries(ax, colour="white", lw=0.8)
    d.label_regions(ax, text=lambda r: f"{r.get('id')}\n⌀{_cam(r).get('tool_diameter_mm'):g}")
    ids = {}
    for r in d.regions:
        ids.setdefault(float(_cam(r)["tool_diameter_mm"]), _cam(r).get("tool_id", ""))
    handles = [Patch(facecolor=col[s], label=f"⌀ {s:g} mm {ids.get(s) or ''}".rstrip()) for s in sizes]
    _side_legend(ax, handles=handles, title="tool")
    _save(fig, path)
    return True


def _plot_comparison(d: _Data, path: Path) -> bool:
    c = d.m.get("comparison")
    if not (isinstance(c, dict) and all(isinstance(c.get(k), dict) for k in ("whole", "segmented"))):
        return False
    w, s = c["whole"], c["segmented"]
    fig = _figure(7.6, 4.2)
    axes = fig.subplots(1, 2)
    for ax, key, unit, scale, label in ((axes[0], "length_mm", "m", 1e-3, "tool path length"),
                                        (axes[1], "time_s", "min", 1 / 60, "finishing time")):
        whole = float(w.get(key) or 0.0) * scale
        seg = float(s.get(key) or 0.0) * scale
        ax.bar(0, whole, color="0.6", edgecolor="black", linewidth=0.5, width=0.6)
        bottom = 0.0
        for r in d.regions:
            tp = r.get("toolpath") if isinstance(r.get("toolpath"), dict) else {}
            h = float(tp.get(key) or 0.0) * scale
            if h > 0:
                ax.bar(1, h, bottom=bottom, color=d.colours.get(str(r.get("kind")), (0.7, 0.7, 0.7)),
                       edgecolor="white", linewidth=0.4, width=0.6)
                bottom += h
        if seg > bottom * (1 + 1e-9):
            ax.bar(1, seg - bottom, bottom=bottom, color="white", edgecolor="black", hatch="///",
                   linewidth=0.5, width=0.6, label="transfers, tool changes")
        ax.set_xticks([0, 1])
        wd = w.get("tool_diameter_mm")
        ax.set_xticklabels([f"whole\n(⌀{wd:g} mm)" if isinstance(wd, (int, float)) else "whole",
                            f"segmented\n({len(d.regions)} regions)"])
        ax.set_ylabel(f"{label} ({unit})")
        red = c.get("path_reduction" if key == "length_mm" else "time_reduction")
        top = max(whole, seg)
        ax.text(0, whole, f"{whole:.3g}", ha="center", va="bottom", fontsize=8)
        ax.text(1, seg, f"{seg:.3g}" + (f"\n({-red:+.1%})" if isinstance(red, (int, float)) else ""),
                ha="center", va="bottom", fontsize=8)
        ax.set_ylim(0, top * 1.25 if top > 0 else 1)
        ax.set_title(label, fontsize=10)
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=d.colours[k], label=k) for k in KINDS]
    handles.append(Patch(facecolor="white", edgecolor="black", hatch="///", label="transfers, tool changes"))
    fig.subplots_adjust(bottom=0.2, wspace=0.3)
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncols=4, fontsize=8,
               frameon=False)
    fig.suptitle("Whole surface with one tool vs segmented (per region, its own tool)", fontsize=10)
    _save(fig, path)
    return True


def _plot_signed(d: _Data, values, path: Path, title: str, unit: str, linthresh: float | None,
                 *, boundaries: bool = True) -> bool:
    from matplotlib import colormaps
    from matplotlib.colors import Normalize, SymLogNorm

    vals = np.asarray(values, float)
    finite = np.isfinite(vals)
    if not finite.any():
        return False
    top = float(np.percentile(np.abs(vals[finite]), 99.5)) or float(np.abs(vals[finite]).max()) or 1.0
    ticks = None
    if linthresh is not None:
        lt = float(min(max(linthresh, top * 1e-4), top * 0.5))
        norm = SymLogNorm(linthresh=lt, linscale=0.6, vmin=-top, vmax=top, base=10)
        dec = 10.0 ** np.arange(math.ceil(math.log10(2.0 * lt)), math.floor(math.log10(top)) + 1)
        ticks = np.r_[-dec[::-1], 0.0, dec] if len(dec) else None
        scale = f"symmetric log scale, linear within ±{lt:.2g}"
    else:
        norm = Normalize(-top, top)
        scale = "linear scale"
    fig = _figure()
    ax = _map_axes(fig, f"{title}\n({scale}, clipped at ±{top:.2g} = 99.5th percentile of |value|)")
    cmap = colormaps["RdBu_r"].with_extremes(bad=_BLANK)
    img = np.ma.masked_invalid(d.raster.image(vals))
    im = ax.imshow(img, origin="lower", extent=d.raster.extent, cmap=cmap, norm=norm, interpolation="nearest")
    cb = fig.colorbar(im, ax=ax, extend="both", shrink=0.85, ticks=ticks)
    cb.set_label(unit)
    if boundaries:
        d.draw_boundaries(ax, colour="black", lw=0.4)
    _save(fig, path)
    return True


_CAPTIONS = {  # file: (title, caption)
    "kind_map.png": ("Kinds", "Convex (including planar), concave and saddle points, from the signs of "
                     "K and H of the fitted surface."),
    "regions.png": ("Regions", "Region boundaries (Voronoi cells of the sites, merged per kind in the "
                    "refined mode) over the kind map, with the region ids."),
    "clusters.png": ("Clusters", "Every point in the shade of its nearest cluster centre of its own kind "
                     "(its largest fuzzy membership: the clustering runs on u, v), and the centres, "
                     "coloured by kind."),
    "tools.png": ("Tools", "The ball-end mill chosen for every region (gouge-free: its radius stays under "
                  "the region's smallest concave radius)."),
    "comparison.png": ("Whole vs segmented", "Tool path length and finishing time of the whole surface "
                       "with one tool against the regions with their own tools (stacked per region)."),
    "K_map.png": ("Gaussian curvature", "K = k1 k2 of the fitted surface at every point (1/mm²); saddles "
                  "are K < 0."),
    "H_map.png": ("Mean curvature", "H = (k1 + k2) / 2 (1/mm), positive where the surface is concave "
                  "(upward normal)."),
    "deviation.png": ("Fit deviation", "Measured z minus the fitted surface at every point (µm): noise "
                      "should look like noise."),
}


def _write_plots(d: _Data, plots: Path) -> list[tuple[str, str, str]]:
    """Draw every plot the data allows; ``[(file, title, caption), ...]`` in page order."""
    plots.mkdir(parents=True, exist_ok=True)
    cls = d.m.get("classification") or {}
    pk = cls.get("planar_curvature_per_mm") if isinstance(cls, dict) else None
    pk = float(pk) if isinstance(pk, (int, float)) and pk > 0 else None
    made = []

    def add(name, title, caption, ok=True):
        if ok:
            made.append((name, title, caption))

    _plot_kinds(d, plots / "kind_map.png")
    add("kind_map.png", *_CAPTIONS["kind_map.png"])
    _plot_regions(d, plots / "regions.png")
    add("regions.png", *_CAPTIONS["regions.png"])
    _plot_clusters(d, plots / "clusters.png")
    add("clusters.png", *_CAPTIONS["clusters.png"])
    add("tools.png", *_CAPTIONS["tools.png"], _plot_tools(d, plots / "tools.png"))
    add("comparison.png", *_CAPTIONS["comparison.png"], _plot_comparison(d, plots / "comparison.png"))
    kk = None if pk is None else pk * pk
    ok = _plot_signed(d, d.t["K"], plots / "K_map.png", "Gaussian curvature K", "K (1/mm²)", kk)
    add("K_map.png", *_CAPTIONS["K_map.png"], ok)
    ok = _plot_signed(d, d.t["H"], plots / "H_map.png", "Mean curvature H", "H (1/mm)", pk)
    add("H_map.png", *_CAPTIONS["H_map.png"], ok)
    if "z_fit" in d.t:
        dev = (np.asarray(d.t["z"], float) - np.asarray(d.t["z_fit"], float)) * 1e3
        ok = _plot_signed(d, dev, plots / "deviation.png", "Deviation of the points from the fit",
                          "z − z_fit (µm)", None, boundaries=False)
        add("deviation.png", *_CAPTIONS["deviation.png"], ok)
    return made


# ------------------------------------------------------------------------------------------------
# HTML
# ------------------------------------------------------------------------------------------------
def _num_cell(value, key: str, *, digits: int = 4, scale: float = 1.0, pct: bool = False) -> str:
    """A table cell with the display value and the exact manifest value (``data-value``)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        return f'<td class="num" data-key="{html.escape(key)}" data-value="">–</td>'
    shown = value * (100.0 if pct else scale)
    text = f"{shown:.{digits}g}" if abs(shown) >= 1e-3 or shown == 0 else f"{shown:.3e}"
    if pct:
        text = f"{shown:.{max(digits - 2, 1)}f} %"
    elif isinstance(value, int):
        text = f"{value:d}"
    return f'<td class="num" data-key="{html.escape(key)}" data-value="{value!r}">{text}</td>'


def _text_cell(value, key: str = "") -> str:
    k = f' data-key="{html.escape(key)}"' if key else ""
    return f"<td{k}>{html.escape('' if value is None else str(value))}</td>"


def _table(headers: list[str], rows: list[list[str]], cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "\n".join(f"<tr>{''.join(r)}</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>\n{body}\n</tbody></table>'


def _swatch(rgb) -> str:
    r, g, b = (int(round(c * 255)) for c in rgb[:3])
    return f'<span class="sw" style="background:#{r:02x}{g:02x}{b:02x}"></span>'


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1d1d1f;
background:#fafafa}
header{background:#1f2933;color:#fff;padding:18px 32px}
header h1{margin:0 0 4px;font-size:22px;font-weight:600}
header p{margin:0;color:#cbd2d9;font-size:14px}
main{padding:8px 32px 40px;max-width:1500px}
h2{font-size:17px;margin:28px 0 8px;border-bottom:1px solid #d9dde1;padding-bottom:4px}
table{border-collapse:collapse;font-size:13px;background:#fff;margin:4px 0 8px}
th,td{border:1px solid #d9dde1;padding:3px 8px;white-space:nowrap}
th{white-space:normal}
th{background:#eef1f4;font-weight:600;text-align:left}
td.num{text-align:right;font-variant-numeric:tabular-nums}
.sw{display:inline-block;width:11px;height:11px;border:1px solid #555;margin-right:5px;vertical-align:-1px}
.kpi{display:flex;gap:14px;flex-wrap:wrap;margin:16px 0}
.kpi div{background:#fff;border:1px solid #d9dde1;border-radius:6px;padding:8px 14px;min-width:120px}
.kpi b{display:block;font-size:20px}
.kpi span{font-size:12px;color:#52606d}
.plots{display:grid;grid-template-columns:repeat(auto-fill,minmax(520px,1fr));gap:18px}
figure{margin:0;background:#fff;border:1px solid #d9dde1;border-radius:6px;padding:8px}
figure img{width:100%;height:auto}
figcaption{font-size:13px;color:#3e4c59;margin-top:4px}
.note{font-size:12px;color:#616e7c}
"""


def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _html(m: dict, d: _Data, plots: list[tuple[str, str, str]]) -> str:
    inp = m.get("input") if isinstance(m.get("input"), dict) else {}
    fit = m.get("fit") if isinstance(m.get("fit"), dict) else {}
    comp = m.get("comparison") if isinstance(m.get("comparison"), dict) else None
    name = str(inp.get("path") or "")
    name = Path(name).name if name and not name.startswith("<") else "in-memory cloud"
    kinds = {k: sum(1 for r in d.regions if r.get("kind") == k) for k in KINDS}
    subtitle = (f"{inp.get('points', len(d.t['u']))} points, {len(d.regions)} regions "
                f"({', '.join(f'{v} {k}' for k, v in kinds.items())})")
    kpi = [(f"{len(d.regions)}", "regions")]
    if isinstance(m.get("surface_area_mm2"), (int, float)):
        kpi.append((f"{m['surface_area_mm2']:.1f} mm²", "surface area"))
    if isinstance(fit.get("rms_deviation_mm"), (int, float)):
        kpi.append((f"{fit['rms_deviation_mm'] * 1e3:.2f} µm", "rms deviation of the fit"))
    for key, what in (("time_reduction", "finishing time"), ("path_reduction", "tool path")):
        red = (comp or {}).get(key)
        if isinstance(red, (int, float)):  # a negative reduction is an increase: say so
            kpi.append((f"{abs(red):.1%}", f"{what} {'saved' if red >= 0 else 'added'} by segmenting"))
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>freeseg_cad report: {html.escape(name)}</title><style>{_CSS}</style></head><body>",
        f"<header><h1>freeseg_cad report: {html.escape(name)}</h1>",
        f"<p>{html.escape(subtitle)}</p></header><main>",
        '<div class="kpi">' + "".join(f"<div><b>{html.escape(a)}</b><span>{html.escape(b)}</span></div>"
                                      for a, b in kpi) + "</div>",
    ]
    # input and fit
    rows = [[_text_cell(inp.get("path"), "input.path"), _num_cell(inp.get("points"), "input.points"),
             _text_cell((inp.get("sha256") or "")[:16], "")]]
    parts.append("<h2>Input</h2>" + _table(["file", "points", "sha256 (first 16 hex)"], rows))
    fr = [[_num_cell(fit.get("max_deviation_mm"), "fit.max_deviation_mm", scale=1e3),
           _num_cell(fit.get("rms_deviation_mm"), "fit.rms_deviation_mm", scale=1e3),
           _num_cell(fit.get("max_between_samples_mm"), "fit.max_between_samples_mm", scale=1e3),
           _text_cell(" × ".join(str(x) for x in fit.get("degree") or []), "fit.degree"),
           _text_cell(" × ".join(str(x) for x in fit.get("poles") or []), "fit.poles"),
           _text_cell(fit.get("layout"), "fit.layout"), _num_cell(fit.get("outliers"), "fit.outliers"),
           _num_cell(m.get("surface_area_mm2"), "surface_area_mm2", digits=7)]]
    parts.append("<h2>Fit</h2>" + _table(
        ["max deviation (µm)", "rms deviation (µm)", "max between samples (µm)", "degree (u × v)",
         "poles (u × v)", "layout", "outliers (points)", "surface area (mm²)"], fr))
    cls = m.get("classification") if isinstance(m.get("classification"), dict) else {}
    frac = cls.get("fractions") if isinstance(cls.get("fractions"), dict) else {}
    crow = [[f"<td>{_swatch(d.colours[k])}{k}</td>",
             _num_cell(frac.get(k), f"classification.fractions.{k}", pct=True),
             _num_cell(kinds[k], ""),
             _num_cell(sum(float(r.get("area_mm2") or 0) for r in d.regions if r.get("kind") == k), "",
                       digits=6)] for k in KINDS]
    note = ""
    if isinstance(cls.get("planar_curvature_per_mm"), (int, float)):
        note = (f'<p class="note">Planar below |k| = {cls["planar_curvature_per_mm"]:.3g} /mm '
                "(reported as convex). " + html.escape(str(cls.get("rule", ""))) + "</p>")
    heads = ["kind", "points (share)", "regions", "region area (mm²)"]
    parts.append("<h2>Classification</h2>" + _table(heads, crow) + note)
    # regions
    rrows = []
    for i, r in enumerate(d.regions):
        cam = _cam(r)
        tp = r.get("toolpath") if isinstance(r.get("toolpath"), dict) else {}
        k = f"regions.{i}"
        rrows.append([
            _text_cell(r.get("id"), f"{k}.id"),
            f'<td data-key="{k}.kind">{_swatch(d.colours.get(str(r.get("kind")), (0.7, 0.7, 0.7)))}'
            f'{html.escape(str(r.get("kind")))}</td>',
            _num_cell(r.get("area_mm2"), f"{k}.area_mm2", digits=6),
            _num_cell(r.get("points"), f"{k}.points"),
            _num_cell(r.get("purity"), f"{k}.purity", pct=True),
            _num_cell(r.get("min_radius_of_curvature_mm"), f"{k}.min_radius_of_curvature_mm"),
            _text_cell(cam.get("tool_id") or cam.get("tool_type"), f"{k}.cam.tool_id"),
            _num_cell(cam.get("tool_diameter_mm"), f"{k}.cam.tool_diameter_mm"),
            _num_cell(cam.get("spindle_rpm"), f"{k}.cam.spindle_rpm", digits=6),
            _num_cell(cam.get("feed_mm_min"), f"{k}.cam.feed_mm_min", digits=6),
            _num_cell(cam.get("stepover_mm"), f"{k}.cam.stepover_mm"),
            _num_cell(cam.get("scallop_height_mm"), f"{k}.cam.scallop_height_mm"),
            _num_cell(cam.get("depth_of_cut_mm"), f"{k}.cam.depth_of_cut_mm"),
            _num_cell(tp.get("length_mm"), f"{k}.toolpath.length_mm", digits=6),
            _num_cell(tp.get("time_s"), f"{k}.toolpath.time_s", digits=5),
        ])
    parts.append("<h2>Regions</h2>" + _table(
        ["region", "kind", "area (mm²)", "points", "purity", "min concave radius (mm)", "tool", "tool ⌀ (mm)",
         "spindle (rpm)", "feed (mm/min)", "step-over (mm)", "scallop (mm)", "depth of cut (mm)",
         "path length (mm)", "time (s)"], rrows, "regions"))
    # comparison
    if comp and isinstance(comp.get("whole"), dict) and isinstance(comp.get("segmented"), dict):
        w, s = comp["whole"], comp["segmented"]
        crows = [
            [_text_cell("whole surface"),
             _num_cell(w.get("tool_diameter_mm"), "comparison.whole.tool_diameter_mm"),
             _num_cell(w.get("length_mm"), "comparison.whole.length_mm", digits=6),
             _num_cell(w.get("time_s"), "comparison.whole.time_s", digits=6),
             _num_cell(w.get("tool_changes"), "comparison.whole.tool_changes")],
            [_text_cell("segmented"), _text_cell("per region"),
             _num_cell(s.get("length_mm"), "comparison.segmented.length_mm", digits=6),
             _num_cell(s.get("time_s"), "comparison.segmented.time_s", digits=6),
             _num_cell(s.get("tool_changes"), "comparison.segmented.tool_changes")],
            [_text_cell("reduction"), _text_cell(""),
             _num_cell(comp.get("path_reduction"), "comparison.path_reduction", pct=True),
             _num_cell(comp.get("time_reduction"), "comparison.time_reduction", pct=True), _text_cell("")],
        ]
        parts.append("<h2>Whole vs segmented finishing</h2>" + _table(
            ["", "tool ⌀ (mm)", "path length (mm)", "time (s)", "tool changes"], crows))
    else:
        parts.append('<h2>Whole vs segmented finishing</h2><p class="note">No tool paths were computed '
                     "(--no-toolpaths): no comparison.</p>")
    # plots
    parts.append('<h2>Plots</h2><div class="plots">')
    for fname, title, caption in plots:
        t = html.escape(title)
        parts.append(f'<figure><a href="plots/{fname}"><img src="plots/{fname}" alt="{t}"></a>'
                     f"<figcaption><b>{html.escape(title)}.</b> {html.escape(caption)}</figcaption></figure>")
    parts.append("</div>")
    t = m.get("timings_s") if isinstance(m.get("timings_s"), dict) else {}
    if t:
        parts.append("<h2>Run time</h2>" + _table(
            [f"{k} (s)" for k in t], [[_num_cell(v, f"timings_s.{k}", digits=3) for k, v in t.items()]]))
    gen = html.escape(str(m.get("generator", "freeseg_cad")))
    parts.append(f'<p class="note">Written by {gen}. Plots are in plots/; the numbers are those of '
                 "manifest.json (every number cell carries its exact value in data-value).</p>"
                 "</main></body></html>")
    return "\n".join(parts) + "\n"


# ------------------------------------------------------------------------------------------------
# public
# ------------------------------------------------------------------------------------------------
def write_report(folder: str | Path, manifest: dict, res=None) -> Path:
    """Write ``folder/report.html`` and ``folder/plots/*.png``.

    Parameters
    ----------
    folder : path
        An OUTDIR (or the exporter's temporary folder); must exist.
    manifest : dict
        The manifest (DESIGN.md).
    res : SegmentationResult, optional
        Source of the per-point table; without it ``folder/points.csv`` is read.

    Returns
    -------
    Path
        ``folder/report.html``.
    """
    folder = Path(folder)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("regions"), list):
        raise InputError("write_report: the manifest must be a dict with a 'regions' list (DESIGN.md)")
    table = _table_from_result(res) if res is not None else read_points_table(folder / "points.csv")
    d = _Data(manifest, table)
    plots = _write_plots(d, folder / "plots")
    out = folder / "report.html"
    out.write_text(_html(manifest, d, plots), encoding="utf-8")
    return out


def _read_manifest(path: Path) -> dict:
    if not path.is_file():
        raise InputError(f"{path}: no such file; give an OUTDIR written by `freeseg segment`")
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: line {exc.lineno}: not valid JSON ({exc.msg}); "
                         + _REWRITE) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc}); {_REWRITE}") from exc
    if not isinstance(m, dict) or m.get("format") != "freeseg-manifest":
        raise InputError(f"{path}: not a freeseg manifest (no \"format\": \"freeseg-manifest\"); "
                         "give an OUTDIR written by `freeseg segment`")
    regions = m.get("regions")
    if not isinstance(regions, list) or not all(isinstance(r, dict) and "id" in r for r in regions):
        raise InputError(f"{path}: \"regions\" must be a list of objects with an \"id\"; "
                         + _REWRITE)
    return m


def rebuild_report(outdir: str | Path) -> Path:
    """Rebuild ``report.html`` and ``plots/`` of an OUTDIR from its manifest.json and points.csv.

    The new files are drawn in a temporary folder inside OUTDIR and moved into place when complete;
    an old ``plots/`` is replaced.

    Returns
    -------
    Path
        ``OUTDIR/report.html``.

    Raises
    ------
    InputError
        OUTDIR, manifest.json or points.csv missing or malformed, or a points.csv whose row count
        differs from the manifest's.
    """
    out = Path(outdir)
    if not out.is_dir():
        raise InputError(f"{out}: no such folder; give an OUTDIR written by `freeseg segment`")
    m = _read_manifest(out / "manifest.json")
    table = read_points_table(out / "points.csv")
    n = _get(m, "input", "points")
    if isinstance(n, int) and n != len(table["u"]):
        raise InputError(f"{out / 'points.csv'}: {len(table['u'])} rows but manifest.json says {n} points; "
                         "the two files are from different runs: " + _REWRITE)
    tmp = Path(tempfile.mkdtemp(prefix=".report-", dir=out))
    try:
        d = _Data(m, table)
        plots = _write_plots(d, tmp / "plots")
        (tmp / "report.html").write_text(_html(m, d, plots), encoding="utf-8")
        old = out / "plots"
        if old.exists():
            shutil.rmtree(old)
        os.replace(tmp / "plots", old)
        os.replace(tmp / "report.html", out / "report.html")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out / "report.html"
