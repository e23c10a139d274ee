"""The ``freeseg`` command line: ``workpiece``, ``segment``, ``report``, ``check`` and ``verify``.

What ``segment`` writes, and the exit codes, are specified in docs/format.md. Exit codes:

- 0: done (for ``check`` and ``verify``: the OUTDIR passes);
- 1: an internal failure, a worker process that died without a result included (one line on stderr
  beginning ``freeseg: internal error:``; the traceback only with ``--verbose``), a closed output
  pipe, or an OUTDIR that ``check`` or ``verify`` finds failing;
- 2: bad input or usage: a bad option, or an input, setting or OUTDIR that cannot be used, a fit
  that cannot be trusted, faces that cannot be built (one line on stderr beginning ``freeseg: error:``);
- 130: interrupted by Ctrl-C or SIGTERM (``freeseg: interrupted; nothing was written``).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse would print the usage first)
        sys.stderr.write(f"freeseg: error: {message} (see {self.prog} --help)\n")
        raise SystemExit(2)


def _number(name, *, strict: bool):
    """argparse type: a finite number > 0 (``strict``) or >= 0."""

    def conv(s):
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} {s!r} is not a number") from None
        if not (v == v and v != float("inf") and (v > 0 if strict else v >= 0)):
            raise argparse.ArgumentTypeError(
                f"{name} {s!r} must be a {'positive number' if strict else 'number >= 0'}"
            )
        return v

    return conv


def _positive(name):
    return _number(name, strict=True)


def _nonneg(name):
    return _number(name, strict=False)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="freeseg", description="Segment a measured free-form surface into machining regions.")
    p.add_argument("--version", action="version", version="freeseg_cad " + _version())
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    sub.required = True
    _add_workpiece(sub)
    _add_segment(sub)
    _add_outdir_commands(sub)
    return p


def _add_workpiece(sub) -> None:
    w = sub.add_parser("workpiece", help="write a parametric test surface as a CMM-style cloud")
    w.add_argument("name", help="peaks, saddle, bumps or paper")
    w.add_argument("-o", "--output", required=True, metavar="CLOUD.txt", help="cloud file to write (x y z)")
    w.add_argument("--size-mm", type=_positive("--size-mm"), default=100.0, help="edge length (default 100)")
    w.add_argument(
        "--pitch-mm",
        type=_positive("--pitch-mm"),
        default=None,
        help="grid pitch (default 1 mm), ring or line spacing (default 0.5 mm)",
    )
    w.add_argument(
        "--noise-mm", type=_nonneg("--noise-mm"), default=0.0035, help="z noise sigma (default 0.0035)"
    )
    w.add_argument("--seed", type=int, default=0)
    w.add_argument("--scattered", action="store_true", help="random (x, y): the same as --pattern scattered")
    w.add_argument(
        "--pattern",
        choices=("grid", "rings", "lines", "scattered"),
        default=None,
        help="grid (default), rings (CMM circles), lines (laser line scanner) or scattered",
    )
    w.add_argument(
        "--outline",
        choices=("square", "disc", "L", "holes"),
        default="square",
        help="square (default), disc (round part), L (L-shaped plate), holes (plate with holes)",
    )
    w.add_argument(
        "--along-mm",
        type=_positive("--along-mm"),
        default=None,
        help="spacing along a ring (default: the ring spacing) or a line (a tenth of the spacing)",
    )
    w.add_argument(
        "--jitter-mm",
        type=_nonneg("--jitter-mm"),
        default=None,
        help="xy jitter sigma (default: a tenth of the line spacing for lines, else 0)",
    )
    w.add_argument(
        "--points", type=int, default=None, help="points of a scattered cloud (default: as the grid)"
    )
    w.add_argument(
        "--step", metavar="SOLID.step", help="also write the solid workpiece (block, free-form top)"
    )
    w.add_argument("--truth", metavar="TRUTH.npz", help="also write exact x, y, K, H, k1, k2, cls per point")
    w.add_argument("--verbose", action="store_true")


def _add_segment(sub) -> None:
    s = sub.add_parser("segment", help="segment a cloud into machining regions and write OUTDIR")
    s.add_argument("cloud", help="x y z text (.txt/.xyz/.csv), .ply or .npy")
    s.add_argument("-o", "--output", required=True, metavar="OUTDIR")
    s.add_argument("--clusters", default="auto", help="fuzzy c-means clusters per kind: auto or N")
    s.add_argument(
        "--boundary",
        choices=("refined", "paper"),
        default="refined",
        help="refined (default): Voronoi regions that follow the kind boundaries; paper: plain Voronoi",
    )
    s.add_argument("--scallop-mm", type=_positive("--scallop-mm"), default=0.05)
    s.add_argument(
        "--tools", metavar="TOOLS.toml", default=None, help="tool library (or preset: default, paper)"
    )
    s.add_argument("--machine", metavar="MACHINE.toml", default=None, help="machine profile (or preset)")
    s.add_argument(
        "--outline",
        choices=("data", "box"),
        default="data",
        help="data (default): the regions tile the measured part's outline, found from the samples "
        "(round parts, holes); box: the samples' bounding rectangle",
    )
    s.add_argument("--no-toolpaths", action="store_true", help="skip tool paths and the comparison")
    s.add_argument(
        "--no-verify",
        action="store_true",
        help="skip the simulation of the written G-code (freeseg verify OUTDIR does it later)",
    )
    s.add_argument("--solid", action="store_true", help="put the workpiece block into assembly.step")
    s.add_argument(
        "--work-zero",
        choices=("cloud", "top-centre", "corner"),
        default="cloud",
        help="program zero of the G-code, region STEP and DXF: the cloud's origin (default), the "
        "part's highest point above its xy centre, or its (x min, y min) corner at that height",
    )
    s.add_argument(
        "--work-offset",
        choices=tuple(f"G{n}" for n in range(54, 60)),
        default="G54",
        help="the work offset the programs select (default G54)",
    )
    s.add_argument(
        "--smoothing",
        type=_nonneg("--smoothing"),
        default=None,
        help="fixed relative smoothing of the fit (default: chosen by GCV)",
    )
    s.add_argument("--seed", type=int, default=0)
    s.add_argument(
        "--workers",
        default="auto",
        metavar="N|auto|dask://HOST:PORT",
        help="where independent jobs run: 1 = this process only, N worker processes (default: one "
        "per CPU), or a Dask scheduler",
    )
    s.add_argument("--force", action="store_true", help="replace a non-empty OUTDIR (after success)")
    s.add_argument("--no-report", action="store_true", help="skip report.html and plots/")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")
    s.add_argument("--verbose", action="store_true", help="tracebacks of internal failures")


def _add_outdir_commands(sub) -> None:
    """``report``, ``check`` and ``verify``: commands on a written OUTDIR."""
    r = sub.add_parser("report", help="rebuild report.html and plots/ of an OUTDIR")
    r.add_argument("outdir")
    r.add_argument("--verbose", action="store_true")

    c = sub.add_parser("check", help="check an OUTDIR against its format (tiling, areas, STEP, attributes)")
    c.add_argument("outdir")
    c.add_argument(
        "--truth",
        metavar="TRUTH.npz",
        help="also compare the kinds with exact ones (freeseg workpiece --truth)",
    )
    c.add_argument("--no-geometry", action="store_true", help="skip reading the STEP files back")
    c.add_argument("--verbose", action="store_true")

    v = sub.add_parser("verify", help="simulate OUTDIR's G-code on its fitted surface: exit 0 pass, 1 fail")
    v.add_argument("outdir")
    v.add_argument(
        "--cell-mm",
        type=_positive("--cell-mm"),
        default=None,
        help="z-map node spacing (default: from the scallop and the smallest ball)",
    )
    v.add_argument("--png", metavar="MAP.png", default=None, help="also write the residual-material map")
    v.add_argument("--json", action="store_true", help="print the manifest's verification object instead")
    v.add_argument(
        "--workers",
        default="auto",
        metavar="N|auto|dask://HOST:PORT",
        help="where the programs are simulated (as for segment)",
    )
    v.add_argument("--verbose", action="store_true")


def _version() -> str:
    from . import __version__

    return __version__


def _cmd_workpiece(a) -> int:
    import numpy as np

    from .errors import InputError
    from .workpieces import sample_points, workpiece

    wp = workpiece(a.name, a.size_mm)
    if a.points is not None and a.points < 1:
        raise InputError(f"--points {a.points}: give a positive number of points")
    pts = sample_points(
        wp,
        pattern=a.pattern,
        outline=a.outline,
        pitch_mm=a.pitch_mm,
        along_mm=a.along_mm,
        noise_mm=a.noise_mm,
        jitter_mm=a.jitter_mm,
        seed=a.seed,
        scattered=a.scattered,
        n_points=a.points,
    )
    out = Path(a.output)
    if out.is_dir():
        raise InputError(f"{out}: is a folder; give a file name for the cloud")
    _write_cloud(out, pts, _workpiece_header(a))
    if a.truth:
        from .curvature import classify

        c = wp.curvature(pts[:, 0], pts[:, 1])
        cls = classify(c, planar_k=0.0)  # the exact kinds: signs only, no planar tolerance
        tmp = Path(a.truth).with_name(Path(a.truth).name + ".tmp.npz")
        np.savez_compressed(tmp, x=pts[:, 0], y=pts[:, 1], K=c.K, H=c.H, k1=c.k1, k2=c.k2, cls=cls)
        os.replace(tmp, a.truth)
    if a.step:
        _write_workpiece_step(wp, a.pitch_mm if a.pattern in (None, "grid") else None, Path(a.step))
    print(
        f"freeseg: wrote {len(pts)} points to {out}" + (f" and the solid to {a.step}" if a.step else ""),
        file=sys.stderr,
    )
    return 0


def _workpiece_header(a) -> str:
    """The cloud's comment line (unchanged for grids on the square, as before patterns existed)."""
    pattern = "scattered" if a.scattered else (a.pattern or "grid")
    extra = ", scattered" if pattern == "scattered" else ""
    if pattern in ("rings", "lines"):
        extra = f", {pattern}" + (f" {a.along_mm:g} mm along" if a.along_mm else "")
    if a.outline != "square":
        extra += f", outline {a.outline}"
    pitch = a.pitch_mm or {"rings": 0.5, "lines": 0.5}.get(pattern, 1.0) * min(1.0, a.size_mm / 100)
    return (
        f"# freeseg workpiece {a.name}: size {a.size_mm:g} mm, pitch {pitch:g} mm, "
        f"noise {a.noise_mm:g} mm, seed {a.seed}{extra}\n"
    )


