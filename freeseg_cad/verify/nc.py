"""Reading the RS-274 programs that freeseg_cad writes, as tool-tip polylines for the simulator.

The reader follows the machine, not the planner: it knows nothing of the in-memory paths. What it
accepts (both the first layout, ``G21 G90 G94 G17`` / ``T M6`` / ``G0 Z`` / ``G0 X Y``, and the
safe-start layout ``G17 G21 G90 G94 G40 G49 G80`` / ``G54`` / ``T M6`` / ``G43 H``):

- ``%`` lines, comments in parentheses and after ``;``, block numbers ``N``, a leading ``/``;
- G0 and G1 (modal), G17/G18/G19, G21, G40, G43 H<n>, G49, G54..G59, G61, G64, G80, G90, G94,
  G90.1/G91.1, G4 (dwell, no motion);
- ``T<n> M6`` (a tool change; the ball of T<n> comes from the ``tools`` given, else from the file's
  ``(tool T<n> ...: ball end mill D<d> mm ...)`` comment), S, M3/M4/M5, M7/M8/M9, M0/M1, F,
  M2/M30 (the end: later lines are ignored).

Refused with :class:`~freeseg_cad.errors.InputError` naming the file and line: G20 (inch), G91
(incremental), G2/G3 (arcs), canned cycles, cutter compensation, G28/G53/G92 (other frames), rotary
axes, a move before the first tool change, G1 without a feed rate, and more than one work offset in
a file (the manifest gives one program zero).

Coordinates: cloud coordinate = G-code coordinate + ``program_zero_mm`` (the work offset's zero in
the cloud's frame; ``[0, 0, 0]`` for the first layout). Z is the tool tip (the ball's lowest point)
with or without G43 (a length offset makes the programmed Z the tip).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..notices import Notice

__all__ = ["NcProgram", "read_program", "program_source"]

_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")
_LINE = re.compile(r"(?:\s*[A-Z]\s*[-+]?(?:\d+\.?\d*|\.\d+))*\s*")
_TOOL_COMMENT = re.compile(r"\btool\b[^)]*?\bT(\d+)\b[^)]*?\bD\s*(\d+(?:\.\d*)?|\.\d+)\s*mm", re.IGNORECASE)
_PAREN = re.compile(r"\([^()]*\)")
_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+))"
_FAST = re.compile(rf"(?:G([01]) )?X{_NUM} Y{_NUM} Z{_NUM}(?: F{_NUM})?")
_OK_G = {0, 1, 4, 17, 18, 19, 21, 40, 43, 49, 54, 55, 56, 57, 58, 59, 61, 64, 80, 90, 94, 90.1, 91.1}
_REFUSED_G = {
    20: "G20 (inch units) is not supported: the simulator reads mm programs (G21)",
    91: "G91 (incremental coordinates) is not supported: write absolute coordinates (G90)",
    2: "arcs (G2) are not supported: write straight moves (G1)",
    3: "arcs (G3) are not supported: write straight moves (G1)",
    41: "cutter radius compensation (G41) is not supported: write tool-centre paths (G40)",
    42: "cutter radius compensation (G42) is not supported: write tool-centre paths (G40)",
    28: "G28 (reference return) is not supported: it moves in the machine's frame",
    53: "G53 (machine coordinates) is not supported: program in the work offset's frame",
    92: "G92 (coordinate shift) is not supported: use a work offset G54..G59",
}
_OK_M = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 30}


@dataclass(frozen=True)
class NcProgram:
    """One program as the machine runs it: a polyline of tool-tip positions.

    Attributes
    ----------
    name : str
        ``"R01"``, ``"whole"``, ...
    source : str
        The file read, or ``"<name>"`` for a text.
    tip_mm : (n, 3) float
        Every fully known tool-tip position, cloud coordinates, mm; move ``i`` runs from
        ``tip_mm[i]`` to ``tip_mm[i + 1]``. ``tip_mm[0]`` is the first position whose X, Y and Z
        are all known.
    rapid : (n - 1,) bool
        G0 (True) or G1.
    radius_mm : (n - 1,) float
        Ball radius of the tool in the spindle during each move.
    tool : (n - 1,) int
        Its T number.
    line : (n - 1,) int
        The line (1-based) of each move in the source.
    spindle_on : (n - 1,) bool
        M3/M4 in force.
    lead_in_mm : (k, 3) float
        The targets of the moves up to and including the one that completes ``tip_mm[0]``, with NaN
        for the axes not yet known: where the program goes from wherever the previous one left the
        spindle (:func:`freeseg_cad.verify.zmap.transfer_polyline` fills them in).
    lead_in_rapid, lead_in_radius_mm, lead_in_line : (k,) bool, float, int
    tools_mm : dict of int -> float
        T number -> ball diameter, mm, of every tool changed to.
    work_offset : str or None
        ``"G54"``.. when the program selects one.
    length_offsets : tuple of int
        The H numbers of its G43 words.
    notices : tuple of Notice
    """

    name: str
    source: str
    tip_mm: np.ndarray
    rapid: np.ndarray
    radius_mm: np.ndarray
    tool: np.ndarray
    line: np.ndarray
    spindle_on: np.ndarray
    lead_in_mm: np.ndarray
    lead_in_rapid: np.ndarray
    lead_in_radius_mm: np.ndarray
    lead_in_line: np.ndarray
    tools_mm: dict = field(default_factory=dict)
    work_offset: str | None = None
    length_offsets: tuple = ()
    notices: tuple = ()

    @property
    def n_moves(self) -> int:
        return int(len(self.rapid))


def program_source(program: str | Path) -> tuple[str, str]:
    """``(text, source)`` of a program given as a path or as its text.

    A :class:`~pathlib.Path`, or a ``str`` without a line break, is a file name; a ``str`` with one
    is the program itself.
    """
    if isinstance(program, str) and ("\n" in program or "\r" in program):
        return program, "<text>"
    path = Path(program)
    try:
        return path.read_text(encoding="ascii", errors="replace"), str(path)
    except OSError as exc:
        raise InputError(f"{path}: cannot read the program ({exc.strerror or exc})") from exc


class _State:
    """The modal state while reading (one per program)."""

    def __init__(self, src: str, tools: Mapping[int, float], comments: dict[int, float], zero):
        self.src, self.tools, self.comments, self.zero = src, tools, comments, zero
        self.pos = [math.nan, math.nan, math.nan]
        self.motion: int | None = None
        self.feed = 0.0
        self.spindle = False
        self.selected: int | None = None
        self.loaded: int | None = None
        self.radius = math.nan
        self.offset: str | None = None
        self.h: list[int] = []
        self.used: dict[int, float] = {}
        self.notes: list[Notice] = []
        self.moves: list[tuple] = []  # (x, y, z, rapid, radius, tool, line, spindle) targets

    def fail(self, no: int, what: str):
        raise InputError(f"{self.src}: line {no}: {what}")

    def diameter(self, t: int, no: int) -> float:
        d = self.tools.get(t, self.comments.get(t))
        if d is None:
            self.fail(
                no,
                f"T{t}: no ball diameter for this tool: the manifest gives none and the file has no "
                f"'(tool T{t} ...: ball end mill D<d> mm)' comment",
            )
        if t in self.tools and t in self.comments and abs(self.tools[t] - self.comments[t]) > 1e-6:
            self.fail(
                no,
                f"T{t} is D{self.comments[t]:g} mm in the file's comment but D{self.tools[t]:g} mm in "
                "the manifest: regenerate the program or fix the manifest",
            )
        if not d > 0:
            self.fail(no, f"T{t}: ball diameter {d} mm is not positive")
        return float(d)


def _g_word(st: _State, no: int, v: float) -> None:
    g = round(v, 1)
    g = int(g) if g == int(g) else g
    if g in _REFUSED_G:
        st.fail(no, _REFUSED_G[g])
    if isinstance(g, int) and 73 <= g <= 89 and g != 80:
        st.fail(no, f"canned cycles (G{g}) are not supported: write the moves out (G0/G1)")
    if g not in _OK_G:
        st.fail(
            no,
            f"G{g} is not supported by freeseg verify (it reads G0 G1 G4 G17 G21 G40 G43 G49 G54-G59 "
            "G80 G90 G94)",
        )
    if g in (0, 1):
        st.motion = g
    elif g == 80:
        st.motion = None
    elif isinstance(g, int) and 54 <= g <= 59:
        name = f"G{g}"
        if st.offset is not None and st.offset != name:
            st.fail(
                no,
                f"{name} after {st.offset}: one work offset per program (the manifest gives one zero)",
            )
        st.offset = name


def _m_word(st: _State, no: int, m: int, t_word: int | None) -> bool:
    """Apply an M word; True at the end of the program."""
    if m not in _OK_M:
        st.fail(no, f"M{m} is not supported by freeseg verify")
    if m in (3, 4):
        st.spindle = True
    elif m == 5:
        st.spindle = False
    elif m == 6:
        t = t_word if t_word is not None else st.selected
        if t is None:
            st.fail(no, "M6 without a tool number: write T<n> M6")
        st.loaded = t
        st.radius = st.diameter(t, no) / 2.0
        st.used[t] = 2.0 * st.radius
    return m in (2, 30)


def _block(st: _State, no: int, line: str) -> bool:
    """Read one block; True at the end of the program."""
    if not _LINE.fullmatch(line):
        st.fail(no, f"cannot read {line.strip()!r}: expected words such as G1 X1.0 Y2.0 Z-3.0 F500")
    words = _WORD.findall(line)
    t_word = next((int(round(float(v))) for a, v in words if a == "T"), None)
    if t_word is not None:
        st.selected = t_word
    target = list(st.pos)
    moved, end = False, False
    for letter, val in words:
        v = float(val)
        if letter == "G":
            _g_word(st, no, v)
        elif letter in "XYZ":
            target["XYZ".index(letter)] = v + st.zero["XYZ".index(letter)]
            moved = True
        elif letter in "ABCUVW":
            st.fail(no, f"axis {letter} is not supported: the simulator is 3-axis (X Y Z)")
        elif letter == "F":
            st.feed = v
        elif letter == "H":
            st.h.append(int(round(v)))
        elif letter == "M":
            end = _m_word(st, no, int(round(v)), t_word) or end
    if moved:
        if st.motion is None:
            st.fail(no, "coordinates without a motion mode: write G0 or G1")
        if st.loaded is None:
            st.fail(no, "a move before the first tool change: write T<n> M6 first")
        if st.motion == 1 and not st.feed > 0:
            st.fail(no, "G1 without a feed rate: add F")
        st.moves.append((*target, st.motion == 0, st.radius, st.loaded, no, st.spindle))
        st.pos = target
    return end


def _fast_move(st: _State, no: int, m: re.Match) -> bool:
    """A block ``[G0|G1 ]X.. Y.. Z..[ F..]`` as our writer prints it (most lines): applied here and
    True, or False to read it the general way (no tool yet, no motion mode, no feed)."""
    g, x, y, z, f = m.groups()
    motion = st.motion if g is None else int(g)
    feed = st.feed if f is None else float(f)
    if motion is None or st.loaded is None or (motion == 1 and not feed > 0):
        return False
    st.motion, st.feed = motion, feed
    zero = st.zero
    target = [float(x) + zero[0], float(y) + zero[1], float(z) + zero[2]]
    st.moves.append((*target, motion == 0, st.radius, st.loaded, no, st.spindle))
    st.pos = target
    return True


def read_program(
    program: str | Path,
    *,
    name: str = "",
    tools: Mapping[int, float] | None = None,
    program_zero_mm: Sequence[float] = (0.0, 0.0, 0.0),
) -> NcProgram:
    """Read one of our G-code programs.

    Parameters
    ----------
    program : str or Path
        A file, or the program's text (see :func:`program_source`).
    name : str
        Its name in the results (default: the file's stem, or ``"program"``).
    tools : mapping of int -> float, optional
        T number -> ball diameter, mm (the manifest's ``cam.tool_number`` / ``tool_diameter_mm``);
        tools not in it are taken from the file's tool comment.
    program_zero_mm : (3,) float
        The program zero in the cloud's frame: cloud = G-code + program zero.

    Returns
    -------
    NcProgram

    Raises
    ------
    InputError
        Anything the simulator cannot follow exactly (see the module's docstring), with file and line.
    """
    text, src = program_source(program)
    zero = [float(a) for a in program_zero_mm]
    if len(zero) != 3 or not all(math.isfinite(a) for a in zero):
        raise InputError(
            f"{src}: program zero {list(program_zero_mm)} must be three finite numbers [x, y, z] mm"
        )
    comments = {int(t): float(d) for t, d in _TOOL_COMMENT.findall(text)}
    st = _State(src, {int(k): float(v) for k, v in (tools or {}).items()}, comments, zero)
    for no, raw in enumerate(text.splitlines(), 1):
        m = _FAST.fullmatch(raw)
        if m is not None and _fast_move(st, no, m):
            continue
        line = _PAREN.sub(" ", raw).split(";", 1)[0]  # (comments), then a ; comment to the end
        if "(" in line or ")" in line:
            st.fail(no, "unbalanced or nested parentheses: a comment is (text) on one line")
        line = line.upper().strip().lstrip("/")
        if not line or line == "%":
            continue
        if _block(st, no, line):
            break
    return _assemble(st, name or (Path(src).stem if src != "<text>" else "program"))


def _assemble(st: _State, name: str) -> NcProgram:
    mv = st.moves
    xyz = np.array([m[:3] for m in mv], float).reshape(-1, 3)
    known = np.isfinite(xyz).all(axis=1)
    first = int(np.argmax(known)) if known.any() else len(mv)
    cols = list(zip(*mv, strict=True)) if mv else [()] * 8
    rapid, radius, tool, line, spin = (np.asarray(c) for c in cols[3:8])
    tips = xyz[first:]
    sl = slice(first + 1, None)
    notes = list(st.notes)
    if mv and (~np.asarray(rapid[sl], bool) & ~np.asarray(spin[sl], bool)).any():
        k = int(np.nonzero(~np.asarray(rapid[sl], bool) & ~np.asarray(spin[sl], bool))[0][0]) + first + 1
        notes.append(
            Notice(
                "gcode_feed_spindle_off",
                f"{name}: a feed move with the spindle stopped (line "
                f"{int(line[k])}): start the spindle (S.. M3) before cutting",
                None,
            )
        )
    lo = slice(0, first + 1)
    return NcProgram(
        name=name,
        source=st.src,
        tip_mm=tips,
        rapid=np.asarray(rapid[sl], bool),
        radius_mm=np.asarray(radius[sl], float),
        tool=np.asarray(tool[sl], int),
        line=np.asarray(line[sl], int),
        spindle_on=np.asarray(spin[sl], bool),
        lead_in_mm=xyz[lo],
        lead_in_rapid=np.asarray(rapid[lo], bool),
        lead_in_radius_mm=np.asarray(radius[lo], float),
        lead_in_line=np.asarray(line[lo], int),
        tools_mm=dict(st.used),
        work_offset=st.offset,
        length_offsets=tuple(st.h),
        notices=tuple(notes),
    )
