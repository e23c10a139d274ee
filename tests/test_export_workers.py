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
