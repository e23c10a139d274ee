"""Reading point clouds: ``x y z`` text (whitespace, commas or semicolons, ``#`` comments, an
optional header, extra columns such as RGB ignored), ``.csv``, ``.xyz``, ``.ply`` (ASCII and
binary) and ``.npy``.

Every fault is one :class:`~freeseg_cad.errors.InputError` whose message names the file, the
line where there is one, what is wrong and what to do; a library's exception is wrapped ``from``
it. ``.npy`` is read by ``numpy.load(allow_pickle=False)``, a PLY header by trimesh. Text goes
through pandas' C parser; when it fails, or pads a short row with NaN, a line-by-line parser in
Python takes over: it is the reference grammar (:data:`_NUM`), names the first bad line, or
returns the same array when pandas merely disagreed about a token.

Text details
------------
- Encodings: UTF-8 (with or without a byte-order mark), UTF-16 with a byte-order mark (Windows
  "Unicode" exports), and Latin-1 comments and headers around ASCII numbers.
- Lines end in ``\\n``, ``\\r\\n`` or ``\\r``; line numbers count every physical line (comments and
  blank lines included), 1-based.
- Separators are sniffed from the first data line: ``;`` (optionally with decimal commas,
  ``1,5;2,25;0,5``), ``,``, or blanks/tabs (optionally with decimal commas). A separator at the
  end of every line is tolerated, a line of only separators counts as blank.
- A header is a first non-comment line of words only; with ``x``, ``y``, ``z`` among its names
  those columns are used, otherwise the first three.
- ``#`` starts a comment only at the start of a line or after a blank or separator: ``-1.#IND``
  (an old Windows NaN) is a bad number, not ``-1.`` and a comment.
"""

from __future__ import annotations

import hashlib
import io
import re
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["PointCloud", "read_cloud", "validate_points", "MIN_POINTS", "MAX_ABS_MM", "MIN_EXTENT_MM"]