def _write_cloud(path: Path, pts, header: str) -> None:
    """x y z text, atomically (pyarrow's CSV writer)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(header.encode())
            t = pa.table({"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]})
            f.write(b"x y z\n")
            pacsv.write_csv(
                t, f, pacsv.WriteOptions(delimiter=" ", quoting_style="none", include_header=False)
            )
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_workpiece_step(wp, pitch_mm, path: Path) -> None:
    """The solid workpiece: a block whose top is the noise-free surface (fitted at the pitch)."""
    from .fit import FitOptions, fit_surface
    from .occ.solid import block_solid
    from .occ.surface import to_face
    from .workpieces import sample_points

    exact = sample_points(wp, pitch_mm=pitch_mm, noise_mm=0.0)
    fit = fit_surface(exact, FitOptions(smoothing=1e-6))
    solid = block_solid(fit.surface, [to_face(fit.surface)])
    tmp = path.with_name(f".{path.name}.tmp.step")
    try:
        solid.exportStep(str(tmp))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _cmd_segment(a) -> int:
    from .executor import open_executor, parse_workers
    from .export import check_outdir_target
    from .pipeline import segment
    from .progress import Progress

    check_outdir_target(a.output, force=a.force)  # fail before the work, not after it
    workers = parse_workers(a.workers)
    prog = Progress(total=9, enabled=not a.quiet)
    try:
        with open_executor(workers) as ex:
            res = segment(
                a.cloud,
                clusters=a.clusters,
                boundary=a.boundary,
                scallop_mm=a.scallop_mm,
                tools=a.tools,
                machine=a.machine,
                toolpaths=not a.no_toolpaths,
                smoothing=a.smoothing,
                seed=a.seed,
                progress=prog,
                executor=ex,
                solid=a.solid,
                outline=a.outline,
                work_zero=a.work_zero,
                work_offset=a.work_offset,
            )
            res.export(
                a.output,
                force=a.force,
                solid=a.solid,
                report=not a.no_report,
                progress=prog,
                executor=ex,
                verify=not a.no_verify,
            )
    finally:
        prog.close()
    from .manifest import read_manifest

    man = read_manifest(a.output)  # what was written: the stages' warnings and the simulation's
    for notice in man.warnings:
        print(notice.line(), file=sys.stderr)
    if man.verification and not a.quiet:
        v = man.verification
        print(
            f"freeseg: simulation of the written G-code: {'PASS' if v.get('passed') else 'FAIL'} "
            "(freeseg verify OUTDIR for the figures)",
            file=sys.stderr,
        )
    if not a.quiet:
        c = res.cam.comparison if res.cam is not None else None
        seg = res.segmentation  # (res.regions would build the trimmed faces just to count them)
        msg = f"freeseg: {0 if seg is None else len(seg.regions)} regions written to {a.output}"
        if c:
            msg += f"; segmented finishing {c['time_reduction']:.1%} faster than whole-surface"
        print(msg, file=sys.stderr)
    return 0


def _cmd_report(a) -> int:
    from .report import rebuild_report

    rebuild_report(Path(a.outdir))
    print(f"freeseg: rebuilt {Path(a.outdir) / 'report.html'}", file=sys.stderr)
    return 0


def _cmd_check(a) -> int:
    from .check import check_outdir
    from .errors import InputError

    if a.truth and not Path(a.truth).is_file():
        raise InputError(f"{a.truth}: no such truth file; write one with freeseg workpiece ... --truth")
    rep = check_outdir(a.outdir, truth=a.truth, geometry=not a.no_geometry)
    for line in rep.lines():
        print(line)
    if rep.figures:
        print("figures: " + ", ".join(f"{k} {v:.6g}" for k, v in rep.figures.items()))
    verdict = "passes" if rep.ok else "FAILS"
    print(f"freeseg check: {a.outdir} {verdict}")
    return 0 if rep.ok else 1


def _cmd_verify(a) -> int:
    import json

    from .executor import open_executor, parse_workers
    from .verify import render_residual, verify_outdir
    from .verify.outdir import report_lines

    with open_executor(parse_workers(a.workers)) as ex:
        ver = verify_outdir(a.outdir, cell_mm=a.cell_mm, executor=ex)
    if a.png:
        render_residual(ver, a.png)
    if a.json:
        print(json.dumps(ver.to_json(), indent=2, allow_nan=False))
    else:
        print("\n".join(report_lines(ver)))
    for n in ver.notices:
        print(n.line(), file=sys.stderr)
    return 0 if ver.passed else 1


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``freeseg`` console script."""
    from .errors import FreesegError
    from .executor import WorkerCrashed

    parser = build_parser()
    a = parser.parse_args(argv)
    verbose = getattr(a, "verbose", False)
    try:
        fn = {
            "workpiece": _cmd_workpiece,
            "segment": _cmd_segment,
            "report": _cmd_report,
            "check": _cmd_check,
            "verify": _cmd_verify,
        }[a.command]
        from .interrupts import raise_if_interrupted, sigterm_as_interrupt

        with sigterm_as_interrupt():  # for the whole command, like Ctrl-C: one line, exit 130
            code = fn(a)
            raise_if_interrupted()  # one whose exception Python dropped (freeseg_cad.interrupts)
            return code
    except FreesegError as exc:
        msg = str(exc).replace("\n", " ")
        sys.stderr.write(f"freeseg: error: {msg}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("freeseg: interrupted; nothing was written\n")
        return 130
    except BrokenPipeError:
        return 1
    except WorkerCrashed as exc:
        if verbose:
            import traceback

            traceback.print_exc()
        sys.stderr.write(
            f"freeseg: internal error: {exc}; this is a fault of freeseg_cad or a library it uses, "
            "not of the input (rerun with --workers 1 --verbose for details)\n"
        )
        return 1
    except Exception as exc:  # an internal failure: say so, trace only on request
        if verbose:
            import traceback

            traceback.print_exc()
        sys.stderr.write(
            f"freeseg: internal error: {type(exc).__name__}: {exc} (rerun with --verbose for details)\n"
        )
        return 1


def run() -> None:
    """The ``freeseg`` console script: :func:`main`, then exit without the interpreter's teardown.

    When :func:`main` returns, every file is written, closed and moved into place and every worker
    joined; the interpreter's teardown after a large run (freeing the result's objects one by one,
    finalising modules) takes 0.7-0.9 s and changes nothing on disk, so it is skipped. The standard
    streams are flushed first. (``main`` itself returns normally, for callers in the same process.)
    """
    code = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except BrokenPipeError:
        code = code or 1
    os._exit(code)


if __name__ == "__main__":
    run()
