"""Tool-path programs: the move container, the time model, RS-274 text and its re-parse.

A :class:`Program` is a polyline of tool-tip positions (cloud coordinates, mm) with one move kind
and feed per move. The same :func:`motion_stats` turns a program into lengths and times for the
manifest, and :func:`parse_gcode` applies it to a written file, so the two agree to rounding of the
sums (coordinates are rounded to the decimals written before anything is measured).

Time model (:mod:`freeseg_cad.cam.timing`, docs/cam.md): straight moves, G1 at the programmed feed
and G0 at the machine's rapid rate, with a trapezoidal speed profile per move at the machine's
acceleration and junction-deviation corner speeds (``time_s``), and without (``time_s_feed_only``).
A tool change (M6) takes the machine's ``tool_change_s``.

Layout of a program (:func:`format_gcode`): a header of comments (program, region, tool, datum),
the safe-start block ``G17 G21 G90 G94 G40 G49 G80``, the work offset (``G54``), ``T<n> M6``,
``G43 H<n>``, ``S<rpm> M3``, a rise to the job's safe height at the current XY, the XY positioning
at that height, the moves, a rise to the safe height, ``M5 M30``. Coordinates written are the
cloud's minus the program zero (:class:`Datum`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from .library import Tool
from .timing import Kinematics, feed_only_times, move_times

__all__ = [
    "RAPID",
    "CUT",
    "LINK",
    "PLUNGE",
    "DECIMALS",
    "SAFE_START",
    "Datum",
    "Program",
    "MotionStats",
    "GcodeStats",
    "motion_stats",
    "format_gcode",
    "write_gcode",
    "parse_gcode",
]

#: Move kinds. RAPID is G0; CUT, LINK (stay-down link over the surface) and PLUNGE are G1.
RAPID, CUT, LINK, PLUNGE = 0, 1, 2, 3
#: Decimals of the coordinates written (0.1 µm).
DECIMALS = 4
#: The safe-start block: XY plane, mm, absolute, feed per minute, no cutter compensation, no
#: tool-length offset, no canned cycle.
SAFE_START = "G17 G21 G90 G94 G40 G49 G80"


@dataclass(frozen=True)
class Datum:
    """Where program zero is and how high the job's rapids run.

    Attributes
    ----------
    work_offset : str
        ``"G54"`` ... ``"G59"``: the fixture offset the machinist sets to program zero.
    work_zero : str
        How program zero was chosen: ``"cloud"`` (the cloud's own origin), ``"top-centre"`` (xy
        centre of the part's extent, z at its highest point), ``"corner"`` (xy minimum corner of
        the part's extent, z at its highest point).
    program_zero_mm : (3,) tuple of float
        Program zero in cloud coordinates, rounded to the written decimals. Program coordinates
        are cloud coordinates minus this.
    safe_z_mm : float
        The job's safe height (tool tip, cloud z): above the part's highest point, the finishing
        stock and the clearance. Every program starts and ends there.
    top_z_mm, stock_mm, clearance_mm : float
        What makes the safe height: the fitted surface's highest point, the finishing stock
        (``depth_of_cut_mm``) and the machine's clearance.
    """

    work_offset: str = "G54"
    work_zero: str = "cloud"
    program_zero_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    safe_z_mm: float = 0.0
    top_z_mm: float = 0.0
    stock_mm: float = 0.0
    clearance_mm: float = 0.0

    def to_program(self, xyz: np.ndarray) -> np.ndarray:
        """Cloud coordinates (n, 3) to program coordinates, rounded to the written decimals."""
        return np.round(np.asarray(xyz, float) - np.asarray(self.program_zero_mm), DECIMALS)

    @property
    def safe_z_program_mm(self) -> float:
        return float(round(self.safe_z_mm - self.program_zero_mm[2], DECIMALS))

    def comments(self) -> list[str]:
        x, y, z = self.program_zero_mm
        return [
            f"datum: work offset {self.work_offset}, program zero ({self.work_zero}) at cloud "
            f"X{_fmt(x)} Y{_fmt(y)} Z{_fmt(z)} mm; program coordinates = cloud coordinates - program zero",
            f"safe height Z{_fmt(self.safe_z_program_mm)}: the part's top Z{_fmt(self.top_z_mm - z)} "
            f"+ stock {self.stock_mm:g} + clearance {self.clearance_mm:g} mm",
        ]

    def to_json(self) -> dict:
        return {
            "work_offset": self.work_offset,
            "work_zero": self.work_zero,
            "program_zero_mm": [float(v) for v in self.program_zero_mm],
            "safe_z_mm": float(self.safe_z_program_mm),
            "safe_z_cloud_mm": float(self.safe_z_mm),
            "top_z_mm": float(self.top_z_mm),
            "stock_mm": float(self.stock_mm),
            "clearance_mm": float(self.clearance_mm),
        }


@dataclass(frozen=True)
class MotionStats:
    """Lengths (mm) and times (s) of a program's moves.

    Attributes
    ----------
    length_mm : float
        Every move: cutting + linking (stay-down links, plunges, rapids).
    time_s : float
        Motion time with acceleration and corner speeds, without tool changes.
    time_s_feed_only : float
        Motion time with every move at its programmed rate.
    cutting_mm, link_feed_mm, plunge_mm, rapid_mm : float
    cutting_s, link_feed_s, plunge_s, rapid_s : float
        Per move kind, with acceleration (they sum to ``time_s``).
    retracts : int
        Lifts off the surface (rapid moves upward).
    """

    length_mm: float
    time_s: float
    time_s_feed_only: float
    cutting_mm: float
    link_feed_mm: float
    plunge_mm: float
    rapid_mm: float
    cutting_s: float
    link_feed_s: float
    plunge_s: float
    rapid_s: float
    retracts: int

    @property
    def linking_mm(self) -> float:
        return self.link_feed_mm + self.plunge_mm + self.rapid_mm


@dataclass(frozen=True)
class Program:
    """One finishing program: a start point and moves.

    Attributes
    ----------
    name : str
        "R01", "whole", ...
    xyz : (n, 3) float
        Tool-tip positions in cloud coordinates, mm, rounded to :data:`DECIMALS`; ``xyz[0]`` is the
        start (at the safe height above the first entry point), move ``i`` goes from ``xyz[i]`` to
        ``xyz[i + 1]``.
    kind : (n - 1,) int8
        :data:`RAPID`, :data:`CUT`, :data:`LINK` or :data:`PLUNGE` per move.
    feed_mm_min : (n - 1,) float
        Programmed feed per G1 move (NaN for rapids), rounded to 0.1 mm/min.
    tool : Tool
    spindle_rpm : float
    kinematics : Kinematics
    comment : str
    """

    name: str
    xyz: np.ndarray
    kind: np.ndarray
    feed_mm_min: np.ndarray
    tool: Tool
    spindle_rpm: float
    kinematics: Kinematics
    comment: str = ""
    _stats: list = field(default_factory=list, repr=False, compare=False)

    @property
    def n_moves(self) -> int:
        return int(len(self.kind))

    @property
    def rapid_mm_min(self) -> float:
        return self.kinematics.rapid_mm_min

    def stats(self) -> MotionStats:
        if not self._stats:
            self._stats.append(motion_stats(self.xyz, self.kind, self.feed_mm_min, self.kinematics))
        return self._stats[0]

    def cutting_points(self) -> np.ndarray:
        """Start and end points of the cutting moves, (m, 3) mm."""
        sel = self.kind == CUT
        return np.concatenate([self.xyz[:-1][sel], self.xyz[1:][sel]])


def motion_stats(xyz: np.ndarray, kind: np.ndarray, feed: np.ndarray, kin: Kinematics) -> MotionStats:
    """Lengths and times of moves under the time model.

    Parameters
    ----------
    xyz : (n, 3) float
    kind : (n - 1,) int
    feed : (n - 1,) float
        mm/min for G1 moves.
    kin : Kinematics

    Returns
    -------
    MotionStats
    """
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    kind = np.asarray(kind)
    seg = np.linalg.norm(np.diff(xyz, axis=0), axis=1) if len(xyz) > 1 else np.zeros(0)
    rate = np.where(kind == RAPID, kin.rapid_mm_min, np.asarray(feed, float))
    t = move_times(
        xyz, rate, accel_mm_s2=kin.max_acceleration_mm_s2, junction_deviation_mm=kin.junction_deviation_mm
    )
    t0 = feed_only_times(seg, rate)
    out = {}
    for name, k in (("cutting", CUT), ("link_feed", LINK), ("plunge", PLUNGE), ("rapid", RAPID)):
        sel = kind == k
        out[f"{name}_mm"] = float(seg[sel].sum())
        out[f"{name}_s"] = float(t[sel].sum())
    dz = np.diff(xyz[:, 2]) if len(xyz) > 1 else np.zeros(0)
    retracts = int(np.count_nonzero((kind == RAPID) & (dz > 0)))
    return MotionStats(
        length_mm=float(seg.sum()),
        time_s=float(t.sum()),
        time_s_feed_only=float(t0.sum()),
        retracts=retracts,
        **out,
    )


# -- writing ---------------------------------------------------------------------------------------


def _fmt(v: float) -> str:
    s = f"{v:.{DECIMALS}f}"
    return "0.0000" if s == "-0.0000" else s


def _clean(s: str) -> str:
    """Text safe inside an RS-274 comment: no nested parentheses (brackets instead), no ``;`` (a
    comma: some controls end a block there), one line, ASCII."""
    s = str(s).translate(
        str.maketrans({"(": "[", ")": "]", ";": ",", "\n": " ", "\r": " ", "µ": "u", "²": "2"})
    )
    return s.encode("ascii", "replace").decode("ascii")


def _move_lines(program: Program, datum: Datum) -> list[str]:
    xyz, kind, feed = program.xyz, program.kind, program.feed_mm_min
    p = datum.to_program(xyz)
    strs = np.char.mod(f"%.{DECIMALS}f", p)
    strs[strs == "-0.0000"] = "0.0000"
    lines = []
    motion, cur_f = None, None
    for i in range(len(kind)):
        g = "G0" if kind[i] == RAPID else "G1"
        words = []
        if g != motion:
            words.append(g)
            motion = g
        x, y, z = strs[i + 1]
        words.append(f"X{x} Y{y} Z{z}")
        if g == "G1" and feed[i] != cur_f:
            words.append(f"F{feed[i]:.1f}")
            cur_f = feed[i]
        lines.append(" ".join(words))
    return lines


def format_gcode(program: Program, *, datum: Datum | None = None, header: str = "") -> str:
    """A program as RS-274 text (the layout of the module notes).

    Parameters
    ----------
    program : Program
    datum : Datum, optional
        Work offset, program zero and safe height (default: G54, cloud zero, the program's start
        height as the safe height).
    header : str
        Extra comment lines (each wrapped in parentheses).

    Returns
    -------
    str
        ASCII text, one block per line, ``%`` first and last.
    """
    t = program.tool
    if datum is None:
        z0 = float(program.xyz[0, 2]) if len(program.xyz) else 0.0
        datum = Datum(safe_z_mm=z0, top_z_mm=z0)
    lines = ["%", f"(freeseg_cad finishing program {program.name})"]
    if program.comment:
        lines.append(f"({_clean(program.comment)})")
    lines += [f"({_clean(h)})" for h in header.splitlines() if h.strip()]
    lines += [f"({_clean(c)})" for c in datum.comments()]
    lines.append(f"({program.kinematics.comment()})")
    lines.append(
        f"(tool T{t.number} {_clean(t.id)}: ball end mill D{t.diameter_mm:g} mm, {t.flutes} flutes"
        + (f", {_clean(t.description)}" if t.description else "")
        + ")"
    )
    lines += [
        SAFE_START,
        datum.work_offset,
        f"T{t.number} M6",
        f"G43 H{t.number}",
        f"S{int(round(program.spindle_rpm))} M3",
    ]
    if len(program.xyz):
        x0, y0, _ = datum.to_program(program.xyz[:1])[0]
        lines.append(f"G0 Z{_fmt(datum.safe_z_program_mm)}")
        lines.append(f"X{_fmt(x0)} Y{_fmt(y0)}")
        lines += _move_lines(program, datum)
    lines += ["M5", "M30", "%"]
    return "\n".join(lines) + "\n"


def write_gcode(program: Program, path: str | Path, *, datum: Datum | None = None, header: str = "") -> Path:
    """Write :func:`format_gcode`'s text to ``path``; returns the path."""
    path = Path(path)
    path.write_text(format_gcode(program, datum=datum, header=header), encoding="ascii")
    return path


# -- parsing ---------------------------------------------------------------------------------------


class GcodeStats(NamedTuple):
    """What :func:`parse_gcode` measures; unpacks as ``(length_mm, time_s, ...)``.

    ``time_s`` is motion only, with acceleration when the file (or the caller) gives it;
    ``total_time_s`` adds ``tool_changes * tool_change_s``.
    """

    length_mm: float
    time_s: float
    feed_mm: float
    rapid_mm: float
    feed_s: float
    rapid_s: float
    retracts: int
    tool_changes: int
    spindle_rpm: float
    n_moves: int
    total_time_s: float
    time_s_feed_only: float


_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")
_COMMENT = re.compile(r"\([^)]*\)")


def _read_moves(path: Path, text: str):
    """Positions, rates (None: rapid) and counters of a G-code text."""
    pos = [None, None, None]
    motion, feed, spindle = None, None, 0.0
    pts, rates, changes = [], [], 0
    for no, raw in enumerate(text.splitlines(), 1):
        line = _COMMENT.sub(" ", raw.split(";", 1)[0]).upper().strip()
        if not line or line == "%":
            continue
        target = list(pos)
        moved = False
        for letter, val in _WORD.findall(line):
            v = float(val)
            if letter == "G":
                g = int(round(v))
                if g in (0, 1):
                    motion = g
                elif g == 20:
                    raise InputError(f"{path}: line {no}: G20 (inch) is not supported: write mm (G21)")
                elif g == 91:
                    raise InputError(f"{path}: line {no}: G91 (incremental) is not supported: write G90")
                elif g in (2, 3):
                    raise InputError(f"{path}: line {no}: arcs (G{g}) are not supported: write G1 moves")
            elif letter in "XYZ":
                target["XYZ".index(letter)] = v
                moved = True
            elif letter == "F":
                feed = v
            elif letter == "S":
                spindle = v
            elif letter == "M" and int(round(v)) == 6:
                changes += 1
        if not moved:
            continue
        if None not in pos and motion is not None:
            if motion == 1 and not feed:
                raise InputError(f"{path}: line {no}: G1 without a feed rate: add F")
            if not pts:
                pts.append(list(pos))
            pts.append(target)
            rates.append(None if motion == 0 else feed)
        pos = target
    return pts, rates, changes, spindle


def parse_gcode(
    path: str | Path,
    *,
    rapid_mm_min: float | None = None,
    tool_change_s: float = 0.0,
    kinematics: Kinematics | None = None,
) -> GcodeStats:
    """Re-measure an RS-274 file with the time model of :func:`motion_stats`.

    Parameters
    ----------
    path : str or Path
    rapid_mm_min : float, optional
        G0 rate; default: the file's ``(freeseg rapid_mm_min=...)`` comment.
    tool_change_s : float
        Added to ``total_time_s`` per M6.
    kinematics : Kinematics, optional
        Rates and acceleration (overrides the comment and ``rapid_mm_min``). Without acceleration
        (an old file, or a comment without it) ``time_s`` is the feed-only time.

    Returns
    -------
    GcodeStats

    Raises
    ------
    InputError
        No rapid rate, G20, G91, arcs, G1 without a feed; each naming the file and the line.

    Notes
    -----
    Understands G0/G1 (modal), G17, G21, G40, G43 H, G49, G54-G59, G80, G90, G94, F, S, T,
    M3/M5/M6/M30, comments in parentheses and after ``;``. A move is measured once all three axes
    are known (the first positioning moves establish the start). Lengths do not depend on the work
    offset (program coordinates are a shift of the cloud's).
    """
    path = Path(path)
    text = path.read_text(encoding="ascii", errors="replace")
    kin = kinematics or Kinematics.from_comment(text)
    if kinematics is None and rapid_mm_min is not None:
        kin = Kinematics(
            float(rapid_mm_min),
            kin.max_acceleration_mm_s2 if kin else None,
            kin.junction_deviation_mm if kin else 0.0,
        )
    if kin is None:
        raise InputError(f"{path}: no rapid rate: pass rapid_mm_min (the file has no freeseg header)")
    pts, rates, changes, spindle = _read_moves(path, text)
    xyz = np.asarray(pts, float).reshape(-1, 3)
    rapid = np.array([r is None for r in rates], bool)
    rate = np.array([kin.rapid_mm_min if r is None else r for r in rates], float)
    seg = np.linalg.norm(np.diff(xyz, axis=0), axis=1) if len(xyz) > 1 else np.zeros(0)
    t = move_times(
        xyz, rate, accel_mm_s2=kin.max_acceleration_mm_s2, junction_deviation_mm=kin.junction_deviation_mm
    )
    t0 = feed_only_times(seg, rate)
    dz = np.diff(xyz[:, 2]) if len(xyz) > 1 else np.zeros(0)
    retracts = int(np.count_nonzero(rapid & (dz > 0) & (seg > 0)))
    time_s = float(t.sum())
    return GcodeStats(
        float(seg.sum()),
        time_s,
        float(seg[~rapid].sum()),
        float(seg[rapid].sum()),
        float(t[~rapid].sum()),
        float(t[rapid].sum()),
        retracts,
        changes,
        spindle,
        int(len(rates)),
        time_s + changes * tool_change_s,
        float(t0.sum()),
    )
