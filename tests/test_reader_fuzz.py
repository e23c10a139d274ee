"""Fuzzing the cloud readers: whatever the bytes, read_cloud returns a valid cloud or raises
InputError (one line naming the file), and prints no warning (the CLI's stderr is one line)."""

from __future__ import annotations

import io
import os
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from freeseg_cad import cloud as cloud_module
from freeseg_cad.cloud import MAX_ABS_MM, MIN_POINTS, PointCloud, read_cloud
from freeseg_cad.errors import InputError

#: Examples per test; FREESEG_FUZZ_EXAMPLES=5000 for a deeper, randomised run (the default is derandomised).
EXAMPLES = int(os.environ.get("FREESEG_FUZZ_EXAMPLES", "200"))
SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=EXAMPLES == 200,
)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def outcome(path) -> PointCloud | InputError:
    """read_cloud's result or its InputError; anything else (or a warning) fails the test."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = read_cloud(path)
        except InputError as exc:
            result = exc
    assert not caught, [str(w.message) for w in caught]
    if isinstance(result, InputError):
        msg = str(result)
        assert msg.startswith(f"{path}: ") and "\n" not in msg, msg
    else:
        p = result.points
        assert p.ndim == 2 and p.shape[1] == 3 and p.shape[0] >= MIN_POINTS and p.dtype == np.float64
        assert np.isfinite(p).all() and np.abs(p).max() <= MAX_ABS_MM
    return result


def put(folder, name: str, data: bytes):
    path = folder / name
    path.write_bytes(data)
    return path


def reference_outcome(path):
    """read_cloud through the line-by-line reference parser only (pandas' fast path switched off)."""
    saved = cloud_module._windows_nan
    cloud_module._windows_nan = lambda data: True
    try:
        return outcome(path)
    finally:
        cloud_module._windows_nan = saved


def fast_outcome(path, *, numpy: bool):
    """read_cloud with the plain-table path (numpy) on, as in a cold command, or off (pandas)."""
    saved = cloud_module._pandas_loaded
    cloud_module._pandas_loaded = (lambda: False) if numpy else (lambda: True)
    try:
        return outcome(path)
    finally:
        cloud_module._pandas_loaded = saved


# -- random bytes -------------------------------------------------------------------------------
@SETTINGS
@given(data=st.binary(max_size=3000), suffix=st.sampled_from([".txt", ".csv", ".xyz", ".ply", ".npy", ""]))
@example(data=b"\x93NUMPY", suffix=".txt")
@example(data=b"ply\n", suffix=".txt")
@example(data=b"\xff\xfe\x00", suffix=".txt")
@example(data=b"\xef\xbb\xbf", suffix=".txt")
def test_random_bytes(folder, data, suffix):
    path = put(folder, "random" + suffix, data)
    res, ref = outcome(path), reference_outcome(path)
    assert type(res) is type(ref)
    if isinstance(res, InputError):
        assert str(res) == str(ref)
    else:
        np.testing.assert_array_equal(res.points, ref.points)


# -- near-valid text with injected faults --------------------------------------------------------
SEPS = [" ", "  ", "\t", ",", ", ", ";"]
EOLS = ["\n", "\r\n", "\r"]
#: Comment text: any printable character (a NUL in a comment makes the file binary, rightly).
PRINTABLE = st.text(st.characters(blacklist_categories=("Cc", "Cs")), max_size=30)
FAULT_TOKENS = [
    "abc",
    "1.2.3",
    "--1",
    "0x1F",
    "1e",
    "nan",
    "inf",
    "-inf",
    "NA",
    "",
    "١",
    "1.#QNAN",
    "\x00",
    "é",
]


@st.composite
def near_valid_text(draw):
    """A grid cloud as text with a few random edits: (bytes, line of a certain fault or None, lines)."""
    m = draw(st.integers(3, 8))
    g = np.arange(m, dtype=float) * draw(st.sampled_from([1.0, 0.5, 1e-3, 250.0]))
    X, Y = np.meshgrid(g, g, indexing="ij")
    z = np.sin(X.ravel() * 0.3) + 0.1 * Y.ravel() + draw(st.sampled_from([0.0, 1e6, -3.5]))
    pts = np.column_stack([X.ravel(), Y.ravel(), z])
    sep = draw(st.sampled_from(SEPS))
    eol = draw(st.sampled_from(EOLS))
    extra = draw(st.sampled_from(["", " 255 0 128", "   "]))
    rows = [
        sep.join(repr(float(v)) for v in r) + (extra.replace(" ", sep) if extra.strip() else extra)
        for r in pts
    ]
    lines = []
    if draw(st.booleans()):
        lines.append("# " + draw(PRINTABLE))
    if draw(st.booleans()):
        lines.append("")
    if draw(st.booleans()):
        lines.append(sep.join(["x", "y", "z"]))
    lines.extend(rows)
    word_line = None
    certain = draw(st.booleans())
    kinds = (
        ["blank", "comment", "dup"]
        if certain
        else ["token", "drop", "add", "blank", "comment", "dup", "garbage", "swap"]
    )
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(kinds))
        k = draw(st.integers(0, len(lines) - 1))
        if kind == "token":
            toks = lines[k].split(sep) if sep.strip() else lines[k].split()
            if toks:
                j = draw(st.integers(0, len(toks) - 1))
                toks[j] = draw(st.sampled_from(FAULT_TOKENS) | st.text(max_size=5))
                lines[k] = sep.join(toks)
        elif kind == "drop":
            lines[k] = lines[k].rsplit(sep, 1)[0]
        elif kind == "add":
            lines[k] = lines[k] + sep + "1.0"
        elif kind == "blank":
            lines.insert(k, draw(st.sampled_from(["", "   ", "\t"])))
        elif kind == "comment":
            lines.insert(k, "#" + draw(PRINTABLE))
        elif kind == "dup":
            if lines[k] in rows:
                lines.insert(k, lines[k])
        elif kind == "garbage":
            lines.insert(k, draw(st.text(max_size=20)).replace("\n", "").replace("\r", ""))
        else:
            j = draw(st.integers(0, len(lines) - 1))
            lines[k], lines[j] = lines[j], lines[k]
    if certain:
        # one clean, certain fault: a word replacing one number of one data line (the rest is benign)
        k = draw(st.sampled_from([i for i, s in enumerate(lines) if s in rows]))
        toks = lines[k].split(sep) if sep.strip() else lines[k].split()
        toks[draw(st.integers(0, 2))] = draw(st.sampled_from(["abc", "zz9", "x1", "foo"]))
        lines[k] = sep.join(toks)
        word_line = k + 1
    text = eol.join(lines) + draw(st.sampled_from(["", eol]))
    enc = draw(st.sampled_from(["utf-8", "utf-8-sig", "utf-16", "latin-1"]))
    return text.encode(enc, errors="replace"), word_line, lines