#: Fewest points a surface fit accepts (a bicubic patch needs 16; a trustworthy one more).
MIN_POINTS = 25
#: Largest coordinate magnitude accepted, mm (10 km: bigger is a unit or a parsing error).
MAX_ABS_MM = 1e7
#: Smallest xy extent accepted, mm (1 µm: smaller is a unit error, e.g. a cloud in metres of a tiny part).
MIN_EXTENT_MM = 1e-3
#: The numbers the text reader accepts (ASCII digits only; pandas' C parser agrees on these).
_NUM = re.compile(
    r"^[+-]?(\d+\.?\d*([eE][+-]?\d+)?|\.\d+([eE][+-]?\d+)?|nan|inf|infinity)$", re.IGNORECASE | re.ASCII
)
_NUM_DECIMAL_COMMA = re.compile(r"^[+-]?(\d+,?\d*([eE][+-]?\d+)?|,\d+([eE][+-]?\d+)?)$", re.ASCII)
_EOL = re.compile(r"\r\n|\r|\n")
_BLANKS = re.compile(r"[ \t]+")
_HEAD_BYTES = 65536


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
        """Validate an (n, 3) array (or (n, >=3): extra columns dropped) and wrap it.

        Raises
        ------
        InputError
            Not an (n, >=3) array of real numbers, or any fault of :func:`validate_points`.
        """
        try:
            raw = np.asarray(points)
            if raw.dtype.kind == "c":
                raise TypeError("complex numbers")
            with np.errstate(invalid="ignore", over="ignore"):  # signalling NaNs: validated below
                a = raw.astype(float, copy=False)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"{name}: expected an (n, 3) array of x y z numbers ({exc})") from exc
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
        ``.npy`` (n, >=3) array, ``.ply`` (ASCII or binary vertex element with x, y, z), anything
        else as text with three or more numeric columns. A file that starts with the ``.npy`` or
        PLY magic is read as such whatever its name.

    Returns
    -------
    PointCloud
        The points in file order, mm.

    Raises
    ------
    InputError
        Missing file, a directory, binary garbage, non-numeric tokens, ragged rows, fewer than 3
        columns, NaN/inf, too few points, degenerate extent, conflicting z at the same (x, y),
        absurd magnitudes; a malformed or truncated PLY or .npy.
    """
    p = Path(path)
    name = str(path)
    try:
        exists, is_dir = p.exists(), p.is_dir()
    except (OSError, ValueError) as exc:  # name too long, NUL byte, ...
        raise InputError(f"{name[:200]}: not a usable file name ({exc}); check the path") from exc
    if not exists:
        raise InputError(f"{name}: no such file; check the path")
    if is_dir:
        raise InputError(f"{name}: is a directory, not a cloud file; give the file inside it")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{name}: cannot be read ({exc.strerror}); check its permissions") from exc
    digest = hashlib.sha256(data).hexdigest()
    suffix = p.suffix.lower()
    if suffix == ".npy" or data.startswith(b"\x93NUMPY"):
        pts, lines = _read_npy(data, name), None
    elif suffix == ".ply" or re.match(rb"ply[ \t]*\r?\n", data):
        pts, lines = _read_ply(data, name)
    else:
        pts, lines = _read_text(data, name)
    validate_points(pts, name, lines=lines)
    return PointCloud(pts, name, digest)


# -- .npy ----------------------------------------------------------------------------------------
_NPY_HINT = "save it with numpy.save(path, points) where points is (n, 3) float"


def _read_npy(data: bytes, name: str) -> np.ndarray:
    """An (n, >=3) numeric array, or a 1D structured array with fields x, y, z; numpy reads the file
    (``np.load(allow_pickle=False)``: Python objects are refused, never unpickled)."""
    if not data.startswith(b"\x93NUMPY"):
        raise InputError(f"{name}: not a .npy file (no NUMPY magic; an .npz or text renamed?); {_NPY_HINT}")
    try:
        a = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as exc:  # ValueError, SyntaxError, tokenize's TokenError, MemoryError (a huge shape)
        why = _why(exc)
        if "allow_pickle" in why:
            what = ".npy holds Python objects, which are not read (unsafe)"
        elif why.startswith("EOF: reading array data") or isinstance(exc, MemoryError):
            what = f".npy is truncated: its header promises more data than the file holds ({why})"
        else:
            what = f"not a valid .npy array ({why})"
        raise InputError(f"{name}: {what}; {_NPY_HINT}") from exc
    if a.dtype.names is not None:
        return _npy_fields(a, name)
    if a.ndim == 2 and a.shape[0] == 3 and a.shape[1] > 3 and a.dtype.kind in "iuf":
        raise InputError(
            f"{name}: .npy holds shape {a.shape}: transposed? expected (n, 3) rows x y z; save points.T"
        )
    if a.ndim != 2 or a.shape[1] < 3 or a.dtype.kind not in "iuf":
        raise InputError(
            f"{name}: .npy holds shape {a.shape} of {a.dtype}; expected (n, 3) real numbers x y z"
        )
    with np.errstate(invalid="ignore"):  # float32 signalling NaNs warn on the cast: validated later
        return np.ascontiguousarray(a[:, :3], dtype=float)


def _npy_fields(a: np.ndarray, name: str) -> np.ndarray:
    """The x, y, z fields (any case) of a 1D record array as (n, 3) float."""
    names = [n.lower() for n in a.dtype.names]
    if not (a.ndim == 1 and {"x", "y", "z"} <= set(names) and len(set(names)) == len(names)):
        raise InputError(f"{name}: .npy holds a record array with fields {a.dtype.names}; {_NPY_HINT}")
    fields = [a[a.dtype.names[names.index(c)]] for c in "xyz"]
    if not all(f.ndim == 1 and f.dtype.kind in "iuf" for f in fields):
        kinds = ", ".join(str(f.dtype) for f in fields)
        raise InputError(f"{name}: .npy fields x, y, z are {kinds}, not real numbers; {_NPY_HINT}")
    with np.errstate(invalid="ignore"):  # signalling NaNs: validated later
        return np.column_stack([f.astype(float) for f in fields])


def _why(exc: BaseException) -> str:
    """A library exception's text on one line (at most 200 characters)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text[:200]


