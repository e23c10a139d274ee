"""Reading clouds: ``read_cloud`` on 1e6 points as .npy, binary PLY, ASCII PLY and x y z text.

    .venv/bin/python benchmarks/bench_reader.py [--n 1e6] [--repeat 3] [--trimesh]

Writes one cloud (the ``paper`` workpiece at the pitch that gives about n points) in each format to a
temporary folder, reads each once to warm up (imports: pandas, trimesh), then prints the best of
``--repeat`` reads: the whole ``read_cloud`` (bytes, sha256, parse, validation), the parse alone
(``_read_npy`` / ``_read_ply`` / ``_read_text`` on the bytes) and, as a yardstick that does not depend on
our code, the bare library call on the same file (``np.load``; ``np.frombuffer`` of the PLY body;
pandas ``read_csv``), with the ratio of the parse to it. ``--trimesh`` also times trimesh's own
loader (``trimesh.load(file_type="ply", process=False)``, one read) on the PLY files: the reason ASCII
bodies stay on pandas. Figures are printed, never asserted; run it twice and say how loaded the
machine was (the load average is printed).
"""

from __future__ import annotations

import argparse
import io
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from freeseg_cad import cloud as cloud_module
from freeseg_cad.cloud import read_cloud
from freeseg_cad.workpieces import sample_points, workpiece


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def ply_header(fmt: str, n: int, props: list[tuple[str, str]]) -> bytes:
    lines = ["ply", f"format {fmt} 1.0", f"element vertex {n}"] + [f"property {t} {k}" for k, t in props]
    return ("\n".join(lines) + "\nend_header\n").encode()


def write_files(folder: Path, pts: np.ndarray) -> dict[str, Path]:
    """The cloud as .npy, binary PLY (trimesh's export: float32 + RGBA), binary PLY of doubles,
    ASCII PLY and text."""
    import trimesh

    n = len(pts)
    files = {"npy": folder / "cloud.npy"}
    np.save(files["npy"], pts)
    colours = np.tile([200, 120, 40, 255], (n, 1)).astype(np.uint8)
    files["ply_bin_trimesh"] = folder / "trimesh.ply"
    files["ply_bin_trimesh"].write_bytes(trimesh.exchange.ply.export_ply(trimesh.PointCloud(pts, colours)))
    files["ply_bin_double"] = folder / "double.ply"
    files["ply_bin_double"].write_bytes(
        ply_header("binary_little_endian", n, [("x", "double"), ("y", "double"), ("z", "double")])
        + np.ascontiguousarray(pts, "<f8").tobytes()
    )
    text = io.StringIO()
    np.savetxt(text, pts, fmt="%.6f")
    body = text.getvalue().encode()
    files["ply_ascii"] = folder / "ascii.ply"
    files["ply_ascii"].write_bytes(
        ply_header("ascii", n, [("x", "float"), ("y", "float"), ("z", "float")]) + body
    )
    files["text"] = folder / "cloud.xyz"
    files["text"].write_bytes(body)
    return files


def yardstick(kind: str, path: Path):
    """The bare library call that reads the same numbers, without our checks."""
    data = path.read_bytes()
    if kind == "npy":
        return lambda: np.load(io.BytesIO(data), allow_pickle=False)
    if kind.startswith("ply_bin"):  # the vertex block as records, x y z copied out as float64
        at = data.index(b"end_header\n") + 11
        t = "<f4" if kind == "ply_bin_trimesh" else "<f8"
        fields = [("x", t), ("y", t), ("z", t)] + ([("rgba", "<u4")] if t == "<f4" else [])
        return lambda: np.column_stack(
            [np.frombuffer(data, np.dtype(fields), offset=at)[c] for c in "xyz"]
        ).astype(float)
    import pandas as pd

    at = data.index(b"end_header\n") + 11 if kind == "ply_ascii" else 0
    return lambda: pd.read_csv(io.BytesIO(data[at:]), sep=r"\s+", header=None, dtype=np.float64, engine="c")


def parse_only(kind: str, path: Path):
    data, name = path.read_bytes(), str(path)
    if kind == "npy":
        return lambda: cloud_module._read_npy(data, name)
    if kind.startswith("ply"):
        return lambda: cloud_module._read_ply(data, name)
    return lambda: cloud_module._read_text(data, name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6, help="about this many points")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--trimesh", action="store_true", help="also time trimesh.load on the PLY files")
    args = ap.parse_args()
    pitch = 100.0 / (np.sqrt(args.n) - 1)
    pts = sample_points(workpiece("paper", 100.0), pitch_mm=pitch, noise_mm=0.0035, seed=1)
    print(
        f"{len(pts)} points; load average {os.getloadavg()[0]:.2f}; freeseg_cad from {cloud_module.__file__}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        files = write_files(Path(tmp), pts)
        cols = ("MB", "read_cloud s", "parse s", "library s", "parse/lib")
        print(f"{'file':16s} " + " ".join(f"{c:>12s}" for c in cols))
        for kind, path in files.items():
            read_cloud(path)  # warm-up: imports, page cache
            total = best(lambda path=path: read_cloud(path), args.repeat)
            parse = best(parse_only(kind, path), args.repeat)
            lib = best(yardstick(kind, path), args.repeat)
            mb = path.stat().st_size / 1e6
            print(f"{kind:16s} {mb:12.1f} {total:12.3f} {parse:12.3f} {lib:12.3f} {parse / lib:12.1f}")
        if args.trimesh:
            import trimesh

            for kind, path in files.items():
                if kind.startswith("ply"):
                    data = path.read_bytes()
                    t = best(
                        lambda data=data: trimesh.load(io.BytesIO(data), file_type="ply", process=False), 1
                    )
                    print(f"trimesh.load {kind}: {t:.3f} s")


if __name__ == "__main__":
    main()