@SETTINGS
@given(case=near_valid_text(), suffix=st.sampled_from([".txt", ".csv", ".xyz"]))
def test_near_valid_text(folder, case, suffix):
    data, word_line, lines = case
    path = put(folder, "near" + suffix, data)
    res = fast_outcome(path, numpy=False)
    ref = reference_outcome(path)
    # the fast paths (numpy's for plain tables, pandas') and the reference parser agree on every file
    for got in (res, fast_outcome(path, numpy=True)):
        if isinstance(got, InputError):
            assert isinstance(ref, InputError) and str(ref) == str(got), (str(got), str(ref))
        else:
            assert isinstance(ref, PointCloud), str(ref)
            np.testing.assert_array_equal(got.points, ref.points)
    if word_line is not None:
        assert isinstance(res, InputError), lines
        assert f": line {word_line}: " in str(res) and "is not a number" in str(res), (str(res), word_line)


# -- random PLY headers --------------------------------------------------------------------------
PLY_TYPES = ["char", "uchar", "short", "ushort", "int", "uint", "float", "double", "float32", "int8", "bogus"]


@st.composite
def ply_file(draw):
    fmt = draw(st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian", "binary", ""]))
    lines = ["ply"] if draw(st.integers(0, 9)) else [draw(st.sampled_from(["PLY", "ply x", ""]))]
    if draw(st.integers(0, 9)):
        lines.append(f"format {fmt} 1.0")
    count = draw(st.integers(-2, 60))
    props = draw(st.lists(st.sampled_from(["x", "y", "z", "red", "nx"]), min_size=0, max_size=6))
    lines.append(f"element {draw(st.sampled_from(['vertex', 'vertex', 'face']))} {count}")
    for p in props:
        if draw(st.integers(0, 9)) == 0:
            lines.append(f"property list uchar int {p}")
        else:
            lines.append(f"property {draw(st.sampled_from(PLY_TYPES))} {p}")
    if draw(st.booleans()):
        lines.append("element face 1")
        lines.append("property list uchar int vertex_indices")
    for _ in range(draw(st.integers(0, 2))):
        lines.insert(
            draw(st.integers(1, len(lines))),
            draw(
                st.sampled_from(
                    [
                        "comment hi",
                        "obj_info x",
                        "",
                        "element",
                        "property",
                        "property float",
                        "junk 1 2",
                        # lines trimesh's header parser alone would skip or misread
                        "comment end_header",
                        "element end_header 2",
                        "property float x y",
                        "property float\xa0w",
                        "format ascii 1.0",
                        "comment Me\xdfmaschine",
                        "property int64 id",
                    ]
                )
            ),
        )
    if draw(st.integers(0, 9)):
        lines.append("end_header")
    head = ("\n".join(lines) + draw(st.sampled_from(["\n", "\r\n", ""]))).encode("latin-1")
    body_kind = draw(st.sampled_from(["grid", "bytes", "floats"]))
    if body_kind == "grid":
        n = max(count, 0)
        g = np.arange(n, dtype=float)
        cols = [g % 7, g // 7, np.sin(g)] + [np.ones(n)] * max(len(props) - 3, 0)
        if fmt == "ascii":
            body = "\n".join(" ".join(repr(float(c[i])) for c in cols) for i in range(n)).encode()
        else:
            body = np.column_stack(cols).astype("<f4").tobytes()
        if draw(st.booleans()) and body:
            cut = draw(st.integers(0, len(body)))
            body = body[:cut] + draw(st.binary(max_size=8)) + body[cut:]
    elif body_kind == "bytes":
        body = draw(st.binary(max_size=800))
    else:
        body = np.asarray(draw(st.lists(st.floats(width=32), max_size=200)), "<f4").tobytes()
    return head + body


@SETTINGS
@given(data=ply_file(), suffix=st.sampled_from([".ply", ".txt"]))
def test_random_ply(folder, data, suffix):
    outcome(put(folder, "fuzz" + suffix, data))


# -- valid PLY in the many shapes exporters write ------------------------------------------------
#: PLY scalar types and their numpy codes (the PLY 1.0 names, the sized names, and int64/float16 in the wild).
PLY_SCALARS = dict(
    char="i1", uchar="u1", short="i2", ushort="u2", int="i4", uint="u4", float="f4", double="f8",
    int8="i1", uint8="u1", int16="i2", uint16="u2", int32="i4", uint32="u4", float32="f4",
    float64="f8", int64="i8", float16="f2",
)  # fmt: skip
COMMENTS = ["comment scanner 7", "comment end_header is written last", "obj_info probe 3.5 um",
            "comment Me\xdfmaschine, H\xf6he", "comment", ""]  # fmt: skip


@st.composite
def valid_ply(draw):
    """A valid PLY (any format, x y z in any order among extra properties of any type, comments and
    blank lines anywhere after 'ply', CRLF, a face element of triangles and quads after the vertices,
    trailing bytes) and the points it holds, exactly."""
    m = draw(st.integers(5, 8))
    i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    pts = np.column_stack(
        [i.ravel() * 0.5, j.ravel() * 0.25, (i * j % 5).ravel() * 0.125 - 1.0]
    )  # exact in f2
    fmt = draw(st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian"]))
    real = st.sampled_from(["float", "double", "float32", "float64"])
    extras = draw(st.lists(st.sampled_from(["red", "nx", "intensity", "id", "w"]), unique=True, max_size=4))
    props = [(c, draw(real)) for c in "xyz"] + [
        (e, draw(st.sampled_from(sorted(PLY_SCALARS)))) for e in extras
    ]
    props = draw(st.permutations(props))
    lines = [f"format {fmt} 1.0", f"element vertex {len(pts)}"] + [f"property {t} {n}" for n, t in props]
    faces = [draw(st.sampled_from([3, 4])) for _ in range(draw(st.integers(0, 3)))]
    if faces:
        lines += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    for _ in range(draw(st.integers(0, 3))):
        lines.insert(draw(st.integers(0, len(lines))), draw(st.sampled_from(COMMENTS)))
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    head = eol.join(["ply", *lines, "end_header"]).encode("latin-1") + eol.encode()
    cols = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    if fmt == "ascii":
        rows = [
            " ".join(repr(float(cols[n][k])) if n in cols else "1" for n, _ in props) for k in range(len(pts))
        ]
        rows += [" ".join(map(str, [f] + list(range(f)))) for f in faces]
        return head + (eol.join(rows) + eol).encode(), pts
    order = "<" if fmt == "binary_little_endian" else ">"
    rec = np.zeros(len(pts), [(n, order + PLY_SCALARS[t]) for n, t in props])
    for n, _ in props:
        rec[n] = cols.get(n, 1)
    body = rec.tobytes() + b"".join(bytes([f]) + np.arange(f, dtype=order + "i4").tobytes() for f in faces)
    return head + body + draw(st.sampled_from([b"", b"\n", bytes(7)])), pts


@SETTINGS
@given(case=valid_ply(), suffix=st.sampled_from([".ply", ".txt"]))
def test_valid_ply_reads_exactly(folder, case, suffix):
    data, pts = case
    res = outcome(put(folder, "valid" + suffix, data))
    assert isinstance(res, PointCloud), str(res)
    np.testing.assert_array_equal(res.points, pts)


# -- random .npy ---------------------------------------------------------------------------------
NPY_DTYPES = ["<f8", ">f8", "<f4", "<f2", "<i4", ">i8", "u1", "?", "<c16", "<U3", "S2", "V8", "<M8[s]"]


@st.composite
def npy_file(draw):
    kind = draw(st.sampled_from(["valid", "header", "flip", "records"]))
    if kind == "records":
        names = draw(
            st.lists(st.sampled_from(["x", "y", "z", "X", "w"]), min_size=1, max_size=4, unique=True)
        )
        dt = np.dtype([(nm, draw(st.sampled_from(["<f8", "<i2", "<U2", "<c8"]))) for nm in names])
        a = np.zeros(draw(st.integers(0, 60)), dt)
        b = io.BytesIO()
        np.save(b, a)
        return b.getvalue()
    shape = tuple(draw(st.lists(st.integers(0, 40), min_size=0, max_size=3)))
    dtype = np.dtype(draw(st.sampled_from(NPY_DTYPES)))
    count = int(np.prod(shape)) if shape else 1
    nbytes = count * dtype.itemsize
    if nbytes <= 512:  # hypothesis draws small payloads; big ones come from a seeded generator
        payload = draw(st.binary(min_size=nbytes, max_size=nbytes))
    else:
        payload = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).bytes(nbytes)
    raw = np.frombuffer(payload, dtype)
    if kind == "valid" and dtype.kind == "f" and len(shape) == 2:
        raw = np.random.default_rng(count).uniform(-50, 50, count).astype(dtype)
    a = raw.reshape(shape) if shape else raw.reshape(())
    b = io.BytesIO()
    np.save(b, a, allow_pickle=False)
    data = bytearray(b.getvalue())
    if kind == "header":
        # rewrite the header dict with random shapes, dtypes and junk
        which = draw(st.integers(0, 2))
        if which == 0:
            hdr = (
                f"{{'descr': '<f8', 'fortran_order': False, 'shape': ({draw(st.integers(-5, 10**12))}, 3), }}"
            )
        elif which == 1:
            descr = draw(st.sampled_from(["<f8", "|O", "<f16", "xyz", "<V0", "[('x', '<f8')]"]))
            order = draw(st.sampled_from(["True", "False", "1"]))
            shape = (draw(st.integers(0, 50)), draw(st.integers(0, 6)))
            hdr = f"{{'descr': '{descr}', 'fortran_order': {order}, 'shape': {shape}, }}"
        else:
            hdr = draw(st.text(max_size=60))
        enc = hdr.encode("latin-1", "replace")
        major = draw(st.sampled_from([1, 2, 3, 9]))
        ln = len(enc).to_bytes(2 if major == 1 else 4, "little")
        data = bytearray(b"\x93NUMPY" + bytes([major, 0]) + ln + enc + b"\n" + draw(st.binary(max_size=400)))
    elif kind == "flip":
        for _ in range(draw(st.integers(1, 6))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
        if draw(st.booleans()):
            data = data[: draw(st.integers(0, len(data)))]
    return bytes(data)


@SETTINGS
@given(data=npy_file(), suffix=st.sampled_from([".npy", ".dat"]))
def test_random_npy(folder, data, suffix):
    outcome(put(folder, "fuzz" + suffix, data))


# -- in-memory arrays ----------------------------------------------------------------------------
@SETTINGS
@given(
    a=st.one_of(
        st.lists(
            st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=5), max_size=40
        ),
        st.lists(st.lists(st.integers(-(10**20), 10**20), min_size=3, max_size=3), max_size=40),
        st.lists(st.text(max_size=3), max_size=5),
    )
)
def test_from_array(a):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            c = PointCloud.from_array(a, name="mem")
            assert c.points.shape[1] == 3 and np.isfinite(c.points).all()
        except InputError as exc:
            assert str(exc).startswith("mem: ")
    assert not caught, [str(w.message) for w in caught]
