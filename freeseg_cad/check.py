"""``freeseg check OUTDIR``: an output folder checked against its own format (docs/format.md).

What :func:`check_outdir` verifies, each check a list of problems (an empty list passes):

- ``manifest``: manifest.json is a freeseg manifest with the required keys (:mod:`freeseg_cad.manifest`);
- ``points``: points.csv has one row per input point with known region ids and the manifest's counts;
- ``sheet``: setup_sheet.csv has one row per region, in order;
- ``regions``: every region STEP file reads back (OpenCascade's XCAF reader) with its name, a colour and
  every attribute of the manifest (numbers as numbers, equal to 1e-9), its faces valid
  (``BRepCheck_Analyzer``) and of the manifest's area (1e-6 relative);
- ``tiling``: the region areas sum to the surface area (1e-5 relative) and, sewn at 1e-3 mm, the faces
  leave free edges only on the part's boundary (the manifest's outline rings, or the xy box) and no edge
  in three faces (no gap, no overlap);
- ``assembly``: assembly.step names every region as a component carrying its attributes, and colours
  every kind;
- ``boundaries``: every region's ``boundaries/Rxx.dxf`` is closed, in mm, on the region's layer and
  encloses the manifest's ``area_xy_mm2`` (1e-6 relative);
- ``cam``: every region's ball is gouge-free for its minimum concave radius unless the region reports
  rest areas; the comparison's reductions are what its times give;
- ``classify`` (with a truth file): the kinds against exact kinds, as the figures ``kinds_all``,
  ``kinds_away`` (farther than 2 mm from a change of kind) and ``h_rel_rms``.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .constants import KINDS
from .manifest import Manifest, read_manifest

__all__ = ["CheckReport", "check_outdir", "classify_figures"]


@dataclass(frozen=True)
class CheckReport:
    """Problems per check and the figures measured.

    Attributes
    ----------
    problems : dict of str -> list of str
        Per check name, what is wrong (empty: the check passed).
    figures : dict of str -> float
        ``area_rel_error``, ``free_edges``, ``free_edges_inside``, ``multiple_edges``, ... and the
        classification figures with a truth file.
    """

    problems: dict = field(default_factory=dict)
    figures: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not any(self.problems.values())

    def lines(self) -> list[str]:
        """One line per check: ``ok`` or its first problems."""
        out = []
        for name, probs in self.problems.items():
            if probs:
                out += [f"{name}: {p}" for p in probs[:5]] + (
                    [f"{name}: ... {len(probs) - 5} more"] if len(probs) > 5 else []
                )
            else:
                out.append(f"{name}: ok")
        return out


def _check_points(out: Path, man: Manifest) -> list[str]:
    from .points_csv import read_points_table

    p = read_points_table(out / "points.csv", columns=("x", "y", "kind", "region"))
    n = len(p["x"])
    probs = []
    if man.input.get("points") not in (None, n):
        probs.append(f"points.csv has {n} rows, the manifest says {man.input['points']} points")
    ids, counts = np.unique(p["region"].astype(str), return_counts=True)
    known = {r.id for r in man.regions}
    unknown = sorted(set(ids) - known)
    if unknown:
        probs.append(f"points.csv names regions not in the manifest: {unknown[:5]}")
    have = dict(zip(ids.tolist(), counts.tolist(), strict=True))
    bad = [r.id for r in man.regions if have.get(r.id, 0) != r.points]
    if bad:
        probs.append(f"the manifest's point counts differ from points.csv for {bad[:5]}")
    odd = sorted(set(np.unique(p["kind"].astype(str)).tolist()) - set(KINDS))
    if odd:
        probs.append(f"points.csv has unknown kinds {odd[:3]}")
    return probs


def _check_sheet(out: Path, man: Manifest) -> list[str]:
    path = out / "setup_sheet.csv"
    if not path.is_file():
        return ["no setup_sheet.csv"]
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    ids = [r.get("region") for r in rows]
    if ids != [r.id for r in man.regions]:
        return [
            f"setup_sheet.csv lists regions {ids[:5]}..., the manifest {[r.id for r in man.regions][:5]}..."
        ]
    return []


def _same(a, b) -> bool:
    if isinstance(b, (int, float)) and not isinstance(b, bool):
        return isinstance(a, (int, float)) and math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-9)
    return str(a) == str(b)


def _check_regions(out: Path, man: Manifest, faces_of: dict) -> list[str]:
    from .occ.inspect import face_report
    from .occ.step import read_step_metadata

    probs = []
    for r in man.regions:
        path = out / r.step
        if not path.is_file():
            probs.append(f"{r.id}: {r.step} is missing")
            continue
        meta = read_step_metadata(path)
        if r.id not in meta.names:
            probs.append(f"{r.id}: not among the STEP names {meta.names[:4]}")
        if meta.n_coloured_labels == 0:
            probs.append(f"{r.id}: no colour in {r.step}")
        for k, v in r.step_attributes().items():
            if k not in meta.attributes:
                probs.append(f"{r.id}: attribute {k} missing from {r.step}")
            elif isinstance(v, (int, float)) and not isinstance(meta.attributes[k], (int, float)):
                probs.append(f"{r.id}: attribute {k}={meta.attributes[k]!r} is stored as text, not a number")
            elif not _same(meta.attributes[k], v):
                probs.append(f"{r.id}: attribute {k}={meta.attributes[k]!r} in STEP, {v!r} in the manifest")
        faces = [f.wrapped for f in meta.faces]
        faces_of[r.id] = faces
        valid, areas = face_report(faces)
        if not len(faces):
            probs.append(f"{r.id}: {r.step} holds no face")
        elif not valid.all():
            probs.append(f"{r.id}: {int((~valid).sum())} of {len(faces)} faces not valid (BRepCheck)")
        a = float(areas.sum())
        if abs(a - r.area_mm2) > 1e-6 * max(a, 1.0):
            probs.append(f"{r.id}: STEP area {a:.6f} mm² vs manifest {r.area_mm2:.6f} mm²")
    return probs


def _boundary_distance(points: np.ndarray, man: Manifest, box) -> np.ndarray:
    """xy distance of points to the part's boundary: the outline rings, else the faces' xy box."""
    rings = []
    if man.outline:
        rings = [
            np.asarray(r, float)
            for r in [man.outline.get("outer") or [], *(man.outline.get("holes") or [])]
            if len(r) >= 3
        ]
    if not rings:
        x0, x1, y0, y1 = box
        return np.minimum.reduce(
            [abs(points[:, 0] - x0), abs(points[:, 0] - x1), abs(points[:, 1] - y0), abs(points[:, 1] - y1)]
        )
    import shapely

    lines = shapely.MultiLineString([np.vstack([r, r[:1]]) for r in rings])  # rings of any lengths
    return shapely.distance(lines, shapely.points(points[:, :2]))


def _check_tiling(man: Manifest, faces_of: dict, figures: dict) -> list[str]:
    from .occ.inspect import face_report, free_edges

    faces = [f for r in man.regions for f in faces_of.get(r.id, [])]
    if not faces:
        return ["no faces to check"]
    _, areas = face_report(faces)
    err = abs(float(areas.sum()) - man.surface_area_mm2) / man.surface_area_mm2
    free, multiple, length = free_edges(faces)
    zero = np.asarray((man.machining or {}).get("program_zero_mm") or [0.0, 0.0, 0.0], float)
    free = [np.asarray(e, float) + zero for e in free]  # STEP at program zero, the outline in the cloud
    if len(man.domain_uv) == 4:
        box = tuple(man.domain_uv)
    else:  # the free edges' own xy box
        pts = np.concatenate(free) if free else np.zeros((1, 3))
        box = (pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max())
    inside = sum(bool((_boundary_distance(e, man, box) > 1e-2).any()) for e in free)
    figures.update(
        area_rel_error=err,
        free_edges=len(free),
        free_edges_inside=inside,
        multiple_edges=multiple,
        free_length_mm=length,
    )
    probs = []
    if err > 1e-5:
        probs.append(
            f"region areas sum to {areas.sum():.4f} mm², the surface is {man.surface_area_mm2:.4f} "
            f"(relative error {err:.1e})"
        )
    if inside:
        probs.append(f"{inside} free edges lie inside the part (gaps between regions)")
    if multiple:
        probs.append(f"{multiple} edges are shared by three or more faces (overlaps)")
    if not free:
        probs.append("no free edge at all: the faces do not form an open surface")
    return probs


def _check_boundaries(out: Path, man: Manifest) -> list[str]:
    """Each region's DXF: on its own layer, in mm, closed, enclosing the manifest's ``area_xy_mm2``."""
    import shapely

    from .dxf import read_region_dxf

    probs = []
    for r in man.regions:
        rel = r.extra.get("boundary_dxf")
        if rel is None:
            continue
        path = out / rel
        if not path.is_file():
            probs.append(f"{r.id}: {rel} is missing")
            continue
        d = read_region_dxf(path)
        if d.layer != r.id or d.units != 4 or not d.closed:
            probs.append(f"{r.id}: {rel} has layer {d.layer!r}, units {d.units}, closed {d.closed}")
        area = float(shapely.Polygon(d.outer, list(d.holes)).area)
        want = r.extra.get("area_xy_mm2")
        if want is not None and abs(area - want) > 1e-6 * max(abs(want), 1.0):
            probs.append(f"{r.id}: {rel} encloses {area:.6f} mm², the manifest says {want:.6f}")
    return probs


def _check_assembly(out: Path, man: Manifest) -> list[str]:
    from .occ.step import read_step_metadata

    path = out / "assembly.step"
    if not path.is_file():
        return ["no assembly.step"]
    meta = read_step_metadata(path)
    probs = []
    missing = [r.id for r in man.regions if r.id not in meta.names]
    if missing:
        probs.append(f"assembly.step lacks the names {missing[:5]}")
    for r in man.regions:
        got = meta.attributes_by_name.get(r.id)
        if got is None:
            probs.append(f"assembly.step: component {r.id} carries no attributes")
            continue
        bad = [k for k, v in r.step_attributes().items() if k not in got or not _same(got[k], v)]
        if bad:
            probs.append(f"assembly.step: component {r.id} differs from the manifest in {bad[:4]}")
    kinds = {r.kind for r in man.regions}
    if meta.n_coloured_labels < len(kinds):
        probs.append(f"assembly.step has {meta.n_coloured_labels} coloured labels for {len(kinds)} kinds")
    return probs


def _check_cam(man: Manifest) -> list[str]:
    probs = []
    for r in man.regions:
        cam = r.cam
        if cam is None:
            continue
        rmin = r.min_radius_of_curvature_mm
        rest = cam.get("rest_area_mm2") or 0.0
        if rmin is not None and cam["tool_diameter_mm"] / 2 > rmin * (1 + 1e-9) and not rest > 0:
            probs.append(
                f"{r.id}: ball radius {cam['tool_diameter_mm'] / 2:g} mm > min concave radius "
                f"{rmin:.4g} mm with no rest area reported"
            )
    c = man.comparison
    if c:
        w, s = c.get("whole") or {}, c.get("segmented") or {}
        if w.get("time_s") and s.get("time_s") is not None:
            tr = 1 - s["time_s"] / w["time_s"]
            if not math.isclose(tr, c.get("time_reduction", float("nan")), rel_tol=1e-6, abs_tol=1e-9):
                probs.append(
                    f"time_reduction {c.get('time_reduction')} is not 1 - segmented/whole = {tr:.6f}"
                )
    return probs


def classify_figures(out: Path, truth: str | Path, *, planar_k: float = 2e-3) -> dict:
    """Kinds of points.csv against a truth file (``x, y, K, H, k1, k2, cls`` per point, input order).

    Returns ``kinds_all`` (a point within 1 mm of a change of kind may take any kind found within 1 mm),
    ``kinds_away`` (points farther than 2 mm from a change of kind: their own kind; near-planar points,
    both principal curvatures under ``planar_k`` 1/mm, may be convex) and ``h_rel_rms`` (RMS of H
    error over RMS of H).
    """
    from scipy.spatial import cKDTree

    from .points_csv import read_points_table

    t = np.load(truth)
    p = read_points_table(out / "points.csv", columns=("x", "y", "H", "kind"))
    got = np.array([KINDS.index(k) if k in KINDS else -1 for k in p["kind"]])
    if len(got) != len(t["cls"]):
        raise ValueError(f"points.csv has {len(got)} rows, the truth {len(t['cls'])}")
    cls = t["cls"]
    xy = np.column_stack([t["x"], t["y"]])
    away = np.full(len(cls), np.inf)
    for c in range(3):
        other = xy[cls != c]
        if len(other):
            away[cls == c] = cKDTree(other).query(xy[cls == c])[0]
    near_planar = np.maximum(np.abs(t["k1"]), np.abs(t["k2"])) < planar_k
    strict = (got == cls) | (near_planar & (got == 0))
    tolerant = strict.copy()
    for c in range(3):
        pts = xy[cls == c]
        if len(pts):
            d, _ = cKDTree(pts).query(xy, distance_upper_bound=1.0 + 1e-9)
            tolerant |= (got == c) & np.isfinite(d)
    far = away > 2.0
    h_rel = float(np.sqrt(np.mean((p["H"] - t["H"]) ** 2)) / max(np.sqrt(np.mean(t["H"] ** 2)), 1e-300))
    return {
        "kinds_all": float(tolerant.mean()),
        "kinds_away": float(strict[far].mean()) if far.any() else 1.0,
        "h_rel_rms": h_rel,
    }


def check_outdir(
    outdir: str | Path, *, truth: str | Path | None = None, geometry: bool = True
) -> CheckReport:
    """Check an OUTDIR written by ``freeseg segment`` (see the module notes).

    Parameters
    ----------
    outdir : path
    truth : path, optional
        Exact kinds (``freeseg workpiece --truth``): adds the ``classify`` figures.
    geometry : bool
        Read the STEP files back (OpenCascade): the ``regions``, ``tiling`` and ``assembly`` checks.

    Returns
    -------
    CheckReport

    Raises
    ------
    InputError
        No OUTDIR, or a manifest.json that is not a freeseg manifest.
    """
    out = Path(outdir)
    man = read_manifest(out)
    problems: dict[str, list[str]] = {"manifest": [] if man.regions else ["the manifest has no regions"]}
    figures: dict[str, float] = {}
    problems["points"] = _check_points(out, man)
    problems["sheet"] = _check_sheet(out, man)
    if geometry:
        faces_of: dict = {}
        problems["regions"] = _check_regions(out, man, faces_of)
        problems["tiling"] = _check_tiling(man, faces_of, figures)
        problems["assembly"] = _check_assembly(out, man)
    problems["boundaries"] = _check_boundaries(out, man)
    problems["cam"] = _check_cam(man)
    if truth is not None:
        # near-planar: under 2e-3 /mm (radii over 500 mm), or under the run's own (scale-aware) tolerance
        pk = max(2e-3, float(man.classification.get("planar_curvature_per_mm") or 0.0))
        figures.update(classify_figures(out, truth, planar_k=pk))
        probs = []
        if figures["kinds_away"] < 0.99:
            probs.append(f"kinds beyond 2 mm of a change agree for {figures['kinds_away']:.2%} (< 99 %)")
        if figures["kinds_all"] < 0.97:
            probs.append(f"kinds agree for {figures['kinds_all']:.2%} overall (< 97 %)")
        if figures["h_rel_rms"] > 0.05:
            probs.append(f"H relative RMS error {figures['h_rel_rms']:.3f} (> 0.05)")
        problems["classify"] = probs
    return CheckReport(problems, figures)
