"""The manifest's schema: what ``manifest.json`` holds, as frozen dataclasses.

One typed description of the output, from which ``manifest.json`` (:meth:`Manifest.to_json`), the
STEP attributes (:meth:`RegionRecord.step_attributes`), the setup sheet (:mod:`freeseg_cad.sheet`)
and the report are derived, matched by region id. :meth:`Manifest.from_json` reads a manifest back
and checks it once, with errors that name the file and the key. docs/format.md documents every key
with its unit and meaning.

The CAM objects (``cam``, ``toolpath``, ``comparison``, ``verification``, ``machining``) are made by
their own stages' result types (:mod:`freeseg_cad.cam`, :mod:`freeseg_cad.verify`); here they are the
JSON objects those give, checked for the keys this project's readers rely on.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .constants import KINDS
from .errors import InputError
from .notices import Notice

__all__ = ["Manifest", "RegionRecord", "read_manifest", "FORMAT", "VERSION"]

FORMAT = "freeseg-manifest"
VERSION = 1
#: Keys a region's ``cam`` object must have (docs/format.md; :meth:`RegionRecord.from_json` refuses a
#: ``cam`` without them).
CAM_KEYS = (
    "tool_type",
    "tool_diameter_mm",
    "spindle_rpm",
    "feed_mm_min",
    "stepover_mm",
    "scallop_height_mm",
    "depth_of_cut_mm",
)
_REWRITE = "rewrite the OUTDIR with `freeseg segment`"


def _num(x):
    """A finite float, or None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def jsonable(x):
    """``x`` as JSON values: numpy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return str(x)


@dataclass(frozen=True)
class RegionRecord:
    """One entry of the manifest's ``regions`` (docs/format.md, "regions").

    Attributes
    ----------
    id, kind : str
    area_mm2 : float
        Surface area of the region's face.
    points : int
    purity : float
    min_radius_of_curvature_mm : float or None
        None where the region curves nowhere concavely.
    centroid_uv : (2,) list of float
    outline_uv : list of rings
        Outer ring first, then the holes, each a list of [u, v] (= [x, y]), mm.
    cam, toolpath : dict or None
        The CAM parameters and tool-path figures (None without a plan / without tool paths).
    extra : dict
        Further keys of the entry (``area_xy_mm2``, ``boundary_dxf``, ...), kept in order.
    """

    id: str
    kind: str
    area_mm2: float
    points: int
    purity: float
    min_radius_of_curvature_mm: float | None
    centroid_uv: list
    outline_uv: list
    cam: dict | None = None
    toolpath: dict | None = None
    extra: dict = field(default_factory=dict)

    @property
    def step(self) -> str:
        return f"regions/{self.id}.step"

    @property
    def gcode(self) -> str | None:
        return f"toolpaths/{self.id}.nc" if self.toolpath is not None else None

    def step_attributes(self) -> dict:
        """The CAx-IF user-defined attributes of the region's STEP products (its region file and its
        assembly component): id, kind and every cam key with a value (integers as integers; nulls
        and lists stay in the manifest only; :func:`freeseg_cad.occ.step.region_attributes`)."""
        from .occ.step import region_attributes

        return region_attributes(self.id, self.kind, self.cam)

    def to_json(self) -> dict:
        d = {
            "id": self.id,
            "kind": self.kind,
            "step": self.step,
            "area_mm2": float(self.area_mm2),
            "points": int(self.points),
            "purity": float(self.purity),
            "min_radius_of_curvature_mm": _num(self.min_radius_of_curvature_mm),
            "centroid_uv": [float(a) for a in self.centroid_uv],
            "outline_uv": self.outline_uv,
            **self.extra,
        }
        if self.cam is not None:
            d["cam"] = jsonable(self.cam)
            d["toolpath"] = None if self.toolpath is None else jsonable(self.toolpath)
            if self.gcode:
                d["gcode"] = self.gcode
        return d

    @classmethod
    def from_json(cls, d, where: str) -> RegionRecord:
        """Check and read one region entry; ``where`` names it in errors (``"manifest.json: regions[2]"``)."""
        if not isinstance(d, dict):
            raise InputError(f"{where}: a region must be an object; {_REWRITE}")
        _need(d, where, id=str, kind=str, area_mm2=(int, float), points=int, purity=(int, float))
        if d["kind"] not in KINDS:
            raise InputError(f"{where}.kind: {d['kind']!r} is not one of {', '.join(KINDS)}; {_REWRITE}")
        rmin = d.get("min_radius_of_curvature_mm")
        if rmin is not None and not isinstance(rmin, (int, float)):
            raise InputError(f"{where}.min_radius_of_curvature_mm: must be a number or null; {_REWRITE}")
        cam = d.get("cam")
        if cam is not None:
            if not isinstance(cam, dict):
                raise InputError(f"{where}.cam: must be an object; {_REWRITE}")
            missing = [k for k in CAM_KEYS if k not in cam]
            if missing:
                raise InputError(f"{where}.cam lacks {', '.join(missing)}; {_REWRITE}")
        tp = d.get("toolpath")
        if tp is not None and not (isinstance(tp, dict) and isinstance(tp.get("time_s"), (int, float))):
            raise InputError(
                f"{where}.toolpath: must be an object with a numeric time_s, or null; {_REWRITE}"
            )
        known = {
            "id",
            "kind",
            "step",
            "area_mm2",
            "points",
            "purity",
            "min_radius_of_curvature_mm",
            "centroid_uv",
            "outline_uv",
            "cam",
            "toolpath",
            "gcode",
        }
        return cls(
            id=d["id"],
            kind=d["kind"],
            area_mm2=float(d["area_mm2"]),
            points=int(d["points"]),
            purity=float(d["purity"]),
            min_radius_of_curvature_mm=rmin,
            centroid_uv=list(d.get("centroid_uv") or []),
            outline_uv=list(d.get("outline_uv") or []),
            cam=cam,
            toolpath=tp,
            extra={k: v for k, v in d.items() if k not in known},
        )


def _need(d: dict, where: str, **types) -> None:
    for key, t in types.items():
        v = d.get(key)
        if v is None or isinstance(v, bool) or not isinstance(v, t):
            what = "missing" if key not in d else f"{type(v).__name__}, not the expected type"
            raise InputError(f"{where}.{key}: {what}; {_REWRITE}")


@dataclass(frozen=True)
class Manifest:
    """The whole manifest (docs/format.md).

    Attributes
    ----------
    input : dict
        ``path``, ``points``, ``sha256``.
    fit : dict
        The fit report (``max_deviation_mm``, ``rms_deviation_mm``, ``degree``, ``poles``, ...).
    surface_area_mm2 : float
    regions : tuple of RegionRecord
    warnings : tuple of Notice
    comparison, verification, machining, outline, segmentation : dict or None
    classification, options, timings_s, units, extra : dict
    domain_uv : list of float
    generator : str
    """

    input: dict
    fit: dict
    surface_area_mm2: float
    regions: tuple
    warnings: tuple = ()
    comparison: dict | None = None
    verification: dict | None = None
    machining: dict | None = None
    outline: dict | None = None
    segmentation: dict | None = None
    classification: dict = field(default_factory=dict)
    domain_uv: list = field(default_factory=list)
    options: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)
    generator: str = ""
    extra: dict = field(default_factory=dict)

    def region_order(self) -> list[str]:
        """The region programs in the order they run: ``machining.order``, else
        ``comparison.segmented.order``, else ``comparison.segmented_by_region.order`` (where the plan
        recommended is the single raster, ``order`` is ``["whole"]`` and the region programs' order is
        the latter's); [] without tool paths."""
        ids = {r.id for r in self.regions}
        comp = self.comparison if isinstance(self.comparison, dict) else {}
        for d in (self.machining, comp.get("segmented"), comp.get("segmented_by_region")):
            order = d.get("order") if isinstance(d, dict) else None
            if isinstance(order, list) and order and all(str(x) in ids for x in order):
                return [str(x) for x in order]
        return []

    def region(self, region_id: str) -> RegionRecord:
        for r in self.regions:
            if r.id == region_id:
                return r
        raise KeyError(region_id)

    def to_json(self) -> dict:
        """The manifest as written to ``manifest.json`` (keys in the order of docs/format.md, unknown
        ones last)."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "generator": self.generator,
            "units": self.units,
            "input": jsonable(self.input),
            "fit": jsonable(self.fit),
            "outline": jsonable(self.outline),
            "domain_uv": [float(a) for a in self.domain_uv],
            "surface_area_mm2": float(self.surface_area_mm2),
            "classification": jsonable(self.classification),
            "segmentation": jsonable(self.segmentation),
            "regions": [r.to_json() for r in self.regions],
            "comparison": jsonable(self.comparison),
            "verification": jsonable(self.verification),
            "machining": jsonable(self.machining),
            "warnings": [n.to_json() for n in self.warnings],
            "options": jsonable(self.options),
            "timings_s": {k: round(float(v), 4) for k, v in self.timings_s.items()},
            **jsonable(self.extra),
        }

    @classmethod
    def from_json(cls, m, where: str = "manifest.json") -> Manifest:
        """Check a manifest object (as :func:`json.load` gives it) and read it.

        Raises
        ------
        InputError
            Not a freeseg manifest, or a required key missing or of the wrong type; the message names
            ``where`` and the key.
        """
        if not isinstance(m, dict) or m.get("format") != FORMAT:
            raise InputError(
                f'{where}: not a freeseg manifest (no "format": "{FORMAT}"); '
                "give an OUTDIR written by `freeseg segment`"
            )
        if not isinstance(m.get("regions"), list):
            raise InputError(f'{where}: "regions" must be a list; {_REWRITE}')
        regions = tuple(
            RegionRecord.from_json(r, f"{where}: regions[{i}]") for i, r in enumerate(m["regions"])
        )
        ids = [r.id for r in regions]
        if len(set(ids)) != len(ids):
            raise InputError(f"{where}: region ids repeat; {_REWRITE}")
        warns = []
        for i, w in enumerate(m.get("warnings") or []):
            if (
                not isinstance(w, dict)
                or not isinstance(w.get("code"), str)
                or not isinstance(w.get("message"), str)
            ):
                raise InputError(
                    f"{where}: warnings[{i}] must be an object with code and message; {_REWRITE}"
                )
            warns.append(Notice(w["code"], w["message"], w.get("region")))
        dicts = {
            k: m.get(k) if isinstance(m.get(k), dict) else None
            for k in ("comparison", "verification", "machining", "outline", "segmentation")
        }
        known = {
            "format",
            "version",
            "generator",
            "units",
            "input",
            "fit",
            "surface_area_mm2",
            "regions",
            "warnings",
            "classification",
            "domain_uv",
            "options",
            "timings_s",
            *dicts,
        }
        area = m.get("surface_area_mm2")
        return cls(
            input=m.get("input") if isinstance(m.get("input"), dict) else {},
            fit=m.get("fit") if isinstance(m.get("fit"), dict) else {},
            surface_area_mm2=float(area) if isinstance(area, (int, float)) else float("nan"),
            regions=regions,
            warnings=tuple(warns),
            classification=m.get("classification") if isinstance(m.get("classification"), dict) else {},
            domain_uv=list(m.get("domain_uv") or []),
            options=m.get("options") if isinstance(m.get("options"), dict) else {},
            timings_s=m.get("timings_s") if isinstance(m.get("timings_s"), dict) else {},
            units=m.get("units") if isinstance(m.get("units"), dict) else {},
            generator=str(m.get("generator") or ""),
            extra={k: v for k, v in m.items() if k not in known},
            **dicts,
        )


def read_manifest(path: str | Path) -> Manifest:
    """Read and check ``manifest.json`` (an OUTDIR's or the file itself).

    Raises
    ------
    InputError
        Missing, unreadable, not JSON (with its line), or not a freeseg manifest.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "manifest.json"
    if not p.is_file():
        raise InputError(f"{p}: no such file; give an OUTDIR written by `freeseg segment`")
    try:
        m = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: line {exc.lineno}: not valid JSON ({exc.msg}); {_REWRITE}") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot be read ({exc}); {_REWRITE}") from exc
    return Manifest.from_json(m, str(p))
