"""read_cloud: every format it accepts, and the exact message (file, line, fault) of every refusal."""

from __future__ import annotations

import hashlib
import io
import re
import warnings

import numpy as np
import pytest

from freeseg_cad.cloud import MAX_ABS_MM, MIN_POINTS, PointCloud, read_cloud, validate_points
from freeseg_cad.errors import InputError
from freeseg_cad.workpieces import sample_points, workpiece


@pytest.fixture(scope="module")
def pts() -> np.ndarray:
    """A 10 x 10 mm piece of the saddle workpiece at 1 mm pitch, in a stable row order, with
    values that are not round (so a lost digit or a swapped column shows)."""
    p = sample_points(workpiece("saddle", 10.0), pitch_mm=1.0, noise_mm=0.0035, seed=3)
    return p + np.array([100.125, -40.5, 3.0])


def fmt_rows(p: np.ndarray, sep: str = " ", extra: str = "") -> list[str]:
    return [sep.join(repr(float(v)) for v in row) + extra for row in p]


def write(tmp_path, name: str, content: str | bytes):
    path = tmp_path / name
    if isinstance(content, str):
        content = content.encode()
    path.write_bytes(content)
    return path


def check_read(path, p):
    c = read_cloud(path)
    assert isinstance(c, PointCloud)
    assert c.points.shape == p.shape
    assert c.points.dtype == np.float64 and c.points.flags.c_contiguous
    np.testing.assert_allclose(c.points, p, rtol=0, atol=1e-5 * np.abs(p).max())  # float32 formats
    assert c.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert c.path == str(path)
    return c


# -- accepted text layouts ------------------------------------------------------------------------
TEXT_LAYOUTS = {
    "spaces.txt": lambda p: "\n".join(fmt_rows(p)) + "\n",
    "no_final_newline.txt": lambda p: "\n".join(fmt_rows(p)),
    "tabs.txt": lambda p: "\n".join(fmt_rows(p, "\t")) + "\n",
    "many_blanks.txt": lambda p: (
        "\n".join("  " + r.replace(" ", " \t  ") + "   " for r in fmt_rows(p)) + "\n"
    ),
    "commas.txt": lambda p: "\n".join(fmt_rows(p, ",")) + "\n",
    "comma_space.csv": lambda p: "\n".join(fmt_rows(p, ", ")) + "\n",
    "semicolons.txt": lambda p: "\n".join(fmt_rows(p, ";")) + "\n",
    "decimal_comma_semicolons.txt": lambda p: "\n".join(r.replace(".", ",") for r in fmt_rows(p, ";")) + "\n",
    "decimal_comma_tabs.txt": lambda p: "\n".join(r.replace(".", ",") for r in fmt_rows(p, "\t")) + "\n",
    "comments.txt": lambda p: (
        "# CMM export\n# probe 3.5 um\n\n"
        + "\n".join(r + (f"  # point {i}" if i % 7 == 0 else "") for i, r in enumerate(fmt_rows(p)))
        + "\n# end\n"
    ),
    "header.txt": lambda p: "x y z\n" + "\n".join(fmt_rows(p)) + "\n",
    "blank_then_comment_first.txt": lambda p: " #\n  # c\n" + "\n".join(fmt_rows(p)) + "\n",
    "comment_blank_header.txt": lambda p: "# part 7\n\nX Y Z\n\n" + "\n".join(fmt_rows(p)) + "\n",
    "header_csv.csv": lambda p: "x,y,z\n" + "\n".join(fmt_rows(p, ",")) + "\n",
    "quoted.csv": lambda p: (
        '"x","y","z"\n' + "\n".join(",".join(f'"{v!r}"' for v in map(float, r)) for r in p)
    ),
    "rgb_paper_cmm.txt": lambda p: "\n".join(fmt_rows(p, " ", " 255 128 0")) + "\n",
    "rgb_header.txt": lambda p: "x y z r g b\n" + "\n".join(fmt_rows(p, " ", " 12 34 56")) + "\n",
    "crlf.xyz": lambda p: "\r\n".join(["# windows"] + fmt_rows(p)) + "\r\n",
    "cr_only.xyz": lambda p: "\r".join(fmt_rows(p)) + "\r",
    "trailing_comma.csv": lambda p: "\n".join(fmt_rows(p, ",", ",")) + "\n",
    "separator_lines.csv": lambda p: "x,y,z\n" + "\n".join(fmt_rows(p, ",")) + "\n,,\n,,\n",
    "exponents.txt": lambda p: "\n".join(" ".join(f"{v:.12e}" for v in r) for r in p) + "\n",
    "exponents_upper.txt": lambda p: "\n".join(" ".join(f"{v:.12E}" for v in r) for r in p) + "\n",
    "plus_signs.txt": lambda p: "\n".join(" ".join(f"{v:+.12f}" for v in r) for r in p) + "\n",
}


@pytest.mark.parametrize("name", sorted(TEXT_LAYOUTS))
def test_text_layouts(tmp_path, pts, name):
    check_read(write(tmp_path, name, TEXT_LAYOUTS[name](pts)), pts)


