"""The executor layer: inline, a process pool and Dask give the same OUTDIR; a dead worker is an
internal failure (exit 1, naming the job); workers die with their owner."""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from freeseg_cad.errors import InputError
from freeseg_cad.executor import InlineExecutor, WorkerCrashed, gather, open_executor, parse_workers
from freeseg_cad.workpieces import sample_points, workpiece

REPO = Path(__file__).resolve().parents[1]
HELPERS = Path(__file__).resolve().parent / "helpers"


def test_inline_executor_runs_at_submit_and_hands_over_exceptions():
    ex = InlineExecutor()
    seen = []
    fut = ex.submit(seen.append, 1)
    assert fut.done() and seen == [1]
    bad = ex.submit(int, "x")
    assert isinstance(bad.exception(), ValueError)
    with pytest.raises(ValueError):
        gather([bad], "a parse")


def test_parse_workers(monkeypatch):
    monkeypatch.delenv("FREESEG_WORKERS", raising=False)
    assert parse_workers(1) == 1 and parse_workers("3") == 3
    assert parse_workers("auto") == max(1, os.cpu_count() or 1)
    assert parse_workers("dask://127.0.0.1:8786") == "dask://127.0.0.1:8786"
    monkeypatch.setenv("FREESEG_WORKERS", "1")
    assert parse_workers("auto") == 1
    for bad in ("0", "-2", "many", "dask://", "1.5"):
        with pytest.raises(InputError, match="--workers"):
            parse_workers(bad)


def test_a_dead_worker_is_a_crash_naming_the_job():
    with open_executor(2) as ex:
        assert isinstance(ex, cf.ProcessPoolExecutor)
        fut = ex.submit(os.abort)
        with pytest.raises(WorkerCrashed, match="the test job"):
            gather([fut], "the test job")


def _blas_threads() -> int:
    from threadpoolctl import threadpool_info

    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


def test_detached_submits_hand_over_results_and_errors():
    """On a pool, submit_detached returns at once and its future follows the job's (result, error,
    a dead worker); inline it runs the job at once. The owner keeps one BLAS thread while the pool
    is open."""
    from freeseg_cad.executor import submit_detached

    assert submit_detached(InlineExecutor(), int, "7").result() == 7
    with open_executor(2) as ex:
        assert _blas_threads() == 1
        ok, bad = submit_detached(ex, int, "7"), submit_detached(ex, int, "x")
        assert ok.result(timeout=60) == 7
        assert isinstance(bad.exception(timeout=60), ValueError)
        dead = submit_detached(ex, os.abort)
        with pytest.raises(WorkerCrashed):
            gather([dead], "the test job")


def test_a_worker_abandoned_while_reading_its_job_is_quiet(capsys, monkeypatch):
    """The forkserver's hook: the EOFError of a job pipe the owner left (raised by the real
    ``multiprocessing.spawn._main`` reading a closed pipe) prints nothing; other errors print as
    before."""
    from multiprocessing import spawn

    monkeypatch.setattr(sys, "excepthook", sys.excepthook)  # the import installs the hook: undone after
    from freeseg_cad.worker_start import quiet_abandoned

    r, w = os.pipe()
    os.close(w)
    sentinel = os.dup(r)
    try:
        with pytest.raises(EOFError) as got:
            spawn._main(r, sentinel)
        quiet_abandoned(got.type, got.value, got.tb)
    finally:
        os.close(sentinel)
    assert capsys.readouterr().err == ""
    try:
        raise EOFError("not a job pipe")
    except EOFError:
        quiet_abandoned(*sys.exc_info())
    assert "not a job pipe" in capsys.readouterr().err


def _ocp_loaded_within(seconds: float) -> bool:  # runs in a worker: looks at least once
    from freeseg_cad.occ.warm import LOCK

    end = time.monotonic() + seconds
    while True:
        if "OCP.STEPCAFControl" in sys.modules and LOCK.acquire(blocking=False):
            LOCK.release()  # the warm-up's translation has ended
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.05)


