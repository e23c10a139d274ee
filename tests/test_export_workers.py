"""The export's two workers: points.csv in a thread, assembly.step in a forked child."""

from __future__ import annotations

import os
import time

import pytest

from freeseg_cad.errors import ExportError
from freeseg_cad.export import _Background, _can_fork, _Forked, _Inline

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
    with pytest.raises(ExportError, match="the face of R03 is not a face"):
        bad.wait()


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
