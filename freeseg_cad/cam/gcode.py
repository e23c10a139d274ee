"""Tool-path programs: the move container, the time model, RS-274 output and its re-parse.

A :class:`Program` is a polyline of tool-tip positions with one move kind and feed per move. The
same :func:`motion_stats` turns a program into lengths and times for the manifest, and
:func:`parse_gcode` applies it to a written file, so the two agree to rounding of the sums
(the coordinates are rounded to the 4 decimals written before anything is measured).

Time model (documented in docs/cam.md): every move is a straight line; G1 moves take
``length / F`` at the programmed feed (3D length, G94 feed per minute), G0 moves take
``length / rapid`` at the machine's rapid rate; a tool change (M6) takes the machine's
``tool_change_s``. Acceleration is not modelled.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from .library import Tool

__all__ = [
    "RAPID",
    "CUT",
    "LINK",
    "PLUNGE",
    "Program",
    "MotionStats",
    "GcodeStats",
    "motion_stats",
    "write_gcode",
    "parse_gcode",
    "DECIMALS",
]

#: Move kinds. RAPID is G0; CUT, LINK (stay-down link over the surface) and PLUNGE are G1.
RAPID, CUT, LINK, PLUNGE = 0, 1, 2, 3
#: Decimals of the coordinates written (0.1 µm).
DECIMALS = 4


@dataclass(frozen=True)
class MotionStats:
    """Lengths (mm) and times (s) of a program's moves.

    Attributes
    ----------
    length_mm : float
        Every move: cutting + linking (stay-down links, plunges, rapids).
    time_s : float
        Motion time, without tool changes.
    cutting_mm, link_feed_mm, plunge_mm, rapid_mm : float
    cutting_s, link_feed_s, plunge_s, rapid_s : float
    retracts : int
        Lifts off the surface (rapid moves upward).
    """

    length_mm: float
    time_s: float
    cutting_mm: float
    link_feed_mm: float
    plunge_mm: float
    rapid_mm: float
    cutting_s: float
    link_feed_s: float
    plunge_s: float
    rapid_s: float
    retracts: int

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["linking_mm"] = self.link_feed_mm + self.plunge_mm + self.rapid_mm
        d["retracts"] = int(self.retracts)
        return d


@dataclass(frozen=True)
class Program:
    """One finishing program: a start point and moves.

    Attributes
    ----------
    name : str
        "R01" or "whole".
    xyz : (n, 3) float
        Tool-tip positions, mm, rounded to :data:`DECIMALS`; ``xyz[0]`` is the start (at the safe
        height above the first entry point), move ``i`` goes from ``xyz[i]`` to ``xyz[i + 1]``.
    kind : (n - 1,) int8
        :data:`RAPID`, :data:`CUT`, :data:`LINK` or :data:`PLUNGE` per move.
    feed_mm_min : (n - 1,) float
        Programmed feed per G1 move (NaN for rapids), rounded to 0.1 mm/min.
    tool : Tool
    spindle_rpm : float
    rapid_mm_min : float
    comment : str
    """

    name: str
    xyz: np.ndarray
    kind: np.ndarray
    feed_mm_min: np.ndarray
    tool: Tool
    spindle_rpm: float
    rapid_mm_min: float
    comment: str = ""

    @property
    def n_moves(self) -> int:
        return int(len(self.kind))

    def stats(self) -> MotionStats:
        return motion_stats(self.xyz, self.kind, self.feed_mm_min, self.rapid_mm_min)

    def cutting_points(self) -> np.ndarray:
        """End points of the cutting moves and their start points, (m, 3) mm (unique order kept)."""
        sel = self.kind == CUT
        pts = np.concatenate([self.xyz[:-1][sel], self.xyz[1:][sel]])
        return pts


def motion_stats(xyz: np.ndarray, kind: np.ndarray, feed: np.ndarray, rapid_mm_min: float) -> MotionStats:
    """Lengths and times of moves under the time model.

    Parameters
    ----------
    xyz : (n, 3) float
    kind : (n - 1,) int
    feed : (n - 1,) float
        mm/min for G1 moves.
    rapid_mm_min : float

    Returns
    -------
    MotionStats
    """
    xyz = np.asarray(xyz, float)
    kind = np.asarray(kind)
    seg = np.linalg.norm(np.diff(xyz, axis=0), axis=1) if len(xyz) > 1 else np.zeros(0)
    rate = np.where(kind == RAPID, rapid_mm_min, np.asarray(feed, float))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(seg > 0, seg / rate * 60.0, 0.0)
    out = {}
    for name, k in (("cutting", CUT), ("link_feed", LINK), ("plunge", PLUNGE), ("rapid", RAPID)):
        sel = kind == k
        out[f"{name}_mm"] = float(seg[sel].sum())
        out[f"{name}_s"] = float(t[sel].sum())
    dz = np.diff(xyz[:, 2]) if len(xyz) > 1 else np.zeros(0)
    retracts = int(np.count_nonzero((kind == RAPID) & (dz > 0)))
    return MotionStats(length_mm=float(seg.sum()), time_s=float(t.sum()), retracts=retracts, **out)


# -- writing ---------------------------------------------------------------------------------------


def _fmt(v: float) -> str:
    s = f"{v:.{DECIMALS}f}"
    return "0.0000" if s == "-0.0000" else s


def write_gcode(program: Program, path: str | Path, *, header: str = "") -> Path:
    """Write a program as plain RS-274 (G21 G90 G94, G0/G1 with F, S and M3, T.. M6).

    Parameters
    ----------
    program : Program
    path : str or Path
    header : str
        Extra comment lines (each wrapped in parentheses).

    Returns
    -------
    Path
    """
    path = Path(path)
    t = program.tool
    lines = ["%", f"(freeseg_cad finishing program {program.name})"]
    if program.comment:
        lines.append(f"({_clean(program.comment)})")
    for h in header.splitlines():
        if h.strip():
            lines.append(f"({_clean(h)})")
    lines.append(f"(freeseg rapid_mm_min={program.rapid_mm_min:g})")
    lines.append(
        f"(tool T{t.number} {_clean(t.id)}: ball end mill D{t.diameter_mm:g} mm, {t.flutes} flutes"
        + (f", {_clean(t.description)}" if t.description else "")
        + ")"
    )
    lines.append("G21 G90 G94 G17")
    lines.append(f"T{t.number} M6")
    lines.append(f"S{int(round(program.spindle_rpm))} M3")
    xyz, kind, feed = program.xyz, program.kind, program.feed_mm_min
    if len(xyz):
        x0, y0, z0 = (_fmt(v) for v in xyz[0])
        lines.append(f"G0 Z{z0}")
        lines.append(f"G0 X{x0} Y{y0}")
    motion, cur_f = None, None
    strs = np.char.mod(f"%.{DECIMALS}f", np.round(xyz, DECIMALS)) if len(xyz) else np.zeros((0, 3), str)
    strs[strs == "-0.0000"] = "0.0000"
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
    lines += ["M5", "M30", "%"]
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path


def _clean(s: str) -> str:
    return re.sub(r"[()\n\r;]", " ", str(s)).encode("ascii", "replace").decode("ascii")


# -- parsing ---------------------------------------------------------------------------------------


class GcodeStats(NamedTuple):
    """What :func:`parse_gcode` measures; unpacks as ``(length_mm, time_s, ...)``.

    ``time_s`` is motion only; ``total_time_s`` adds ``tool_changes * tool_change_s``.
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