@pytest.mark.parametrize("name", sorted(TEXT_LAYOUTS))
def test_numpy_and_pandas_read_every_layout_to_the_same_bits(tmp_path, pts, name, monkeypatch):
    """The plain-table path (numpy's loadtxt, taken for plain numbers) and the pandas path give the
    same array, bit for bit, and the same line numbers of a fault; only plain tables take the former."""
    import freeseg_cad.cloud as cloud

    path = write(tmp_path, name, TEXT_LAYOUTS[name](pts))
    monkeypatch.setattr(cloud, "_pandas_loaded", lambda: False)  # as in a cold command
    taken = []
    real = cloud._plain_table
    monkeypatch.setattr(cloud, "_plain_table", lambda *a: taken.append(real(*a)) or taken[-1])
    fast = read_cloud(path).points
    monkeypatch.setattr(cloud, "_plain_table", lambda *a: None)
    slow = read_cloud(path).points
    assert np.array_equal(fast, slow)
    plain = name in ("spaces.txt", "no_final_newline.txt", "tabs.txt", "many_blanks.txt", "commas.txt")
    plain |= name in ("comma_space.csv", "semicolons.txt", "header.txt", "header_csv.csv", "crlf.xyz")
    plain |= name in ("cr_only.xyz", "exponents.txt", "exponents_upper.txt", "plus_signs.txt")
    plain |= name in ("rgb_paper_cmm.txt", "rgb_header.txt", "comment_blank_header.txt")
    plain |= name in ("comments.txt", "blank_then_comment_first.txt")
    assert (bool(taken) and taken[-1] is not None) == plain, taken


