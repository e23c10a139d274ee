"""Tool libraries and machine profiles, read from TOML and checked.

A *tool library* lists ball-end mills; a *machine profile* gives the limits and the rates of the
time model. Both are small TOML files (``models/tools/*.toml``, ``models/machines/*.toml``); the
presets ``default`` (carbide ball mills in 6061 aluminium on a high-speed VMC) and ``paper`` (the
parameters of Jiang et al. 2024, section 6) ship as package data in ``freeseg_cad/data/``.

Every fault in a file is an :class:`~freeseg_cad.errors.InputError` whose message names the file,
the line (from ``tomllib`` for syntax, from a scan of the text for a bad value), the key, what is
wrong and what to do. Unknown keys are errors too: a misspelt ``feed_per_tooth`` would otherwise
fall back silently to nothing.

Tool library::

    name = "default"                    # optional
    material = "6061-T6"                # optional, informative
    gouge_safety_factor = 0.9           # ball radius <= factor * min concave radius
    depth_of_cut_mm = 0.3               # finishing allowance (one pass)

    [[tool]]
    id = "BM2"                          # unique
    diameter_mm = 2.0
    flutes = 2
    cutting_speed_m_min = 250.0         # vc
    feed_per_tooth_mm = 0.016           # fz
    number = 3                          # optional T number (default: position in the file)
    max_depth_of_cut_mm = 0.5           # optional (default: the ball radius)
    description = "..."                 # optional

Machine profile::

    name = "default"
    max_spindle_rpm = 24000.0
    max_feed_mm_min = 10000.0
    rapid_mm_min = 24000.0
    tool_change_s = 5.0
    clearance_mm = 2.0                  # retract height above the highest tool tip under a traverse
    plunge_mm = 0.5                     # the rapid descent stops this far above the entry point
    plunge_feed_fraction = 0.5          # the plunge runs at this fraction of the cutting feed
    spindle_step_rpm = 0.0              # programmed speeds rounded to a multiple (0: none)
    max_acceleration_mm_s2 = 2000.0     # path acceleration of the time model (default 2000)
    junction_deviation_mm = 0.01        # corner rule of the time model (default 0.01)
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

__all__ = [
    "Tool",
    "ToolLibrary",
    "Machine",
    "PRESETS",
    "load_tools",
    "load_machine",
    "preset_path",
]

#: Preset names accepted by :func:`load_tools` and :func:`load_machine`.
PRESETS = ("default", "paper")


@dataclass(frozen=True)
class Tool:
    """A ball-end mill.

    Attributes
    ----------
    id : str
        Unique name in its library ("BM2").
    number : int
        T number in the G-code.
    diameter_mm : float
    flutes : int
    cutting_speed_m_min : float
        Cutting speed vc at the nominal diameter, m/min.
    feed_per_tooth_mm : float
        Chip load fz, mm per tooth.
    max_depth_of_cut_mm : float
        Largest axial depth for a finishing pass (default: the ball radius).
    description : str
    """

    id: str
    number: int
    diameter_mm: float
    flutes: int
    cutting_speed_m_min: float
    feed_per_tooth_mm: float
    max_depth_of_cut_mm: float
    description: str = ""

    @property
    def radius_mm(self) -> float:
        return self.diameter_mm / 2.0


@dataclass(frozen=True)
class ToolLibrary:
    """Ball-end mills sorted by diameter, and the library-wide finishing settings.

    Attributes
    ----------
    name : str
    path : str
        The file it was read from.
    tools : tuple of Tool
        Sorted by increasing diameter.
    gouge_safety_factor : float
        A ball is gouge-free in a region when ``radius <= factor * min concave radius``.
    depth_of_cut_mm : float
        Finishing allowance removed in one pass (capped per tool by ``max_depth_of_cut_mm``).
    material : str
    """

    name: str
    path: str
    tools: tuple[Tool, ...]
    gouge_safety_factor: float
    depth_of_cut_mm: float
    material: str = ""

    @property
    def source(self) -> str:
        """The file it was read from (alias of ``path``)."""
        return self.path

    def by_id(self, tool_id: str) -> Tool:
        for t in self.tools:
            if t.id == tool_id:
                return t
        raise KeyError(tool_id)


@dataclass(frozen=True)
class Machine:
    """Machine limits and the rates of the time model.

    Attributes
    ----------
    name, path : str
    max_spindle_rpm : float
    max_feed_mm_min : float
    rapid_mm_min : float
        G0 rate; the time model moves G0 in a straight line at this rate.
    tool_change_s : float
        Time of one tool change (M6).
    clearance_mm : float
        Retracts rise this far above the highest tool-tip position under the traverse (the whole
        ball clears the unmachined stock by this much all along it). Every program starts and ends
        at the job's one safe height: the part's highest point + the stock allowance + this
        clearance (:func:`freeseg_cad.cam.context.make_datum`).
    plunge_mm : float
        A rapid descent stops this far above the entry point; the rest is fed.
    plunge_feed_fraction : float
        Plunge feed as a fraction of the cutting feed.
    spindle_step_rpm : float
        Programmed spindle speeds are rounded to a multiple of this (0: not rounded).
    max_acceleration_mm_s2 : float
        Path acceleration and deceleration of the time model (every move, G0 and G1), mm/s².
    junction_deviation_mm : float
        Corner rule of the time model: the speed through a corner between two moves is the one at
        which a circle tangent to both, ``junction_deviation_mm`` from the corner, is run at the
        acceleration limit (the junction-deviation rule of grbl-type controllers; 0 stops at every
        corner).
    """

    name: str
    path: str
    max_spindle_rpm: float
    max_feed_mm_min: float
    rapid_mm_min: float
    tool_change_s: float
    clearance_mm: float
    plunge_mm: float
    plunge_feed_fraction: float
    spindle_step_rpm: float = 0.0
    max_acceleration_mm_s2: float = 2000.0
    junction_deviation_mm: float = 0.01

    @property
    def source(self) -> str:
        """The file it was read from (alias of ``path``)."""
        return self.path


# -- reading ---------------------------------------------------------------------------------------


def preset_path(kind: str, name: str) -> Path:
    """Path of a packaged preset, ``kind`` "tools" or "machine", ``name`` one of :data:`PRESETS`."""
    fname = f"{'tools' if kind == 'tools' else 'machine'}_{name}.toml"
    return Path(str(resources.files("freeseg_cad") / "data" / fname))


def _resolve(path_or_name, kind: str) -> Path:
    if path_or_name is None:
        return preset_path(kind, "default")
    p = Path(path_or_name)
    if isinstance(path_or_name, str) and path_or_name in PRESETS and not p.exists():
        return preset_path(kind, path_or_name)
    if not p.is_file():
        what = "tool library" if kind == "tools" else "machine profile"
        raise InputError(
            f"{p}: {what} not found: give an existing TOML file or one of the presets {', '.join(PRESETS)}"
        )
    return p


def _read_toml(path: Path) -> tuple[dict, list[str]]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text ({exc.reason}): save the file as UTF-8 TOML") from exc
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror}): check the path and permissions") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message ends with "(at line L, column C)"
        raise InputError(f"{path}: invalid TOML: {exc}: fix the syntax there") from exc
    return data, text.splitlines()


def _line_of(lines: list[str], key: str, *, table: str | None = None, index: int = 0) -> int | None:
    """1-based line of ``key =`` at the top level or inside the ``index``-th ``[[table]]``."""
    pat = re.compile(rf"^\s*{re.escape(key)}\s*=")
    head = re.compile(rf"^\s*\[\[\s*{re.escape(table)}\s*\]\]") if table else None
    any_head = re.compile(r"^\s*\[")
    count, inside = -1, table is None
    for no, line in enumerate(lines, 1):
        if any_head.match(line):
            if head is not None and head.match(line):
                count += 1
                inside = count == index
            else:
                inside = False
            continue
        if inside and pat.match(line):
            return no
    return None


def _table_line(lines: list[str], table: str, index: int) -> int | None:
    head = re.compile(rf"^\s*\[\[\s*{re.escape(table)}\s*\]\]")
    count = -1
    for no, line in enumerate(lines, 1):
        if head.match(line):
            count += 1
            if count == index:
                return no
    return None


class _Checker:
    """Typed access to one TOML table with messages that name file, line and key."""

    def __init__(
        self,
        path: Path,
        lines: list[str],
        data: dict,
        *,
        table: str | None = None,
        index: int = 0,
        label: str = "",
    ):
        self.path, self.lines, self.data = path, lines, data
        self.table, self.index, self.label = table, index, label
        self.used: set[str] = set()

    def where(self, key: str | None) -> str:
        line = None
        if key is not None:
            line = _line_of(self.lines, key, table=self.table, index=self.index)
        if line is None and self.table is not None:
            line = _table_line(self.lines, self.table, self.index)
        loc = f"line {line}: " if line else ""
        return f"{self.path}: {loc}{self.label}"

    def fail(self, key: str | None, msg: str) -> InputError:
        k = f"key '{key}' " if key else ""
        return InputError(f"{self.where(key)}{k}{msg}")

    def number(
        self,
        key: str,
        *,
        default: float | None = None,
        minimum: float = 0.0,
        strict: bool = True,
        maximum: float = math.inf,
        hint: str = "",
    ) -> float:
        self.used.add(key)
        if key not in self.data:
            if default is None:
                raise self.fail(None, f"misses key '{key}': add `{key} = <number>`{hint}")
            return float(default)
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(key, f"= {v!r} is not a number: write a plain number{hint}")
        v = float(v)
        low_ok = v > minimum if strict else v >= minimum
        if not math.isfinite(v) or not low_ok or v > maximum:
            rel = ">" if strict else ">="
            rng = f"{rel} {minimum:g}" + (f" and <= {maximum:g}" if math.isfinite(maximum) else "")
            raise self.fail(key, f"= {v!r} is out of range: give a finite value {rng}{hint}")
        return v

    def integer(self, key: str, *, default: int | None = None, minimum: int = 1, hint: str = "") -> int:
        self.used.add(key)
        if key not in self.data:
            if default is None:
                raise self.fail(None, f"misses key '{key}': add `{key} = <integer>`{hint}")
            return int(default)
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"= {v!r} is not an integer: write a whole number such as 2{hint}")
        if v < minimum:
            raise self.fail(key, f"= {v} is out of range: give an integer >= {minimum}{hint}")
        return int(v)

    def string(self, key: str, *, default: str | None = None, pattern: str | None = None) -> str:
        self.used.add(key)
        if key not in self.data:
            if default is None:
                raise self.fail(None, f"misses key '{key}': add `{key} = \"...\"`")
            return default
        v = self.data[key]
        if not isinstance(v, str):
            raise self.fail(key, f"= {v!r} is not a string: quote it")
        if pattern and not re.fullmatch(pattern, v):
            raise self.fail(key, f"= {v!r} is not allowed: use letters, digits, '-', '_' or '.'")
        return v

    def no_unknown(self, allowed: tuple[str, ...]) -> None:
        for key in self.data:
            if key not in allowed:
                raise self.fail(key, f"is unknown: the keys are {', '.join(allowed)} (check the spelling)")


_TOOL_KEYS = (
    "id",
    "number",
    "diameter_mm",
    "flutes",
    "cutting_speed_m_min",
    "feed_per_tooth_mm",
    "max_depth_of_cut_mm",
    "description",
)
_LIB_KEYS = ("name", "material", "description", "gouge_safety_factor", "depth_of_cut_mm", "tool")
_MACHINE_KEYS = (
    "name",
    "description",
    "max_spindle_rpm",
    "max_feed_mm_min",
    "rapid_mm_min",
    "tool_change_s",
    "clearance_mm",
    "plunge_mm",
    "plunge_feed_fraction",
    "spindle_step_rpm",
    "max_acceleration_mm_s2",
    "junction_deviation_mm",
)


def load_tools(path_or_name: str | Path | None = None) -> ToolLibrary:
    """Read and check a tool library.

    Parameters
    ----------
    path_or_name : str or Path or None
        A TOML file, a preset name (``"default"``, ``"paper"``), or None for the default preset.

    Returns
    -------
    ToolLibrary

    Raises
    ------
    InputError
        Missing file, invalid TOML (with tomllib's line and column), a missing, unknown or
        out-of-range key (with its line), duplicate tool ids or T numbers, no tools.
    """
    path = _resolve(path_or_name, "tools")
    data, lines = _read_toml(path)
    top = _Checker(path, lines, data)
    top.no_unknown(_LIB_KEYS)
    name = top.string("name", default=path.stem)
    material = top.string("material", default="")
    top.string("description", default="")
    safety = top.number(
        "gouge_safety_factor",
        default=0.9,
        maximum=1.0,
        hint=" (a fraction of the min concave radius, e.g. 0.9)",
    )
    depth = top.number("depth_of_cut_mm", default=0.3, hint=" (the finishing allowance in mm)")
    raw = data.get("tool")
    if raw is None or (isinstance(raw, list) and not raw):
        raise top.fail(
            None,
            "has no tools: add at least one [[tool]] table with id, diameter_mm, flutes, "
            "cutting_speed_m_min and feed_per_tooth_mm",
        )
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        raise top.fail("tool", "must be an array of tables: write each tool as a [[tool]] table")
    tools = []
    for i, entry in enumerate(raw):
        c = _Checker(path, lines, entry, table="tool", index=i, label=f"[[tool]] #{i + 1}: ")
        c.no_unknown(_TOOL_KEYS)
        tid = c.string("id", pattern=r"[A-Za-z0-9_.\-]{1,32}")
        c.label = f"[[tool]] #{i + 1} ({tid}): "
        d = c.number("diameter_mm", maximum=100.0)
        tools.append(
            Tool(
                id=tid,
                number=c.integer("number", default=i + 1),
                diameter_mm=d,
                flutes=c.integer("flutes", hint=" (cutting edges, usually 2 for a ball mill in aluminium)"),
                cutting_speed_m_min=c.number("cutting_speed_m_min", maximum=2000.0),
                feed_per_tooth_mm=c.number("feed_per_tooth_mm", maximum=2.0),
                max_depth_of_cut_mm=c.number("max_depth_of_cut_mm", default=d / 2.0),
                description=c.string("description", default=""),
            )
        )
    for attr in ("id", "number"):
        seen: dict = {}
        for i, t in enumerate(tools):
            v = getattr(t, attr)
            if v in seen:
                c = _Checker(
                    path, lines, raw[i], table="tool", index=i, label=f"[[tool]] #{i + 1} ({t.id}): "
                )
                key = attr if attr in raw[i] else None
                raise c.fail(
                    key, f"repeats the {attr} {v!r} of tool #{seen[v] + 1}: give every tool its own {attr}"
                )
            seen[v] = i
    tools.sort(key=lambda t: (t.diameter_mm, t.number))
    return ToolLibrary(name, str(path), tuple(tools), safety, depth, material)


def load_machine(path_or_name: str | Path | None = None) -> Machine:
    """Read and check a machine profile.

    Parameters
    ----------
    path_or_name : str or Path or None
        A TOML file, a preset name (``"default"``, ``"paper"``), or None for the default preset.

    Returns
    -------
    Machine

    Raises
    ------
    InputError
        As :func:`load_tools`; also ``plunge_mm`` above ``clearance_mm``.
    """
    path = _resolve(path_or_name, "machine")
    data, lines = _read_toml(path)
    c = _Checker(path, lines, data)
    c.no_unknown(_MACHINE_KEYS)
    name = c.string("name", default=path.stem)
    c.string("description", default="")
    m = Machine(
        name=name,
        path=str(path),
        max_spindle_rpm=c.number("max_spindle_rpm", maximum=500_000.0),
        max_feed_mm_min=c.number("max_feed_mm_min", maximum=1_000_000.0),
        rapid_mm_min=c.number("rapid_mm_min", maximum=1_000_000.0),
        tool_change_s=c.number("tool_change_s", strict=False, maximum=3600.0),
        clearance_mm=c.number("clearance_mm", maximum=1000.0),
        plunge_mm=c.number("plunge_mm", default=0.5, strict=False, maximum=1000.0),
        plunge_feed_fraction=c.number("plunge_feed_fraction", default=0.5, maximum=1.0),
        spindle_step_rpm=c.number("spindle_step_rpm", default=0.0, strict=False, maximum=10_000.0),
        max_acceleration_mm_s2=c.number(
            "max_acceleration_mm_s2", default=2000.0, maximum=200_000.0, hint=" (mm/s², e.g. 2000)"
        ),
        junction_deviation_mm=c.number(
            "junction_deviation_mm", default=0.01, strict=False, maximum=10.0, hint=" (mm, e.g. 0.01)"
        ),
    )
    if m.plunge_mm > m.clearance_mm:
        raise c.fail(
            "plunge_mm",
            f"= {m.plunge_mm:g} exceeds clearance_mm = {m.clearance_mm:g}: "
            "the fed plunge must start below the retract height; lower plunge_mm",
        )
    return m