# -- .ply ----------------------------------------------------------------------------------------
_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
_PLY_HINT = "export the cloud as PLY vertices (x, y, z) or as x y z text"
_PLY_COMMENT = re.compile(r"(comment|obj_info)(\s.*)?")
_PLY_FORMAT = re.compile(rf"format\s+({'|'.join(_PLY_FORMATS)})\s+\S+")
#: The header lines after the format line that are not comments (trimesh's parser skips or misreads others).
_PLY_DECL = re.compile(r"element\s+\S+\s+\d+|property\s+(list\s+\S+\s+)?\S+\s+\S+")
_PLY_SYNTAX = {
    "element": "is a malformed element line (expected 'element NAME COUNT')",
    "property": "is a malformed property line "
    "(expected 'property TYPE NAME' or 'property list COUNT_TYPE TYPE NAME')",
    "": "is not a PLY header line (expected 'element ...', 'property ...' or 'comment ...')",
}


def _read_ply(data: bytes, name: str):
    """The vertex element's x, y, z; ``(points (n, 3), line numbers or None)``.

    trimesh parses the header (:func:`_ply_elements`); a binary vertex block is read with the dtype
    trimesh builds from it, an ASCII one by the text reader (pandas, with the line of every fault;
    trimesh's ASCII reader is much slower and passes over bad tokens). Elements after the vertices
    (faces, edges) are not read, so a mesh of triangles and quads or trailing bytes are no fault.
    """
    header, body_at = _ply_head(data, name)
    end_line = len(header) + 1
    elements, ascii_body = _ply_elements(header, name)
    count, props = elements["vertex"]["length"], elements["vertex"]["properties"]
    names = list(props)
    body = data[body_at:]
    cols = [names.index(c) for c in "xyz"]
    if ascii_body:
        if count == 0:
            return np.zeros((0, 3)), None
        a, lines, _ = _parse_table(
            body, name, offset=end_line, allow_header=False, min_cols=len(names), nrows=count
        )
        if a.shape[1] != len(names):
            raise InputError(
                f"{name}: line {lines[0]}: {a.shape[1]} values where the header declares "
                f"{len(names)} vertex properties ({' '.join(names)})"
            )
        if a.shape[0] < count:
            raise InputError(
                f"{name}: PLY promises {count} vertices, holds {a.shape[0]}: truncated; export the file again"
            )
        return np.ascontiguousarray(a[:, cols]), lines
    dt = np.dtype([(f"f{k}", t) for k, t in enumerate(props.values())])  # trimesh's '<f4', '>f8', ...
    if len(body) < dt.itemsize * count:
        raise InputError(
            f"{name}: PLY promises {count} vertices ({dt.itemsize * count} bytes) but holds "
            f"{len(body)} bytes after the header: truncated; export the file again"
        )
    v = np.frombuffer(body, dtype=dt, count=count)
    with np.errstate(invalid="ignore"):  # signalling NaNs: validated later
        return np.column_stack([v[f"f{k}"].astype(float) for k in cols]), None


def _ply_head(data: bytes, name: str) -> tuple[list[str], int]:
    """``(header lines before end_header, byte offset of the body)``; the header is read as Latin-1."""
    m = re.search(rb"(?:^|(?<=\r))end_header[ \t]*(\r\n|\r|\n|$)", data[: 1 << 20], re.MULTILINE)
    if not data.startswith(b"ply") or m is None:
        raise InputError(
            f"{name}: line 1: not a PLY file (no 'ply' magic or no end_header line); {_PLY_HINT}"
        )
    header = _EOL.split(data[: m.start()].decode("latin-1"))
    if header and header[-1] == "":
        header.pop()
    if header[0].strip() != "ply":
        raise InputError(
            f"{name}: line 1: {header[0].strip()[:80]!r} where a PLY file starts with 'ply'; {_PLY_HINT}"
        )
    return header, m.end()