_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")
_COMMENT = re.compile(r"\([^)]*\)")


def parse_gcode(
    path: str | Path, *, rapid_mm_min: float | None = None, tool_change_s: float = 0.0
) -> GcodeStats:
    """Re-measure an RS-274 file with the time model of :func:`motion_stats`.

    Parameters
    ----------
    path : str or Path
    rapid_mm_min : float, optional
        G0 rate; default: the ``(freeseg rapid_mm_min=...)`` comment of the file.
    tool_change_s : float
        Added to ``total_time_s`` per M6.

    Returns
    -------
    GcodeStats

    Notes
    -----
    Understands G0/G1 (modal), G20/G21 (inch refused), G90/G91 (incremental refused), G17, G94,
    F, S, T, M3/M5/M6/M30, comments in parentheses and after ``;``. A move is measured once all
    three axes are known (the first positioning moves establish the start).
    """
    path = Path(path)
    text = path.read_text(encoding="ascii", errors="replace")
    if rapid_mm_min is None:
        m = re.search(r"\(freeseg rapid_mm_min=([0-9.eE+-]+)\)", text)
        if not m:
            raise InputError(f"{path}: no rapid rate: pass rapid_mm_min (the file has no freeseg header)")
        rapid_mm_min = float(m.group(1))
    pos = [None, None, None]
    motion, feed, spindle = None, None, 0.0
    length = feed_len = rapid_len = feed_t = rapid_t = 0.0
    retracts = changes = n = 0
    for no, raw in enumerate(text.splitlines(), 1):
        line = _COMMENT.sub(" ", raw.split(";", 1)[0]).upper().strip()
        if not line or line == "%":
            continue
        words = _WORD.findall(line)
        target = list(pos)
        moved = False
        for letter, val in words:
            v = float(val)
            if letter == "G":
                g = int(round(v))
                if g in (0, 1):
                    motion = g
                elif g == 20:
                    raise InputError(f"{path}: line {no}: G20 (inch) is not supported: write mm (G21)")
                elif g == 91:
                    raise InputError(f"{path}: line {no}: G91 (incremental) is not supported: write G90")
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
            d = math.dist(pos, target)
            if motion == 0:
                length += d
                rapid_len += d
                rapid_t += d / rapid_mm_min * 60.0
                if target[2] > pos[2] and d > 0:
                    retracts += 1
            else:
                if not feed:
                    raise InputError(f"{path}: line {no}: G1 without a feed rate: add F")
                length += d
                feed_len += d
                feed_t += d / feed * 60.0
            n += 1
        pos = target
    time_s = feed_t + rapid_t
    return GcodeStats(
        length,
        time_s,
        feed_len,
        rapid_len,
        feed_t,
        rapid_t,
        retracts,
        changes,
        spindle,
        n,
        time_s + changes * tool_change_s,
    )