def test_a_plain_cloud_is_read_without_pandas(tmp_path, pts):
    import subprocess
    import sys

    path = write(tmp_path, "plain.txt", "x y z\n" + "\n".join(fmt_rows(pts)) + "\n")
    code = (
        "import sys; from freeseg_cad.cloud import read_cloud; "
        f"c = read_cloud({str(path)!r}); print(c.n, 'pandas' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == [str(len(pts)), "False"]


def test_the_points_table_is_built_without_pandas():
    """points.csv's table from buffers: pa.array / pa.table would import pandas to check types."""
    import subprocess
    import sys

    code = (
        "import sys, types, numpy as np; from freeseg_cad.points_csv import points_table\n"
        "n = 5; a = np.arange(n, dtype=float); c = types.SimpleNamespace(K=a, H=a, k1=a, k2=a)\n"
        "res = types.SimpleNamespace(cloud=types.SimpleNamespace(points=np.c_[a, a, a]), curvature=c,\n"
        "    kinds=np.zeros(n, int), segmentation=None, fit=types.SimpleNamespace(uv=np.c_[a, a], z_fit=a))\n"
        "t = points_table(res); print(t.num_rows, t.column('kind')[0], 'pandas' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["5", "convex", "False"]


def test_header_names_pick_columns(tmp_path, pts):
    """With x, y, z named in the header, the columns are taken by name, not by position."""
    text = "id z x y\n" + "\n".join(
        f"{i} {float(z)!r} {float(x)!r} {float(y)!r}" for i, (x, y, z) in enumerate(pts)
    )
    check_read(write(tmp_path, "named.txt", text), pts)


def test_unnamed_header_takes_first_three_columns(tmp_path, pts):
    text = "X[mm] Y[mm] Z[mm] intensity\n" + "\n".join(fmt_rows(pts, " ", " 7"))
    check_read(write(tmp_path, "units.txt", text), pts)


@pytest.mark.parametrize("encoding", ["utf-8-sig", "utf-16", "latin-1"])
def test_encodings(tmp_path, pts, encoding):
    """A UTF-8 BOM, Windows "Unicode" (UTF-16 with BOM) and Latin-1 comments around ASCII numbers."""
    text = "# Höhe über Tisch, Meßmaschine\nx y z\n" + "\n".join(fmt_rows(pts)) + "\n"
    check_read(write(tmp_path, f"enc_{encoding}.txt", text.encode(encoding)), pts)


def test_long_comment_preamble(tmp_path, pts):
    """Over 64 KiB of comments before the header and the data (the sniffing window)."""
    pre = "".join(f"# metadata line {i} " + "." * 80 + "\n" for i in range(1000))
    check_read(write(tmp_path, "preamble.txt", pre + "x y z\n" + "\n".join(fmt_rows(pts))), pts)


def test_exact_duplicates_are_allowed(tmp_path, pts):
    """A point measured twice (same x, y, z) is no second layer."""
    p = np.vstack([pts, pts[5:6]])
    check_read(write(tmp_path, "dup.txt", "\n".join(fmt_rows(p))), p)


def test_input_order_is_kept(tmp_path, pts):
    perm = np.random.default_rng(0).permutation(len(pts))
    check_read(write(tmp_path, "shuffled.txt", "\n".join(fmt_rows(pts[perm]))), pts[perm])


def test_workpiece_sample_file_reads(pts):
    """The shipped sample clouds (the CLI's own writer) read back."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "models" / "samples" / "saddle_1mm.txt"
    if not path.exists():
        pytest.skip("models/samples not shipped in this checkout")
    c = read_cloud(path)
    assert c.n == 101 * 101
    np.testing.assert_allclose(c.points[:, :2].min(axis=0), [0, 0])
    np.testing.assert_allclose(c.points[:, :2].max(axis=0), [100, 100])


# -- PLY ------------------------------------------------------------------------------------------
def ply_bytes(p, fmt, *, props=("float x", "float y", "float z"), extra_cols=None, tail_elements=""):
    head = (
        f"ply\nformat {fmt} 1.0\ncomment scanner export\nelement vertex {len(p)}\n"
        + "".join(f"property {q}\n" for q in props)
        + tail_elements
        + "end_header\n"
    ).encode()
    if fmt == "ascii":
        cols = [p] if extra_cols is None else [p, extra_cols]
        return (
            head + ("\n".join(" ".join(repr(float(v)) for v in r) for r in np.hstack(cols)) + "\n").encode()
        )
    order = "<" if fmt == "binary_little_endian" else ">"
    types = {"float": "f4", "double": "f8", "uchar": "u1", "int": "i4"}
    dt = np.dtype([(q.split()[1], order + types[q.split()[0]]) for q in props])
    rec = np.zeros(len(p), dt)
    for k, c in enumerate("xyz"):
        rec[c] = p[:, k]
    return head + rec.tobytes()


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize(
    "props",
    [
        ("float x", "float y", "float z"),
        ("double x", "double y", "double z"),
        ("double z", "double x", "double y", "uchar red", "uchar green", "uchar blue"),
    ],
)
def test_ply(tmp_path, pts, fmt, props):
    extra = None
    if fmt == "ascii" and len(props) > 3:
        # z x y r g b in the file
        body = np.column_stack([pts[:, 2], pts[:, 0], pts[:, 1], np.full((len(pts), 3), 9)])
        head = (
            f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\n"
            + "".join(f"property {q}\n" for q in props)
            + "end_header\n"
        )
        data = (head + "\n".join(" ".join(repr(float(v)) for v in r) for r in body) + "\n").encode()
    else:
        data = ply_bytes(pts, fmt, props=props, extra_cols=extra)
    check_read(write(tmp_path, "cloud.ply", data), pts)


def test_ply_ascii_mesh_with_faces(tmp_path, pts):
    """A mesh export: the face lines after the vertices are not read as points."""
    data = ply_bytes(pts, "ascii", tail_elements="element face 2\nproperty list uchar int vertex_indices\n")
    data += b"3 0 1 2\n4 1 2 3 4\n"
    check_read(write(tmp_path, "mesh.ply", data), pts)


def test_ply_detected_by_magic(tmp_path, pts):
    check_read(write(tmp_path, "scan.txt", ply_bytes(pts, "binary_little_endian")), pts)


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
@pytest.mark.parametrize("kind", ["points", "mesh"])
def test_ply_written_by_trimesh(tmp_path, pts, encoding, kind):
    """trimesh's own PLY export reads back as its vertices, in order: a point cloud with RGBA
    colours, and a mesh with vertex normals and a face element after the vertices."""
    import trimesh
    from scipy.spatial import Delaunay

    if kind == "points":
        geom = trimesh.PointCloud(pts, colors=np.tile([10, 200, 30, 255], (len(pts), 1)).astype(np.uint8))
    else:
        geom = trimesh.Trimesh(pts, Delaunay(pts[:, :2]).simplices, process=False)
    data = trimesh.exchange.ply.export_ply(geom, encoding=encoding, vertex_normal=kind == "mesh")
    assert (b"element face" in data) == (kind == "mesh")
    c = check_read(write(tmp_path, f"{kind}_{encoding}.ply", data), pts)
    as_written = pts.astype(np.float32)  # trimesh writes float32 vertices
    if encoding == "binary":
        np.testing.assert_array_equal(c.points, as_written)
        again = trimesh.load(io.BytesIO(data), file_type="ply", process=False)
        np.testing.assert_array_equal(c.points, np.asarray(again.vertices, dtype=float))
    else:  # decimal text with enough digits to give the float32 values back
        np.testing.assert_array_equal(c.points.astype(np.float32), as_written)


@pytest.mark.parametrize(
    "case",
    [
        "comment_before_format",
        "end_header_in_comment",
        "latin1_comment",
        "blank_lines",
        "cr_line_ends",
        "crlf_ascii",
        "obj_info",
        "wide_types",
    ],
)
def test_ply_headers_trimesh_alone_would_misread_are_read_right(tmp_path, pts, case):
    """Valid headers that trimesh's own parser misreads (the format taken from line 2, a comment
    holding the word end_header ending the header, Latin-1 text refused, a blank line) are read as
    the PLY format says; trimesh's wider type table (int64, float16) is used."""
    le = ply_bytes(pts, "binary_little_endian")
    head, body = le[: le.index(b"end_header\n")], le[le.index(b"end_header\n") + 11 :]
    if case == "comment_before_format":
        data = head.replace(b"ply\n", b"ply\ncomment written by a scanner\n", 1) + b"end_header\n" + body
    elif case == "end_header_in_comment":
        data = head + b"comment end_header follows\nend_header\n" + body
    elif case == "latin1_comment":
        data = head + "comment Meßmaschine, Höhe über Tisch\n".encode("latin-1") + b"end_header\n" + body
    elif case == "blank_lines":
        data = head.replace(b"\nelement", b"\n\n  \nelement") + b"end_header\n" + body
    elif case == "cr_line_ends":
        data = ply_bytes(pts, "ascii").replace(b"\n", b"\r")  # old Mac line ends (ASCII: no ambiguity)
    elif case == "crlf_ascii":
        data = ply_bytes(pts, "ascii").replace(b"\n", b"\r\n")
    elif case == "obj_info":
        data = head + b"obj_info scanner 7; probe 3.5 um\nend_header\n" + body
    else:
        rec = np.zeros(len(pts), [("id", "<i8"), ("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("q", "<f2")])
        rec["id"], rec["x"], rec["y"], rec["z"] = np.arange(len(pts)), *pts.T
        data = (
            f"ply\nformat binary_little_endian 1.0\nelement vertex {len(pts)}\nproperty int64 id\n"
            "property double x\nproperty double y\nproperty double z\nproperty float16 q\nend_header\n"
        ).encode() + rec.tobytes()
    c = check_read(write(tmp_path, "ok.ply", data), pts)
    if case == "wide_types":
        np.testing.assert_array_equal(c.points, pts)


def test_ply_binary_mesh_of_triangles_and_quads(tmp_path, pts):
    """Faces of mixed sizes after the vertices (which trimesh's own loader refuses) and trailing
    bytes are no fault: only the vertex element is read."""
    faces = b"".join(
        np.array([k], "u1").tobytes() + np.arange(k, dtype="<i4").tobytes() for k in (3, 4, 3, 4, 4)
    )
    data = ply_bytes(
        pts, "binary_little_endian", tail_elements="element face 5\nproperty list uchar int vertex_indices\n"
    )
    check_read(write(tmp_path, "mixed.ply", data + faces + b"\n"), pts)


# -- .npy -----------------------------------------------------------------------------------------
def npy_bytes(a, **kw) -> bytes:
    b = io.BytesIO()
    np.save(b, a, **kw)
    return b.getvalue()


@pytest.mark.parametrize("case", ["n3", "n6", "float32", "fortran", "int", "records"])
def test_npy(tmp_path, pts, case):
    if case == "n3":
        a = pts
    elif case == "n6":
        a = np.column_stack([pts, np.tile([255.0, 0.0, 128.0], (len(pts), 1))])
    elif case == "float32":
        a = pts.astype(np.float32)
    elif case == "fortran":
        a = np.asfortranarray(pts)
    elif case == "int":
        a = np.round(pts * 1000).astype(np.int64)
    else:
        a = np.zeros(len(pts), [("X", "f8"), ("Y", "f8"), ("Z", "f8"), ("intensity", "u2")])
        a["X"], a["Y"], a["Z"] = pts.T
    expected = np.round(pts * 1000) if case == "int" else pts
    check_read(write(tmp_path, "cloud.npy", npy_bytes(a)), expected)


def test_npy_detected_by_magic(tmp_path, pts):
    check_read(write(tmp_path, "cloud.dat", npy_bytes(pts)), pts)


@pytest.mark.parametrize("dtype", ["<f8", ">f8", "<f4", ">i4"])
@pytest.mark.parametrize("order", ["C", "F"])
def test_npy_round_trip_is_exact(tmp_path, pts, dtype, order):
    """np.save then read_cloud gives the saved values exactly, as C-ordered float64."""
    a = np.asarray(pts * (1000 if "i" in dtype else 1), dtype=dtype, order=order)
    path = tmp_path / "saved.npy"
    np.save(path, a)
    c = read_cloud(path)
    assert c.points.dtype == np.float64 and c.points.flags.c_contiguous
    np.testing.assert_array_equal(c.points, a.astype(float))


def test_from_array(pts):
    c = PointCloud.from_array(np.column_stack([pts, np.ones(len(pts))]), name="mem")
    np.testing.assert_array_equal(c.points, pts)
    assert c.path == "mem" and len(c.sha256) == 64
    with pytest.raises(InputError, match=r"^mem: expected an \(n, 3\) array"):
        PointCloud.from_array(pts[:, :2], name="mem")
    with pytest.raises(InputError, match=r"^mem: expected an \(n, 3\) array of x y z numbers"):
        PointCloud.from_array([["a", "b", "c"]] * 30, name="mem")
    with pytest.raises(InputError, match=r"^mem: expected an \(n, 3\) array of x y z numbers"):
        PointCloud.from_array(pts.astype(complex), name="mem")
    with pytest.raises(InputError, match=r"^mem: point 4: NaN"):
        PointCloud.from_array(np.where(np.arange(len(pts))[:, None] == 3, np.nan, pts), name="mem")


# -- refusals: the matrix -------------------------------------------------------------------------
# Each case: (file name, content builder, expected message after "<path>: ").
# Every text case puts 2 comment lines and a blank line (and sometimes a header) before the data,
# so the line numbers are checked against physical lines, not data rows.
PRE = "# CMM export, part 7\n\n# x y z in mm\n"  # 3 lines


def _rows(p, k_bad: int, bad_row: str, sep: str = " ") -> str:
    rows = fmt_rows(p, sep)
    rows[k_bad] = bad_row
    return "\n".join(rows) + "\n"


def _matrix(p):
    n = len(p)
    g = np.linspace(0.0, 20.0, 7)
    line_pts = np.column_stack([g * 2, g * 3 + 1, g]).repeat(5, axis=0) + np.arange(35)[:, None] * [
        0.1,
        0.15,
        0,
    ]
    return {
        "empty": ("empty.txt", "", r"holds no data lines \(empty or comments only\)"),
        "blank_lines_only": ("blank.txt", "\n\n   \n\t\n", r"holds no data lines"),
        "comments_only": ("comments.txt", "# a\n# b\n", r"holds no data lines \(empty or comments only\)"),
        "header_only": ("header.txt", PRE + "x y z\n", r"line 4: a header but no data lines after it"),
        "header_then_comments": (
            "header2.txt",
            "x y z\n# nothing measured\n\n",
            r"line 1: a header but no data",
        ),
        "word": ("word.txt", PRE + _rows(p, 9, "1.5 abc 2.0"), r"line 13: 'abc' is not a number"),
        "word_first_line": ("word1.txt", PRE + _rows(p, 0, "1.5 2.5 zz"), r"line 4: 'zz' is not a number"),
        "word_after_header": (
            "word2.txt",
            PRE + "x y z\n\n" + _rows(p, 3, "1 2 3e"),
            r"line 9: '3e' is not a number",
        ),
        "word_csv": ("word.csv", PRE + _rows(p, 20, "1,two,3", ","), r"line 24: 'two' is not a number"),
        "hex": ("hex.txt", PRE + _rows(p, 2, "0x10 1 2"), r"line 6: '0x10' is not a number"),
        "NA_token": ("na.txt", PRE + _rows(p, 5, "1 2 NA"), r"line 9: 'NA' is not a number"),
        "windows_nan": (
            "winnan.txt",
            PRE + _rows(p, 7, "1 2 -1.#IND"),
            r"line 11: '-1\.#IND' is not a number \(a Windows NaN or inf\)",
        ),
        "two_columns": (
            "two.txt",
            PRE + "\n".join(fmt_rows(p[:, :2])),
            r"line 4: 2 column\(s\); expected at least 3",
        ),
        "two_columns_header": (
            "two_h.txt",
            PRE + "x y\n# c\n" + "\n".join(fmt_rows(p[:, :2])),
            r"line 6: 2 column\(s\); expected at least 3",
        ),
        "ragged_short": (
            "ragged.txt",
            PRE + _rows(p, 11, "1.0 2.0"),
            r"line 15: 2 columns where the lines before have 3; every row needs the same columns",
        ),
        "ragged_long": (
            "ragged4.txt",
            PRE + _rows(p, 11, "1.0 2.0 3.0 4.0"),
            r"line 15: 4 columns where the lines",
        ),
        "ragged_csv": (
            "ragged.csv",
            PRE + _rows(p, 30, "1,2", ","),
            r"line 34: 2 columns where the lines before",
        ),
        "empty_field": ("hole.csv", PRE + _rows(p, 4, "1,,3", ","), r"line 8: an empty field"),
        "nan": ("nan.txt", PRE + _rows(p, 9, "1.0 2.0 nan"), r"line 13: NaN in the coordinates"),
        "nan_x": ("nanx.txt", PRE + _rows(p, 0, "NaN 2.0 3.0"), r"line 4: NaN in the coordinates"),
        "inf": ("inf.txt", PRE + _rows(p, 9, "1.0 2.0 inf"), r"line 13: inf in the coordinates"),
        "minus_inf": (
            "minf.txt",
            PRE + "x y z\n" + _rows(p, 20, "-inf 2.0 3.0"),
            r"line 25: inf in the coordinates",
        ),
        "overflow": ("overflow.txt", PRE + _rows(p, 6, "1.0 2.0 1e400"), r"line 10: inf in the coordinates"),
        "ten_points": (
            "ten.txt",
            PRE + "\n".join(fmt_rows(p[:10])),
            rf"only 10 points; a surface fit needs at least "
            rf"{MIN_POINTS}",
        ),
        "one_repeated_point": (
            "same.txt",
            PRE + "1.5 2.5 3.5\n" * 40,
            r"all 40 points share one \(x, y\); a surface needs an area",
        ),
        "collinear": ("line.txt", PRE + "\n".join(fmt_rows(line_pts)), r"the points lie on a line in xy"),
        "two_layers": (
            "layers.txt",
            PRE + "\n".join(fmt_rows(p)) + "\n\n# second pass\n" + "\n".join(fmt_rows(p[4:6] + [0, 0, 2.0])),
            rf"line 8 and line {3 + n + 3} have the same \(x, y\) = \(.*\) with z .* and .*: "
            r"not a height field over xy \(two layers\?\)",
        ),
        "absurd_magnitude": (
            "big.txt",
            PRE + _rows(p, 12, "1e9 2 3"),
            r"line 16: coordinate 1e\+09 mm is absurd \(over " + re.escape(f"{MAX_ABS_MM:.0e}") + " mm\\)",
        ),
        "absurdly_small": (
            "metres.txt",
            PRE + "\n".join(fmt_rows(p * 1e-6)),
            r"spans only .* mm in xy; .* metres",
        ),
        "binary_garbage": (
            "garbage.txt",
            bytes(np.random.default_rng(1).integers(0, 256, 4000, dtype=np.uint8)),
            r"looks binary \(NUL bytes\)",
        ),
        "binary_no_nul": (
            "garbage2.txt",
            bytes(np.random.default_rng(2).integers(128, 256, 4000, dtype=np.uint8)),
            r"is not text \(invalid UTF-8 at byte \d+\)",
        ),
    }


MATRIX_NAMES = sorted(_matrix(np.zeros((40, 3))))


@pytest.mark.parametrize("case", MATRIX_NAMES)
def test_refusal_matrix(tmp_path, pts, case):
    fname, content, expected = _matrix(pts)[case]
    path = write(tmp_path, fname, content)
    with pytest.raises(InputError) as ei:
        read_cloud(path)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: "), msg
    assert re.search(expected, msg[len(str(path)) + 2 :]), msg


def test_refusal_matrix_crlf_line_numbers(tmp_path, pts):
    """Windows line ends count one line each, not two."""
    text = (PRE + _rows(pts, 9, "1.5 abc 2.0")).replace("\n", "\r\n")
    with pytest.raises(InputError, match=r": line 13: 'abc' is not a number"):
        read_cloud(write(tmp_path, "crlf.txt", text))


def test_fast_path_line_numbers(tmp_path, pts):
    """Faults found after pandas parsed the file (inf, layers, magnitude) still name the physical line."""
    text = (
        PRE
        + "x y z\n\n"
        + "\n".join(
            r + ("\n\n# gap" if i == 10 else "")
            for i, r in enumerate(_rows(pts, 40, "5 6 1e12").splitlines())
        )
    )
    # data row k sits on line 6 + k for k <= 10, on line 6 + k + 2 after the gap
    with pytest.raises(InputError, match=r": line 48: coordinate 1e\+12 mm is absurd"):
        read_cloud(write(tmp_path, "late.txt", text))


def test_missing_file(tmp_path):
    path = tmp_path / "nope.txt"
    with pytest.raises(InputError, match=rf"^{re.escape(str(path))}: no such file"):
        read_cloud(path)


def test_directory(tmp_path):
    with pytest.raises(InputError, match=rf"^{re.escape(str(tmp_path))}: is a directory"):
        read_cloud(tmp_path)


@pytest.mark.parametrize("bad_name", ["x" * 5000 + ".txt", "a\x00b.txt"])
def test_unusable_file_name(bad_name):
    with pytest.raises(InputError, match=r"not a usable file name|no such file"):
        read_cloud(bad_name)


# -- refusals of PLY and .npy ----------------------------------------------------------------------
def _ply_cases(p):
    good_ascii = ply_bytes(p, "ascii")
    body = good_ascii[good_ascii.index(b"end_header\n") + 11 :]
    head = good_ascii[: good_ascii.index(b"end_header\n") + 11]
    le = ply_bytes(p, "binary_little_endian")
    return {
        "no_magic": (b"hello\nend_header\n", r"line 1: not a PLY file"),
        "no_end_header": (
            b"ply\nformat ascii 1.0\nelement vertex 3\n",
            r"line 1: not a PLY file .*no end_header",
        ),
        "bad_format": (
            b"ply\nformat utf8 1.0\nelement vertex 3\nend_header\n",
            r"line 2: 'format utf8 1\.0' is not the format line .*\(expected 'format F 1\.0' with F one of",
        ),
        "no_format": (
            b"ply\nelement vertex 3\nproperty float x\nend_header\n",
            r"line 2: 'element vertex 3' is not the format line that must follow 'ply'",
        ),
        "nothing_after_magic": (b"ply\nend_header\n", r"line 2: 'end_header' is not the format line"),
        "bad_element": (
            b"ply\nformat ascii 1.0\nelement vertex many\nend_header\n",
            r"line 3: 'element vertex many' is a malformed element line \(expected 'element NAME COUNT'\)",
        ),
        "bad_property": (
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float\nend_header\n",
            r"line 4: 'property float' is a malformed property line \(expected 'property TYPE NAME'",
        ),
        "bad_type": (
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty quad x\nend_header\n",
            r"line 4: 'property quad x' is a PLY header line trimesh cannot read \(unknown type 'quad'\)",
        ),
        "property_first": (
            b"ply\nformat ascii 1.0\nproperty float x\nend_header\n",
            r"line 3: 'property float x' is a PLY header line trimesh cannot read \(Property defined before",
        ),
        "unknown_keyword": (
            b"ply\nformat ascii 1.0\nvertices 3\nend_header\n",
            r"line 3: 'vertices 3' is not a PLY header line",
        ),
        "faces_first": (
            b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int i\nend_header\n3 0 1 2\n",
            r"no leading 'vertex' element",
        ),
        "no_z": (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
            r"needs distinct scalar x, y, z properties \(has \['x', 'y'\]\)",
        ),
        "list_in_vertex": (
            b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n"
            b"property float y\nproperty float z\nproperty list uchar int n\nend_header\n",
            r"needs distinct scalar x, y, z",
        ),
        "typo_keyword": (  # trimesh skips the line: z would be missing, or the columns shifted
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            b"propery float z\nend_header\n" + bytes(36),
            r"line 6: 'propery float z' is not a PLY header line",
        ),
        "short_property": (  # trimesh skips 'property float': the binary rows would be misaligned
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float\nproperty float x\n"
            b"property float y\nproperty float z\nend_header\n" + bytes(48),
            r"line 4: 'property float' is a malformed property line",
        ),
        "repeated_property": (  # trimesh folds the two x into one: 12-byte rows read from 16-byte ones
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float x\n"
            b"property float y\nproperty float z\nend_header\n" + bytes(48),
            r"line 5: 'property float x' declares property 'x' a second time",
        ),
        "repeated_element": (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
            b"element vertex 1\nproperty float w\nend_header\n1 2 3\n4\n",
            r"line 7: 'element vertex 1' declares element 'vertex' a second time",
        ),
        "negative_count": (
            b"ply\nformat ascii 1.0\nelement vertex -2\nproperty float x\nend_header\n",
            r"line 3: 'element vertex -2' is a malformed element line",
        ),
        "second_format": (
            b"ply\nformat ascii 1.0\nelement vertex 1\nformat binary_big_endian 1.0\nend_header\n",
            r"line 4: 'format binary_big_endian 1\.0' is not a PLY header line",
        ),
        "element_named_end_header": (
            b"ply\nformat ascii 1.0\nelement end_header 3\nproperty float x\nend_header\n",
            r"line 3: 'element end_header 3' ends the PLY header early",
        ),
        "ply_and_more": (
            b"ply x\nformat ascii 1.0\nend_header\n",
            r"line 1: 'ply x' where a PLY file starts",
        ),
        "ascii_word": (
            head + body.replace(b"\n", b"\nfoo 1 2\n", 1),
            r"line 10: 'foo' is not a number",
        ),  # end_header on line 8, the bad row on 10
        "ascii_short_row": (
            head + body.replace(b"\n", b"\n1 2\n", 1),
            r"line 10: 2 columns where the lines before",
        ),
        "ascii_too_few_values": (
            ply_bytes(p, "ascii", props=("float x", "float y", "float z", "uchar r"))[:-1],
            r"line 10: 3 column\(s\); expected 4, one per vertex property",
        ),
        "ascii_truncated": (
            head + b"\n".join(body.split(b"\n")[:20]) + b"\n",
            rf"PLY promises {len(p)} vertices, holds 20: truncated; export the file again",
        ),
        "ascii_nan": (head + body.replace(b"\n", b"\n1 2 nan\n", 1), r"line 10: NaN in the coordinates"),
        "binary_truncated": (
            le[:-7],
            rf"PLY promises {len(p)} vertices \({12 * len(p)} bytes\) but holds "
            rf"{12 * len(p) - 7} bytes after the header: truncated",
        ),
        "binary_nan": (
            le[: le.index(b"end_header\n") + 11] + np.full((len(p), 3), np.nan, "<f4").tobytes(),
            r"point 1: NaN in the coordinates",
        ),
    }


@pytest.mark.parametrize("case", sorted(_ply_cases(np.zeros((30, 3)))))
def test_ply_refusals(tmp_path, pts, case):
    data, expected = _ply_cases(pts)[case]
    path = write(tmp_path, "bad.ply", data)
    with pytest.raises(InputError) as ei:
        read_cloud(path)
    msg = str(ei.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    assert re.search(expected, msg), msg


def _npy_cases(p):
    z = io.BytesIO()
    np.savez(z, a=p)
    return {
        "two_columns": (npy_bytes(p[:, :2]), r"\.npy holds shape \(\d+, 2\) of float64; expected \(n, 3\)"),
        "one_d": (npy_bytes(p[:, 0]), r"holds shape \(\d+,\) of float64"),
        "scalar": (npy_bytes(np.float64(1.0)), r"holds shape \(\) of float64"),
        "transposed": (npy_bytes(p.T), r"holds shape \(3, \d+\): transposed\?"),
        "complex": (npy_bytes(p.astype(complex)), r"of complex128; expected \(n, 3\) real numbers"),
        "strings": (npy_bytes(p.astype(str)), r"of <U\d+; expected \(n, 3\) real numbers"),
        "objects": (npy_bytes(np.array([1, "a"], dtype=object), allow_pickle=True), r"holds Python objects"),
        "records_without_xyz": (
            npy_bytes(np.zeros(30, [("a", "f8"), ("b", "f8")])),
            r"record array with fields",
        ),
        "truncated": (
            npy_bytes(p)[:-9],
            rf"\.npy is truncated: .*expected {24 * len(p)} bytes got {24 * len(p) - 9}\); save it with",
        ),
        "header_cut": (npy_bytes(p)[:30], r"\.npy is truncated|not a valid \.npy array"),
        "huge_shape": (
            b"\x93NUMPY\x01\x00v\x00"
            + b"{'descr': '<f8', 'fortran_order': False, 'shape': (100000000000, 3), }".ljust(117)
            + b"\n",
            r"\.npy is truncated: its header promises more data than the file holds",
        ),
        "object_records": (
            npy_bytes(
                np.array([("a", 1.0, 2.0)] * 30, [("x", "O"), ("y", "f8"), ("z", "f8")]), allow_pickle=True
            ),
            r"holds Python objects, which are not read \(unsafe\)",
        ),
        "string_fields": (
            npy_bytes(np.zeros(30, [("x", "U2"), ("y", "f8"), ("z", "f8")])),
            r"\.npy fields x, y, z are <U2, float64, float64, not real numbers",
        ),
        "version_9": (b"\x93NUMPY\x09\x00" + npy_bytes(p)[8:], r"not a valid \.npy array \(.*version"),
        "npz": (z.getvalue(), r"not a \.npy file \(no NUMPY magic"),
        "text": (b"1 2 3\n", r"not a \.npy file"),
        "bad_header": (b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f8',  }\n", r"not a valid \.npy array"),
        "nan": (
            npy_bytes(np.where(np.arange(len(p))[:, None] == 7, np.nan, p)),
            r"point 8: NaN in the coordinates",
        ),
        "too_few": (npy_bytes(p[:10]), r"only 10 points"),
    }


@pytest.mark.parametrize("case", sorted(_npy_cases(np.zeros((30, 3)))))
def test_npy_refusals(tmp_path, pts, case):
    data, expected = _npy_cases(pts)[case]
    path = write(tmp_path, "bad.npy", data)
    with pytest.raises(InputError) as ei:
        read_cloud(path)
    msg = str(ei.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    assert re.search(expected, msg), msg


# -- validate_points directly ---------------------------------------------------------------------
def test_validate_points_line_lookup(pts):
    lines = np.arange(len(pts)) * 2 + 10
    bad = pts.copy()
    bad[3, 1] = np.inf
    with pytest.raises(InputError, match=r"^f: line 16: inf"):
        validate_points(bad, "f", lines=lines)
    validate_points(pts, "f", lines=lines)  # a good cloud passes


def test_layers_tolerance(pts):
    """z repeated at the same (x, y) within 1e-6 of the z range is a duplicate, beyond it a layer."""
    span = max(float(np.ptp(pts[:, 2])), 1.0)
    near = np.vstack([pts, pts[:1] + [0, 0, 0.1e-6 * span]])
    validate_points(near, "f")
    far = np.vstack([pts, pts[:1] + [0, 0, 10e-6 * span]])
    with pytest.raises(InputError, match=rf"point 1 and point {len(pts) + 1} have the same"):
        validate_points(far, "f")


@pytest.mark.parametrize("fmt", ["npy", "ply"])
def test_float32_signalling_nan_is_refused_without_a_warning(tmp_path, pts, fmt):
    """float32 signalling NaNs (a misfire's bit pattern) warn when cast to float64; the reader
    must stay silent (the CLI's stderr is one line) and name the point."""
    a = pts.astype("<f4")
    a.view("<u4")[4, 2] = 0x7FA00000  # a signalling NaN
    if fmt == "npy":
        path = write(tmp_path, "snan.npy", npy_bytes(a))
    else:
        head = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(a)}\n"
        head += "property float x\nproperty float y\nproperty float z\nend_header\n"
        path = write(tmp_path, "snan.ply", head.encode() + a.tobytes())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError, match=r": point 5: NaN in the coordinates"):
            read_cloud(path)


def test_ply_header_with_a_non_ascii_space_is_one_clear_error(tmp_path):
    """Found by the fuzz test: a Latin-1 no-break space in a property line once raised IndexError
    (the header's byte and character offsets were mixed up)."""
    p = tmp_path / "nbsp.ply"
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float\xa0w\nend_header\n")
    with pytest.raises(InputError, match=str(p)):
        read_cloud(p)