def _ply_elements(header: list[str], name: str) -> tuple[dict, bool]:
    """trimesh's reading of the header: ``(elements, ascii)``, the vertex element first with scalar,
    distinct x, y, z. ``elements[k]`` is ``{"length": count, "properties": {name: dtype string}}``.

    trimesh's parser (``trimesh.exchange.ply._parse_header``: private, the same from trimesh 3 to 5)
    skips lines it does not know, takes line 2 for the format whatever it says, stops at any line
    holding the word ``end_header`` (a comment too) and folds a repeated name into one, all silently.
    So it is handed 'ply', the format line and the element and property lines, each checked first
    (:data:`_PLY_FORMAT`, :data:`_PLY_DECL`), and what it returns is checked against those lines.
    Comments (anywhere, any text, Latin-1) and blank lines are skipped.
    """
    from trimesh.exchange import ply as trimesh_ply

    parse = trimesh_ply._parse_header  # outside the try: a trimesh without it is our failure, not the file's
    decl = [
        (i, s.strip()) for i, s in enumerate(header, 1) if s.strip() and not _PLY_COMMENT.fullmatch(s.strip())
    ]
    if len(decl) < 2 or not _PLY_FORMAT.fullmatch(decl[1][1]):
        i, s = decl[1] if len(decl) > 1 else (len(header) + 1, "end_header")
        expected = f"'format F 1.0' with F one of {', '.join(_PLY_FORMATS)}"
        raise _ply_line_error(
            name, i, s, f"is not the format line that must follow 'ply' (expected {expected})"
        )
    for i, s in decl[2:]:
        if not _PLY_DECL.fullmatch(s):
            raise _ply_line_error(name, i, s, _PLY_SYNTAX.get(s.split()[0], _PLY_SYNTAX[""]))
    raw = ("".join(s + "\n" for _, s in decl) + "end_header\n").encode("utf-8")
    stream = io.BytesIO(raw)
    try:
        parsed = parse(stream)
    except Exception as exc:  # ValueError, KeyError (an unknown type), IndexError
        i, s = decl[max(1, min(raw.count(b"\n", 0, stream.tell()), len(decl))) - 1]
        why = f"unknown type {exc.args[0]!r}" if isinstance(exc, KeyError) else _why(exc)
        raise _ply_line_error(name, i, s, f"is a PLY header line trimesh cannot read ({why})") from exc
    elements, ascii_body = parsed[:2]  # (elements, is_ascii, texture file name)
    if stream.tell() != len(raw):  # e.g. 'element end_header 3'
        i, s = decl[max(1, min(raw.count(b"\n", 0, stream.tell()), len(decl))) - 1]
        raise _ply_line_error(name, i, s, "ends the PLY header early (it holds the word end_header)")
    _check_ply_vertex(elements, decl, name)
    return elements, ascii_body


def _check_ply_vertex(elements: dict, lines: list[tuple[int, str]], name: str) -> None:
    """The vertex element leads, no name is declared twice, and x, y, z are scalars."""
    if not elements or next(iter(elements)) != "vertex":
        raise InputError(f"{name}: PLY has no leading 'vertex' element; export the cloud as vertices")
    decl = [(i, s.split()) for i, s in lines[2:]]
    starts = [k for k, (_, tok) in enumerate(decl) if tok[0] == "element"] + [len(decl)]
    names = [tok[-1] for _, tok in decl[1 : starts[1]]]  # the vertex element's properties
    seen: set[tuple[str, str]] = set()
    for i, tok in decl[: starts[1]] + [decl[k] for k in starts[1:-1]]:  # vertex lines, other elements
        key = (tok[0], tok[1] if tok[0] == "element" else tok[-1])
        if key in seen:
            raise _ply_line_error(name, i, " ".join(tok), f"declares {key[0]} {key[1]!r} a second time")
        seen.add(key)
    props = elements["vertex"]["properties"]
    if list(props) != names or len(elements) != len(starts) - 1:  # a line trimesh read otherwise
        raise InputError(
            f"{name}: the PLY header's vertex properties {names} are not what trimesh read "
            f"({list(props)}); {_PLY_HINT}"
        )
    if not {"x", "y", "z"} <= set(names) or any("$LIST" in t for t in props.values()):
        raise InputError(
            f"{name}: PLY vertex element needs distinct scalar x, y, z properties (has {names}); {_PLY_HINT}"
        )


def _ply_line_error(name: str, line: int, text: str, what: str) -> InputError:
    return InputError(f"{name}: line {line}: {text[:80]!r} {what}; {_PLY_HINT}")


