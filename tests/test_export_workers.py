"""The export's two workers: points.csv in a thread, assembly.step in a forked child."""

from __future__ import annotations

import os
import time

import pytest

from freeseg_cad.errors import ExportError
from freeseg_cad.workers import Background as _Background
from freeseg_cad.workers import Forked as _Forked
from freeseg_cad.workers import Inline as _Inline
from freeseg_cad.workers import can_fork as _can_fork

needs_fork = pytest.mark.skipif(not _can_fork(), reason="no fork on this platform")


@needs_fork
def test_forked_child_does_the_work_and_reports_its_failure(tmp_path):
    target = tmp_path / "done.txt"
    ok = _Forked(lambda: target.write_text("written by the child"))
    ok.start()
    ok.wait()
    assert target.read_text() == "written by the child"

    def fail():
        raise ValueError("assembly: the face of R03 is not a face")

    bad = _Forked(fail)
    bad.start()
    with pytest.raises(ValueError, match="the face of R03 is not a face"):  # the child's own exception
        bad.wait()
    assert _Forked(lambda: {"plan": [1.5, "R01"]}).result() is None  # not started: nothing to return
    big = _Forked(lambda: bytes(5_000_000))  # more than a pipe holds: read before the child is reaped
    big.start()
    assert big.result() == bytes(5_000_000)

    class Unpicklable(Exception):
        def __reduce__(self):
            raise TypeError("no")

    def odd():
        raise Unpicklable("kernel said no")

    o = _Forked(odd)
    o.start()
    with pytest.raises(ExportError, match="kernel said no"):
        o.result()


@needs_fork
def test_killing_a_running_child_reaps_it_at_once():
    child = _Forked(lambda: time.sleep(60))
    child.kill()  # not started: nothing to do
    child.start()
    pid = child._pid
    t0 = time.monotonic()
    child.kill()
    assert time.monotonic() - t0 < 10
    with pytest.raises(ChildProcessError):  # reaped: no zombie left
        os.waitpid(pid, os.WNOHANG)
    child.kill()  # twice is harmless
    child.wait()


def test_no_fork_while_other_threads_run():
    import threading

    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert not _can_fork()
    finally:
        stop.set()
        t.join()


def test_inline_fallback_and_the_thread_re_raise(tmp_path):
    seen = []
    job = _Inline(lambda: seen.append(1))
    job.start()
    assert seen == []
    job.wait()
    assert seen == [1]
    t = _Background(lambda p: p.write_text("x"), tmp_path / "a.txt")
    t.start()
    t.result()
    assert (tmp_path / "a.txt").read_text() == "x"
    bad = _Background(lambda: 1 / 0)
    bad.start()
    with pytest.raises(ZeroDivisionError):
        bad.result()


def test_assembly_is_the_same_written_here_or_by_the_child(tmp_path, monkeypatch):
    import freeseg_cad as fs
    from freeseg_cad.occ.step import read_step_metadata
    from freeseg_cad.workpieces import sample_points, workpiece

    res = fs.segment(sample_points(workpiece("bumps", 30.0), pitch_mm=1.0, noise_mm=0.0035, seed=2),
                     toolpaths=False)
    forked = res.export(tmp_path / "forked", report=False)
    monkeypatch.setenv("FREESEG_NO_FORK", "1")
    assert not _can_fork()
    inline = res.export(tmp_path / "inline", report=False)

    def data(p):
        text = (p / "assembly.step").read_text()
        return text[text.index("\nDATA;"):]

    assert data(forked) == data(inline)
    meta = read_step_metadata(inline / "assembly.step")
    assert sorted(meta.named_faces) == sorted(r.id for r in res.regions)


@needs_fork
def test_a_worker_dies_with_its_parent(tmp_path):
    import signal
    import subprocess
    import sys

    code = ("import time\nfrom freeseg_cad.workers import Forked\nj = Forked(lambda: time.sleep(120))\nj.start()\n"
            "print(j._pid, flush=True)\ntime.sleep(120)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    child = int(p.stdout.readline())
    os.kill(p.pid, signal.SIGKILL)  # no handler, no finally: only the kernel can stop the worker
    p.wait()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 10:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        # a zombie (dead, parent not yet re-assigned or reaping) counts as gone
        try:
            with open(f"/proc/{child}/stat") as f:
                if f.read().split(")")[-1].split()[0] == "Z":
                    break
        except FileNotFoundError:
            break
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        pytest.fail("the worker outlived its parent")
