"""Reading point clouds: ``x y z`` text (whitespace or commas, ``#`` comments, optional header,
extra columns such as RGB ignored), ``.csv``, ``.xyz``, ``.ply`` and ``.npy``.

Every fault is one :class:`~freeseg_cad.errors.InputError` whose message names the file, the
line where there is one, what is wrong and what to do. The fast path is pandas' C parser (1e6
``x y z`` lines in ~0.3 s here); only when it fails or finds a gap does a slow line-by-line scan
run, to name the line.
"""

from __future__ import annotations

import hashlib
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["PointCloud", "read_cloud", "validate_points", "MIN_POINTS", "MAX_ABS_MM"]

#: Fewest points a surface fit accepts (a bicubic patch needs 16; a trustworthy one more).
MIN_POINTS = 25
#: Largest coordinate magnitude accepted, mm (10 m: bigger is a unit or a parsing error).
MAX_ABS_MM = 1e7
_NUM = re.compile(r"^[+-]?(\d+\.?\d*([eE][+-]?\d+)?|\.\d+([eE][+-]?\d+)?|nan|inf|infinity)$", re.IGNORECASE)


@dataclass(frozen=True)
class PointCloud:
    """A measured cloud, in input order.

    Attributes
    ----------
    points : (n, 3) float
        x, y, z in mm.
    path : str
        Where it came from ("<array>" for in-memory data).
    sha256 : str
        Of the file's bytes (of the array's bytes for in-memory data).
    """

    points: np.ndarray
    path: str = "<array>"
    sha256: str = ""

    @property
    def n(self) -> int:
        return int(self.points.shape[0])

    @classmethod
    def from_array(cls, points, *, name: str = "<array>") -> PointCloud:
        """Validate an (n, 3) array (or (n, >=3): extra columns dropped) and wrap it."""
        a = np.asarray(points, dtype=float)
        if a.ndim != 2 or a.shape[1] < 3:
            raise InputError(f"{name}: expected an (n, 3) array of x y z, got shape {a.shape}")
        a = np.ascontiguousarray(a[:, :3])
        validate_points(a, name)
        return cls(a, name, hashlib.sha256(a.tobytes()).hexdigest())


def read_cloud(path: str | Path) -> PointCloud:
    """Read and validate a cloud file.

    Parameters
    ----------
    path : str or Path
        ``.npy`` (n, 3) array, ``.ply`` (ASCII or binary vertex element with x, y, z), anything else
        as text with three or more numeric columns.

    Returns
    -------
    PointCloud

    Raises
    ------
    InputError
        Missing file, a directory, binary garbage, non-numeric tokens, ragged rows, fewer than 3
        columns, NaN/inf, too few points, degenerate extent, conflicting z at the same (x, y),
        absurd magnitudes.
    """
    p = Path(path)
    name = str(path)
    if not p.exists():
        raise InputError(f"{name}: no such file; check the path")
    if p.is_dir():
        raise InputError(f"{name}: is a directory, not a cloud file; give the file inside it")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{name}: cannot be read ({exc.strerror}); check its permissions") from exc
    digest = hashlib.sha256(data).hexdigest()
    suffix = p.suffix.lower()
    if suffix == ".npy":
        pts, lines = _read_npy(data, name), None
    elif suffix == ".ply":
        pts, lines = _read_ply(data, name), None
    else:
        pts, lines = _read_text(data, name)
    validate_points(pts, name, lines=lines)
    return PointCloud(pts, name, digest)


# -- formats ------------------------------------------------------------------------------------
def _read_npy(data: bytes, name: str) -> np.ndarray:
    try:
        a = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as exc:  # numpy raises ValueError / OSError / EOFError on garbage
        raise InputError(f"{name}: not a valid .npy array ({exc}); save it with numpy.save(points)") from exc
    if a.ndim != 2 or a.shape[1] < 3 or not np.issubdtype(a.dtype, np.number):
        raise InputError(f"{name}: .npy holds shape {a.shape} of {a.dtype}; expected (n, 3) numbers x y z")
    return np.ascontiguousarray(a[:, :3], dtype=float)


_PLY_TYPES = {
    "char": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "int": "i4", "uint": "u4",
    "float": "f4", "double": "f8", "int8": "i1", "uint8": "u1", "int16": "i2", "uint16": "u2",
    "int32": "i4", "uint32": "u4", "float32": "f4", "float64": "f8",
}