# -- text ----------------------------------------------------------------------------------------
def _read_text(data: bytes, name: str):
    """``(points (n, 3), line numbers)`` of an x y z text file."""
    a, lines, names = _parse_table(data, name)
    if names is not None and {"x", "y", "z"} <= set(names) and len(names) == a.shape[1]:
        return np.ascontiguousarray(a[:, [names.index(c) for c in "xyz"]]), lines
    return np.ascontiguousarray(a[:, :3]), lines


def _decode(data: bytes, name: str) -> tuple[bytes, str]:
    """Normalise the encoding; return ``(bytes for the parser, its encoding)``."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        try:
            data = data.decode("utf-16").encode("utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(
                f"{name}: starts like UTF-16 text but is not ({exc.reason}); save it as UTF-8 text"
            ) from exc
    elif data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    head = data[:_HEAD_BYTES]
    if b"\x00" in head:
        raise InputError(f"{name}: looks binary (NUL bytes), not x y z text; export the cloud as text")
    try:
        head.decode("utf-8")
        return data, "utf-8"
    except UnicodeDecodeError as exc:
        if exc.start >= len(head) - 4 and len(data) > len(head):  # a character cut by the head
            return data, "utf-8"
        start = exc.start
    # Latin-1 comments or header words around ASCII numbers are text; anything else is not
    for line in _EOL.split(head.decode("latin-1")):
        if not line.split("#", 1)[0].isascii():
            raise InputError(
                f"{name}: is not text (invalid UTF-8 at byte {start}); export the cloud as x y z text"
            )
    return data, "latin-1"


def _lines(text: str):
    """``(line number, content without comment, stripped)`` of every line with content."""
    for i, line in enumerate(_EOL.split(text), 1):
        s = line.split("#", 1)[0].strip()
        if s:
            yield i, s


def _sniff(line: str) -> tuple[str | None, str]:
    """``(separator or None for blanks, decimal mark)`` that splits ``line`` into numbers."""
    cands = []
    if ";" in line:
        cands += [(";", ","), (";", ".")] if "," in line else [(";", ".")]
    if "," in line:
        cands += [(",", "."), (None, ",")]
    cands.append((None, "."))
    ok = [(sep, dec) for sep, dec in cands if all(_is_num(t, dec) for t in _split(line, sep))]
    for sep, dec in ok:
        if len(_split(line, sep)) >= 3:
            return sep, dec
    return ok[0] if ok else cands[0]


def _is_num(tok: str, decimal: str) -> bool:
    tok = tok.strip('"')
    return bool((_NUM_DECIMAL_COMMA if decimal == "," else _NUM).match(tok))


def _split(s: str, sep: str | None) -> list[str]:
    if sep is None:
        return _BLANKS.split(s)
    toks = [t.strip(" \t") for t in s.split(sep)]
    if len(toks) > 1 and toks[-1] == "":  # a separator at the end of the line
        toks.pop()
    return toks


def _parse_table(
    data: bytes,
    name: str,
    *,
    offset: int = 0,
    allow_header: bool = True,
    min_cols: int = 3,
    nrows: int | None = None,
):
    """Parse numeric text; return ``(array (n, ncol), line numbers, header names or None)``."""
    if offset == 0:
        data, encoding = _decode(data, name)
    else:
        encoding = "latin-1"
    firsts = _first_lines(data, encoding)
    if not firsts:
        raise InputError(f"{name}: holds no data lines (empty or comments only); expected x y z per line")
    first = firsts[0]
    header_lines, names = 0, None
    words = [t for t in re.split(r"[\s,;]+", first[1]) if t]
    numeric = [_is_num(t, ".") or _is_num(t, ",") for t in words]
    data_line = first
    if not all(numeric):
        if allow_header and not any(numeric):
            header_lines = first[0]
            if len(firsts) < 2:
                raise InputError(
                    f"{name}: line {first[0] + offset}: a header but no data lines after it; "
                    "expected x y z per line"
                )
            data_line = firsts[1]
        else:
            bad = words[numeric.index(False)]
            raise InputError(
                f"{name}: line {first[0] + offset}: {bad!r} is not a number; expected x y z numbers"
            )
    sep, decimal = _sniff(data_line[1])
    if header_lines:
        hs = ";" if sep == ";" else ("," if sep == "," else None)
        names = [t.strip('"').strip().lower() for t in _split(first[1], hs)]
    slow = _windows_nan(data)  # pandas would read '-1.#IND' as -1 and a comment
    a = None
    # pandas' skiprows miscounts blank lines in files with bare-CR line ends: cut the bytes instead
    body = memoryview(data)[_after_line(data, header_lines) :] if header_lines else data
    if not slow and nrows is None and decimal == "." and not _pandas_loaded():
        a = _plain_table(body, encoding, sep)
    if not slow and a is None:
        import pandas as pd

        try:
            df = pd.read_csv(
                io.BytesIO(body),
                sep=sep if sep else r"\s+",
                decimal=decimal,
                header=None,
                comment="#",
                skip_blank_lines=True,
                dtype=np.float64,
                engine="c",
                skipinitialspace=True,
                nrows=nrows,
                encoding=encoding,
                encoding_errors="replace",
                na_filter=True,
                quoting=0,
            )
            a = df.to_numpy(dtype=float)
        except (
            ValueError,
            pd.errors.ParserError,
            pd.errors.EmptyDataError,
            UnicodeDecodeError,
            OverflowError,
        ):
            # EmptyDataError too: pandas gives up on a first line of blanks and a comment (' #')
            slow = True
    if not slow:
        if sep is not None and a.shape[1] > min_cols and np.isnan(a[:, -1]).all():
            a = a[:, :-1]  # a separator at the end of every line
        if np.isnan(a).any():
            slow = True  # pandas pads short rows and reads 'NA' etc. as NaN: tell them apart
        elif a.shape[1] < min_cols:
            raise InputError(
                f"{name}: line {data_line[0] + offset}: {a.shape[1]} column(s); {_want(min_cols)}"
            )
    if slow:
        text = data.decode(encoding, "replace")
        a, lines = _slow_parse(text, name, sep, decimal, header_lines, offset, min_cols, nrows)
        return a, lines, names
    return a, _LineMap(data, encoding, header_lines, offset), names


#: The bytes a plain table of numbers holds (any other, deleted by ``bytes.translate``, is left over:
#: 8x faster than a regular expression's search for one).
_PLAIN_BYTES = b"0123456789eE+-. \t\r\n,;"
_COMMENT = re.compile(rb"#[^\r\n]*")
#: Up to this size numpy reads a plain table faster than pandas' import and parse together (1e5 lines:
#: 0.14 s against 0.4-0.6 s); beyond it pandas' faster parser wins (1e6 lines: 1.4-2.0 s against 0.9-1.2 s).
PLAIN_MAX_BYTES = 16 * 2**20


def _pandas_loaded() -> bool:
    """Where pandas is loaded already (a long-lived host, a test session) its parser is the faster
    one; a cold command reads a plain table with numpy and never imports it. Both give the same bits."""
    return "pandas" in sys.modules


def _plain_table(body, encoding: str, sep: str | None) -> np.ndarray | None:
    """The table by numpy's ``loadtxt`` when the text holds nothing but numbers with ``.`` decimals,
    separators, line ends and ``#`` comments (no header, quote, word or NaN): the common measured cloud,
    read without importing pandas (0.6 s of a cold command). None for anything else, or when
    ``loadtxt`` refuses it (uneven rows, empty fields): the pandas reader then decides, as before.

    ``loadtxt`` converts like Python's ``float`` (correctly rounded), as the reference grammar does.
    """
    if encoding not in ("utf-8", "utf-8-sig", "latin-1", "ascii") or len(body) > PLAIN_MAX_BYTES:
        return None
    raw = bytes(body)
    if b"#" in raw:  # comments go as in pandas (comment="#"; '-1.#IND' never reaches here)
        raw = _COMMENT.sub(b"", raw)
    if raw.translate(None, _PLAIN_BYTES):  # a byte no plain table holds
        return None
    if b"\r" in raw:  # bare-CR or CR-LF line ends: numpy splits on \n only
        raw = raw.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # an empty input warns: not this path's to judge
            a = np.loadtxt(io.StringIO(raw.decode("ascii")), delimiter=sep, comments=None, ndmin=2)
    except (ValueError, UserWarning):
        return None
    return a if a.size else None


def _after_line(data: bytes, k: int) -> int:
    """Byte offset just after the ``k``-th line end (``\\n``, ``\\r\\n`` or ``\\r``)."""
    for i, m in enumerate(re.finditer(rb"\r\n|\r|\n", data), 1):
        if i == k:
            return m.end()
    return len(data)


def _first_lines(data: bytes, encoding: str, k: int = 2) -> list[tuple[int, str]]:
    """The first ``k`` lines with content (from the head; from the whole text after a long preamble)."""
    out = []
    for line in _lines(data[:_HEAD_BYTES].decode(encoding, "replace")):
        out.append(line)
        if len(out) == k:
            return out
    if len(data) > _HEAD_BYTES:
        out = []
        for line in _lines(data.decode(encoding, "replace")):
            out.append(line)
            if len(out) == k:
                break
    return out


_WINDOWS_NAN_TOKEN = re.compile(r"[+-]?\d*\.#\S*")


def _windows_nan(data: bytes) -> bool:
    """True if a ``#`` follows a point, as in ``-1.#IND``, ``1.#QNAN``, ``1.#INF`` or ``1.#QO`` (old
    MSVC output for NaN and inf, which pandas would read as ``-1.`` and a comment); one vectorised pass."""
    b = np.frombuffer(data, dtype=np.uint8)
    at = np.flatnonzero(b[1:] == 35)
    return bool(at.size) and bool((b[at] == 46).any())


def _slow_parse(
    text: str, name: str, sep, decimal: str, header_lines: int, offset: int, min_cols: int, nrows: int | None
):
    """The reference parser: every line checked; raises at the first fault."""
    rows, linenos, ncol = [], [], None
    for i, line in enumerate(_EOL.split(text), 1):
        if i <= header_lines:
            continue
        body, hashmark, rest = line.partition("#")
        s = body.strip()
        if hashmark and body.endswith(".") and (m := _WINDOWS_NAN_TOKEN.search(line)):
            raise InputError(
                f"{name}: line {i + offset}: {m.group(0)[:40]!r} is not a number (a Windows NaN or "
                "inf); remove or re-measure the point"
            )
        if not s:
            continue
        toks = _split(s, sep)
        if all(t == "" for t in toks):
            continue  # a line of separators only (spreadsheet exports)
        vals = []
        for t in toks:
            t = t.strip('"')
            if t == "":
                raise InputError(
                    f"{name}: line {i + offset}: an empty field (two separators in a row); "
                    "expected x y z numbers"
                )
            if not _is_num(t, decimal):
                raise InputError(
                    f"{name}: line {i + offset}: {t[:40]!r} is not a number; expected x y z numbers"
                )
            vals.append(float(t.replace(",", ".")) if decimal == "," else float(t))
        if ncol is None:
            ncol = len(vals)
            if ncol < min_cols:
                raise InputError(f"{name}: line {i + offset}: {ncol} column(s); {_want(min_cols)}")
        elif len(vals) != ncol:
            raise InputError(
                f"{name}: line {i + offset}: {len(vals)} columns where the lines before have {ncol}; "
                "every row needs the same columns"
            )
        rows.append(vals)
        linenos.append(i + offset)
        if nrows is not None and len(rows) >= nrows:
            break
    if not rows:
        raise InputError(f"{name}: holds no data lines; expected x y z per line")
    return np.asarray(rows, dtype=float), np.asarray(linenos, dtype=np.int64)


def _want(min_cols: int) -> str:
    if min_cols == 3:
        return "expected at least 3 (x y z), extra columns are ignored"
    return f"expected {min_cols}, one per vertex property of the PLY header"


class _LineMap:
    """Line numbers of data rows, computed only when an error needs one."""

    def __init__(self, data: bytes, encoding: str, header_lines: int, offset: int):
        self._args = (data, encoding, header_lines, offset)

    def __getitem__(self, row: int) -> int:
        data, encoding, header_lines, offset = self._args
        k = -1
        for lineno, s in _lines(data.decode(encoding, "replace")):
            if lineno <= header_lines or not s.strip(",; \t"):
                continue
            k += 1
            if k == row:
                return lineno + offset
        return -1


# -- checks --------------------------------------------------------------------------------------
def validate_points(pts: np.ndarray, name: str, *, lines=None) -> None:
    """Check a parsed cloud; raise :class:`InputError` naming the fault (and line, for text).

    Parameters
    ----------
    pts : (n, 3) float
        x, y, z, mm.
    name : str
        The file name for the message.
    lines : indexable, optional
        ``lines[row]`` is the 1-based line number of row ``row`` (text files).

    Checks: finite, magnitudes under :data:`MAX_ABS_MM`, at least :data:`MIN_POINTS`, a 2D
    extent in xy of at least :data:`MIN_EXTENT_MM` (not one point, not a line), and a height
    field (no two z at the same x, y; exact duplicates are allowed).
    """

    def where(row: int) -> str:
        if lines is None:
            return f"point {row + 1}"
        return f"line {lines[row]}"

    n = pts.shape[0]
    lo, hi = (pts.min(axis=0), pts.max(axis=0)) if n else (np.zeros(3), np.zeros(3))
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):  # min/max propagate NaN; inf shows
        r = int(np.argmax(~np.isfinite(pts).all(axis=1)))
        what = "NaN" if np.isnan(pts[r]).any() else "inf"
        raise InputError(f"{name}: {where(r)}: {what} in the coordinates; remove or re-measure the point")
    if max(-float(lo.min()), float(hi.max())) > MAX_ABS_MM:
        r = int(np.argmax((np.abs(pts) > MAX_ABS_MM).any(axis=1)))
        raise InputError(
            f"{name}: {where(r)}: coordinate {np.abs(pts[r]).max():.3g} mm is absurd "
            f"(over {MAX_ABS_MM:.0e} mm); the cloud must be in mm"
        )
    if n < MIN_POINTS:
        raise InputError(f"{name}: only {n} point{'s' * (n != 1)}; a surface fit needs at least {MIN_POINTS}")
    xy = pts[:, :2]
    ext = hi[:2] - lo[:2]
    scale = float(max(ext.max(), np.abs(lo[:2]).max(), np.abs(hi[:2]).max(), 1.0))
    if ext.max() <= 1e-9 * scale:
        raise InputError(f"{name}: all {n} points share one (x, y); a surface needs an area of points")
    c = xy - xy.mean(axis=0)
    sv = np.linalg.svd(c[:: max(1, n // 100_000)], compute_uv=False)
    if sv[-1] <= 1e-6 * sv[0]:
        raise InputError(f"{name}: the points lie on a line in xy; a surface needs an area of points")
    if ext.min() <= 1e-6 * scale:
        raise InputError(
            f"{name}: the cloud has no extent in {'xy'[int(np.argmin(ext))]}; a surface needs an area"
        )
    if ext.max() < MIN_EXTENT_MM:
        raise InputError(
            f"{name}: the cloud spans only {ext.max():.3g} mm in xy; the cloud must be in mm "
            "(is it in metres?)"
        )
    # height field: quantise (x, y) to 1e-9 of the extent and look for equal keys with different z
    q = max(float(ext.max()) * 1e-9, 1e-12)
    ix = np.round((xy[:, 0] - lo[0]) / q).astype(np.int64)
    iy = np.round((xy[:, 1] - lo[1]) / q).astype(np.int64)
    key = ix * (int(iy.max()) + 1) + iy
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = np.flatnonzero(ks[1:] == ks[:-1])
    if same.size:
        za, zb = pts[order[same], 2], pts[order[same + 1], 2]
        tol = 1e-6 * max(float(hi[2] - lo[2]), 1.0)
        clash = np.abs(za - zb) > tol
        if clash.any():
            j = int(np.argmax(clash))
            a, b = sorted((int(order[same[j]]), int(order[same[j] + 1])))
            raise InputError(
                f"{name}: {where(a)} and {where(b)} have the same (x, y) = ({pts[a, 0]:g}, {pts[a, 1]:g}) "
                f"with z {pts[a, 2]:g} and {pts[b, 2]:g}: not a height field over xy (two layers?); "
                "keep one surface"
            )