def test_the_outline_job_leaves_its_worker_importing_ocp_for_the_step_job(cloud):
    """The forkserver preloads no OCP (the outline would wait for it); the worker that ran the
    outline imports it in the background, so the next job on that worker finds it loaded."""
    from freeseg_cad.executor import PRELOAD, _context
    from freeseg_cad.occ.warm import warm_step_writer
    from freeseg_cad.pipeline import _timed_outline, read

    assert not any(m.startswith(("OCP", "freeseg_cad.occ")) for m in PRELOAD)
    assert warm_step_writer()  # a real translation
    pc = read(cloud)
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=_context()) as ex:  # one worker: the same
        assert ex.submit(_ocp_loaded_within, 0.0).result(timeout=60) is False  # fresh: no OCP
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=_context()) as ex:
        ol, _ = ex.submit(_timed_outline, pc, "data").result(timeout=120)
        assert ol is not None
        assert ex.submit(_ocp_loaded_within, 60.0).result(timeout=120) is True


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_workers_die_with_their_owner():
    code = (
        "import os, time\nfrom freeseg_cad.executor import open_executor\n"
        "with open_executor(2) as ex:\n"
        "    futs = [ex.submit(time.sleep, 120) for _ in range(2)]\n"
        "    time.sleep(1.0)\n"
        "    print(' '.join(str(p) for p in ex._processes), flush=True)\n"
        "    time.sleep(120)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)
    workers = [int(w) for w in p.stdout.readline().split()]
    assert len(workers) == 2
    os.kill(p.pid, signal.SIGKILL)  # no handler, no finally: only the kernel can stop the workers
    p.wait()
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 20:
        time.sleep(0.05)
    left = [w for w in workers if _alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, "a worker outlived its owner"


@pytest.fixture(scope="module")
def cloud(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cloud") / "peaks20.txt"
    p = sample_points(workpiece("peaks", 20.0), pitch_mm=1.0, noise_mm=0.0035, seed=0)
    np.savetxt(path, p, fmt="%.6f", header="x y z", comments="")
    return path


def _cli(args, cwd, *, extra_path=()) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), *map(str, extra_path)]))
    return subprocess.run(
        [sys.executable, "-m", "freeseg_cad.cli", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )


def _comparable(outdir: Path) -> dict:
    """An OUTDIR without what legitimately differs between runs: timings, STEP headers and the DXF
    header (creation time, GUIDs)."""
    m = json.loads((outdir / "manifest.json").read_text())
    m.pop("timings_s", None)
    for key in ("segmentation", "verification"):
        if m.get(key):
            m[key].pop("timings_s", None)
    files = {"manifest.json": m}
    for p in sorted(outdir.rglob("*")):
        rel = str(p.relative_to(outdir))
        if not p.is_file() or rel == "manifest.json" or rel.startswith("plots/") or rel == "report.html":
            continue
        text = p.read_bytes()
        if p.suffix == ".step":  # the DATA section, entities unwrapped (the writer's line breaks
            # depend on its state in the process: one entity may be wrapped in one run, not another)
            text = re.sub(rb"\n[ \t]+", b"", text[text.index(b"\nDATA;") :])
        if p.suffix == ".dxf":  # the drawing, not its header (creation time, random GUIDs)
            i = text.index(b"\nENTITIES\r\n" if b"\r\n" in text else b"\nENTITIES\n")
            text = text[i : text.index(b"ENDSEC", i)]
        files[rel] = text
    return files


def test_inline_and_pool_give_the_same_outdir(tmp_path, cloud):
    runs = {}
    for w in ("1", "2"):
        r = _cli(["segment", cloud, "-o", f"out{w}", "--workers", w, "--no-report"], tmp_path)
        assert r.returncode == 0, r.stderr
        runs[w] = _comparable(tmp_path / f"out{w}")
    assert sorted(runs["1"]) == sorted(runs["2"])
    assert any(k.startswith("toolpaths/") for k in runs["1"]) and "assembly.step" in runs["1"]
    for k in runs["1"]:
        assert runs["1"][k] == runs["2"][k], k


def test_a_killed_worker_is_exit_1_naming_the_stage(tmp_path, cloud):
    script = (
        "import sys\nimport crashjob\nimport freeseg_cad.occ.files as files\n"
        "files.step_texts = crashjob.crash\n"
        "from freeseg_cad.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(HELPERS)]))
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            script,
            "segment",
            str(cloud),
            "-o",
            "out",
            "--workers",
            "2",
            "--no-toolpaths",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert r.returncode == 1, r.stderr
    assert "internal error" in r.stderr and "STEP translation" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "freeseg: error:" not in r.stderr
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir() if ".freeseg-" in p.name] == []


def test_dask_local_cluster_gives_the_same_outdir(tmp_path, cloud):
    distributed = pytest.importorskip("distributed")
    import freeseg_cad as fs

    res_in = fs.segment(cloud, toolpaths=True)
    inline = _comparable(res_in.export(tmp_path / "inline", report=False))
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
        ) as lc,
        distributed.Client(lc) as client,
    ):
        ex = client.get_executor()
        res = fs.segment(cloud, toolpaths=True, executor=ex)
        dask = _comparable(res.export(tmp_path / "dask", report=False, executor=ex))
    assert sorted(inline) == sorted(dask)
    for k in inline:
        assert inline[k] == dask[k], k