def _read_ply(data: bytes, name: str) -> np.ndarray:
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise InputError(f"{name}: line 1: not a PLY file (no 'ply' magic or no end_header)")
    header = data[:end].decode("ascii", "replace").splitlines()
    body_start = data.index(b"\n", end) + 1
    fmt, elements, current = None, [], None
    for i, line in enumerate(header, 1):
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else None
        elif tok[0] == "element":
            current = [tok[1], int(tok[2]), []]
            elements.append(current)
        elif tok[0] == "property" and current is not None:
            if tok[1] == "list":
                current[2].append((tok[-1], None))
            elif tok[1] in _PLY_TYPES:
                current[2].append((tok[2], _PLY_TYPES[tok[1]]))
            else:
                raise InputError(f"{name}: line {i}: unknown PLY property type {tok[1]!r}")
    if not elements or elements[0][0] != "vertex":
        raise InputError(f"{name}: PLY has no leading 'vertex' element; export the cloud as vertices")
    _, count, props = elements[0]
    names = [n for n, _ in props]
    if not {"x", "y", "z"} <= set(names) or any(t is None for _, t in props):
        raise InputError(f"{name}: PLY vertex element needs scalar x, y, z properties (has {names})")
    body = data[body_start:]
    if fmt == "ascii":
        rows, _ = _read_text(body, name, offset=len(header) + 1, allow_header=False, min_cols=len(names))
        arr = rows if rows.shape[0] <= count else rows[:count]
        if arr.shape[0] < count:
            raise InputError(f"{name}: PLY promises {count} vertices, holds {arr.shape[0]}")
        return np.column_stack([arr[:, names.index(c)] for c in "xyz"])
    if fmt in ("binary_little_endian", "binary_big_endian"):
        order = "<" if fmt == "binary_little_endian" else ">"
        dt = np.dtype([(n, order + t) for n, t in props])
        if len(body) < dt.itemsize * count:
            raise InputError(f"{name}: PLY promises {count} vertices but the file is truncated")
        v = np.frombuffer(body, dtype=dt, count=count)
        return np.column_stack([v[c].astype(float) for c in "xyz"])
    raise InputError(f"{name}: unknown PLY format {fmt!r}")


def _read_text(data: bytes, name: str, *, offset: int = 0, allow_header: bool = True, min_cols: int = 3):
    """Parse text; return ``(points (n, >=3), line numbers or None)``."""
    import pandas as pd

    head = data[:65536]
    if b"\x00" in head:
        raise InputError(f"{name}: looks binary (NUL bytes), not x y z text; export the cloud as text")
    try:
        text_head = head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 4:
            raise InputError(
                f"{name}: is not text (invalid UTF-8 at byte {exc.start}); export the cloud as x y z text"
            ) from exc
        text_head = head[: exc.start].decode("utf-8")
    lines = text_head.splitlines()
    first, header_lines = None, 0
    for i, line in enumerate(lines):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        first = (i, s)
        break
    if first is None:
        raise InputError(f"{name}: holds no data lines (empty or comments only); expected x y z per line")
    comma = "," in first[1] or ";" in first[1]
    sep = "," if "," in first[1] else (";" if ";" in first[1] else None)
    tokens = _split(first[1], sep)
    numeric = [bool(_NUM.match(t)) for t in tokens]
    names = None
    if not all(numeric):
        if allow_header and not any(numeric):
            header_lines = first[0] + 1
            names = [t.strip().lower() for t in tokens]
        else:
            bad = tokens[numeric.index(False)]
            raise InputError(
                f"{name}: line {first[0] + 1 + offset}: {bad!r} is not a number; expected x y z numbers"
            )
    try:
        df = pd.read_csv(
            io.BytesIO(data),
            sep=sep if comma else r"\s+",
            header=None,
            comment="#",
            skiprows=header_lines,
            skip_blank_lines=True,
            dtype=np.float64,
            engine="c",
            skipinitialspace=True,
        )
    except pd.errors.EmptyDataError:
        raise InputError(f"{name}: has a header but no data lines; expected x y z per line") from None
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError):
        _scan_for_fault(data, name, sep, header_lines, offset, min_cols)
        raise InputError(f"{name}: cannot be parsed as x y z text; check the separators") from None
    a = df.to_numpy(dtype=float)
    if a.shape[1] < 3:
        line = header_lines + 1 + offset if header_lines else first[0] + 1 + offset
        raise InputError(
            f"{name}: line {line}: {a.shape[1]} column(s); expected at least 3 (x y z), extra columns are ignored"
        )
    if names is not None and {"x", "y", "z"} <= set(names) and len(names) == a.shape[1]:
        a = a[:, [names.index("x"), names.index("y"), names.index("z")]]
    a3 = np.ascontiguousarray(a[:, :3])
    if np.isnan(a).any():
        # pandas pads short rows with NaN: tell a literal NaN from a missing field
        _scan_for_fault(data, name, sep, header_lines, offset, min_cols)
    return a3, _LineMap(data, sep, header_lines, offset)


def _split(s: str, sep: str | None) -> list[str]:
    if sep is None:
        return s.split()
    return [t.strip() for t in s.split(sep)]


