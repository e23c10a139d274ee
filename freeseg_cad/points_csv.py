"""``points.csv``: one row per input point, in input order (docs/format.md, "points.csv").

:func:`points_table` makes the table of a result (zero-copy over its arrays) and
:func:`write_points_csv` writes it with pyarrow's CSV writer; :func:`read_points_table` reads an
OUTDIR's file back into numpy columns, with errors that name the line at fault.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .constants import KINDS
from .errors import InputError

__all__ = ["COLUMNS", "REQUIRED_COLUMNS", "points_table", "write_points_csv", "read_points_table"]

#: The columns written, in order.
COLUMNS = ("x", "y", "z", "u", "v", "K", "H", "kind", "region", "k1", "k2", "z_fit")
#: Columns a reader needs (docs/format.md; ``k1``, ``k2``, ``z_fit`` are used if there).
REQUIRED_COLUMNS = ("x", "y", "z", "u", "v", "K", "H", "kind", "region")
_NUMERIC = ("x", "y", "z", "u", "v", "K", "H", "k1", "k2", "z_fit")
_TEXT = ("kind", "region")
_REWRITE = "rewrite the OUTDIR with `freeseg segment`"


def _numbers(a: np.ndarray):
    """A pyarrow array over a 1-D numpy array's buffer (zero-copy). ``pa.array`` of a numpy array or
    a list would import pandas (0.4-0.6 s of a cold command) to check whether it is a pandas object."""
    import pyarrow as pa

    a = np.ascontiguousarray(a)
    return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), len(a), [None, pa.py_buffer(a)])


def _strings(words: Sequence[str]):
    """A pyarrow string array of ``words`` built from its offsets and bytes (no pandas check)."""
    import pyarrow as pa

    enc = [w.encode() for w in words]
    offsets = np.concatenate([[0], np.cumsum([len(e) for e in enc])]).astype(np.int32)
    buffers = [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(enc))]
    return pa.Array.from_buffers(pa.string(), len(enc), buffers)


def points_table(res):
    """The rows of points.csv as a ``pyarrow.Table`` (over the result's arrays; strided columns copied)."""
    import pyarrow as pa

    p = res.cloud.points
    c = res.curvature
    seg = res.segmentation
    # text columns as dictionary arrays: no Python string per row (an object array of names holds
    # the GIL, beside the STEP translation; docs/benchmarks.md)
    kind = pa.DictionaryArray.from_arrays(_numbers(np.asarray(res.kinds, np.int32)), _strings(KINDS))
    if seg is not None:
        region = pa.DictionaryArray.from_arrays(
            _numbers(np.asarray(seg.point_region, np.int32)), _strings([r.id for r in seg.regions])
        )
    else:
        region = pa.DictionaryArray.from_arrays(_numbers(np.zeros(len(p), np.int32)), _strings([""]))
    columns = {
        "x": p[:, 0],
        "y": p[:, 1],
        "z": p[:, 2],
        "u": res.fit.uv[:, 0],
        "v": res.fit.uv[:, 1],
        "K": c.K,
        "H": c.H,
        "kind": kind,
        "region": region,
        "k1": c.k1,
        "k2": c.k2,
        "z_fit": res.fit.z_fit,
    }
    arrays = [v if isinstance(v, pa.Array) else _numbers(np.asarray(v, np.float64)) for v in columns.values()]
    return pa.Table.from_arrays(arrays, names=list(columns))


def write_points_csv(path: Path, table) -> None:
    """Write a :func:`points_table` table as ``points.csv`` (no quoting)."""
    import pyarrow.csv as pacsv

    pacsv.write_csv(table, str(path), pacsv.WriteOptions(quoting_style="none"))


# ------------------------------------------------------------------------------------------------
def _first_bad_line(path: Path, header: list[str], columns: Sequence[str]) -> str:
    """Where points.csv stops making sense (only called once pyarrow has refused the file)."""
    import csv

    numeric = [i for i, name in enumerate(header) if name in _NUMERIC and name in columns]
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


def _read_table(path: Path, columns: Sequence[str] | None = None):
    """points.csv -> (numeric columns, text columns as ``[(dictionary, indices), ...]`` per chunk).

    The text columns are read dictionary-encoded: a few distinct strings and an int32 index per
    row (not a Python string per row: ``to_pylist`` of the strings is slow, docs/benchmarks.md).
    """
    import csv

    import pyarrow as pa
    import pyarrow.csv as pacsv

    if not path.is_file():
        raise InputError(f"{path}: no such file; an OUTDIR written by `freeseg segment` holds points.csv")
    try:
        with open(path, newline="") as f:
            header = next(csv.reader([f.readline()]), [])
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc}); {_REWRITE}") from exc
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise InputError(
            f"{path}: line 1: the header lacks column(s) {', '.join(missing)} "
            f"(it has {', '.join(header)}); " + _REWRITE
        )
    wanted = [c for c in (_NUMERIC + _TEXT) if c in header and (columns is None or c in columns)]
    types = {c: pa.float64() for c in wanted if c in _NUMERIC}
    types.update({c: pa.dictionary(pa.int32(), pa.string()) for c in wanted if c in _TEXT})
    try:
        table = pacsv.read_csv(
            path,
            convert_options=pacsv.ConvertOptions(
                column_types=types, strings_can_be_null=False, include_columns=wanted
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowTypeError, OSError) as exc:
        where = _first_bad_line(path, header, wanted)
        raise InputError(f"{path}: {where} ({str(exc).splitlines()[0]}); " + _REWRITE) from exc
    if table.num_rows == 0:
        raise InputError(f"{path}: holds no points; " + _REWRITE)
    numeric = {c: table.column(c).to_numpy().astype(float, copy=False) for c in wanted if c in _NUMERIC}
    text = {
        c: [
            (ch.dictionary.to_pylist(), ch.indices.to_numpy(zero_copy_only=False))
            for ch in table.column(c).chunks
        ]
        for c in wanted
        if c in _TEXT
    }
    return numeric, text


def _decode(chunks, lookup) -> np.ndarray:
    """A dictionary-encoded column mapped through ``lookup(list of str) -> (k,) array``."""
    return np.concatenate([np.asarray(lookup(dic))[idx] for dic, idx in chunks]) if chunks else np.array([])


def read_points_table(path: str | Path, *, columns: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """Read an OUTDIR's points.csv (pyarrow's reader) into numpy columns.

    Parameters
    ----------
    path : path
    columns : sequence of str, optional
        Read (and check) only these columns; all by default. The header must hold
        :data:`REQUIRED_COLUMNS` either way.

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
    numeric, text = _read_table(Path(path), columns)
    out = dict(numeric)
    for name, chunks in text.items():
        out[name] = _decode(chunks, lambda dic: np.asarray(dic, dtype=object))
    return out