def _iter_data_lines(data: bytes, skip: int):
    text = data.decode("utf-8", "replace")
    for i, line in enumerate(text.splitlines()):
        if i < skip:
            continue
        s = line.split("#", 1)[0].strip()
        if s:
            yield i + 1, s


def _scan_for_fault(data: bytes, name: str, sep, header_lines: int, offset: int, min_cols: int) -> None:
    """Find the first bad line and raise its error (slow path, only on failure)."""
    ncol = None
    for lineno, s in _iter_data_lines(data, header_lines):
        toks = _split(s, sep)
        for t in toks:
            if not _NUM.match(t):
                raise InputError(f"{name}: line {lineno + offset}: {t!r} is not a number; expected x y z numbers")
        if ncol is None:
            ncol = len(toks)
            if ncol < min_cols:
                raise InputError(
                    f"{name}: line {lineno + offset}: {ncol} column(s); expected at least {min_cols} (x y z)"
                )
        elif len(toks) != ncol:
            raise InputError(
                f"{name}: line {lineno + offset}: {len(toks)} columns where line(s) before have {ncol}; "
                "every row needs the same columns"
            )
        for t in toks[:3]:
            if t.lower() in ("nan",):
                raise InputError(f"{name}: line {lineno + offset}: NaN; remove or re-measure the point")


class _LineMap:
    """Line numbers of data rows, computed only when an error needs one."""

    def __init__(self, data: bytes, sep, header_lines: int, offset: int):
        self._args = (data, header_lines, offset)

    def __getitem__(self, row: int) -> int:
        data, header_lines, offset = self._args
        for k, (lineno, _) in enumerate(_iter_data_lines(data, header_lines)):
            if k == row:
                return lineno + offset
        return -1


def validate_points(pts: np.ndarray, name: str, *, lines=None) -> None:
    """Check a parsed cloud; raise :class:`InputError` naming the fault (and line, for text).

    Checks: finite, at least :data:`MIN_POINTS`, magnitudes under :data:`MAX_ABS_MM`, a 2D extent
    in xy (not one point, not a line), and a height field (no two z at the same x, y).
    """

    def where(row: int) -> str:
        if lines is None:
            return f"point {row + 1}"
        return f"line {lines[row]}"

    n = pts.shape[0]
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        r = int(np.argmax(bad))
        what = "NaN" if np.isnan(pts[r]).any() else "inf"
        raise InputError(f"{name}: {where(r)}: {what} in the coordinates; remove or re-measure the point")
    big = (np.abs(pts) > MAX_ABS_MM).any(axis=1)
    if big.any():
        r = int(np.argmax(big))
        raise InputError(
            f"{name}: {where(r)}: coordinate {np.abs(pts[r]).max():.3g} mm is absurd (over {MAX_ABS_MM:.0e} mm); "
            "the cloud must be in mm"
        )
    if n < MIN_POINTS:
        raise InputError(f"{name}: only {n} points; a surface fit needs at least {MIN_POINTS}")
    xy = pts[:, :2]
    ext = xy.max(axis=0) - xy.min(axis=0)
    scale = float(max(ext.max(), np.abs(xy).max(), 1.0))
    if ext.max() <= 1e-9 * scale:
        raise InputError(f"{name}: all {n} points share one (x, y); a surface needs an area of points")
    c = xy - xy.mean(axis=0)
    sv = np.linalg.svd(c[:: max(1, n // 100_000)], compute_uv=False)
    if sv[-1] <= 1e-6 * sv[0]:
        raise InputError(f"{name}: the points lie on a line in xy; a surface needs an area of points")
    if ext.min() <= 1e-6 * scale:
        raise InputError(f"{name}: the cloud has no extent in {'xy'[int(np.argmin(ext))]}; a surface needs an area")
    # height field: quantise (x, y) to 1e-9 of the extent and look for equal keys with different z
    q = max(float(ext.max()) * 1e-9, 1e-12)
    ix = np.round((xy[:, 0] - xy[:, 0].min()) / q).astype(np.int64)
    iy = np.round((xy[:, 1] - xy[:, 1].min()) / q).astype(np.int64)
    key = ix * (int(iy.max()) + 1) + iy
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = np.flatnonzero(ks[1:] == ks[:-1])
    if same.size:
        za, zb = pts[order[same], 2], pts[order[same + 1], 2]
        tol = 1e-6 * max(float(np.ptp(pts[:, 2])), 1.0)
        clash = np.abs(za - zb) > tol
        if clash.any():
            j = int(np.argmax(clash))
            a, b = sorted((int(order[same[j]]), int(order[same[j] + 1])))
            raise InputError(
                f"{name}: {where(a)} and {where(b)} have the same (x, y) = ({pts[a, 0]:g}, {pts[a, 1]:g}) with z "
                f"{pts[a, 2]:g} and {pts[b, 2]:g}: not a height field over xy (two layers?); keep one surface"
            )
