"""Interruptions (freeseg_cad.interrupts): SIGTERM as Ctrl-C, signals held across the publication, and
an interruption never lost, even where Python drops the handler's exception. (Whole interrupted runs:
tests/test_interrupt.py.)"""

from __future__ import annotations

import signal
import sys
import time
import types

import pytest

from freeseg_cad.interrupts import raise_if_interrupted, signals_deferred, sigterm_as_interrupt


def test_signals_deferred_holds_a_signal_to_the_end_of_the_block():
    """A SIGINT inside the block does not cut it; it is raised at the end, as KeyboardInterrupt;
    SIGTERM is handed to the handler in place (here sigterm_as_interrupt's)."""
    done = []
    with pytest.raises(KeyboardInterrupt):
        with signals_deferred():
            signal.raise_signal(signal.SIGINT)
            done.append("after the signal")
    assert done == ["after the signal"]
    with pytest.raises(KeyboardInterrupt, match="signal 15"), sigterm_as_interrupt():
        with signals_deferred():
            signal.raise_signal(signal.SIGTERM)
            done.append("after SIGTERM")
    assert done[-1] == "after SIGTERM"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def _in_a_weakref_callback(fn) -> None:
    """Run ``fn`` as a weak reference's callback, where Python prints an exception it raises (through
    ``sys.unraisablehook``) and drops it."""
    import weakref

    class Thing:
        pass

    thing = Thing()
    ref = weakref.ref(thing, lambda _: fn())
    del thing
    assert ref() is None


def _drop_a_signal_in_a_weakref_callback(sig) -> list:
    """Raise ``sig`` inside a weak reference's callback, where Python drops the handler's exception
    (as it did in a CI run: SIGTERM during an import, in a module lock's callback); return the types
    of the exceptions dropped."""
    dropped = []
    hook, sys.unraisablehook = sys.unraisablehook, lambda u: dropped.append(u.exc_type)
    try:
        _in_a_weakref_callback(lambda: signal.raise_signal(sig))
    finally:
        sys.unraisablehook = hook
    return dropped


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_python_dropped_is_raised_again(sig):
    """The run stops at the next check (a stage's progress line, the publication of OUTDIR, the
    command's end) after a Ctrl-C or SIGTERM whose KeyboardInterrupt Python dropped; outside the
    block, and in the next block, nothing is left of it."""
    from freeseg_cad.progress import Progress

    with sigterm_as_interrupt():
        assert _drop_a_signal_in_a_weakref_callback(sig) == [KeyboardInterrupt]  # the block goes on
        with pytest.raises(KeyboardInterrupt, match=f"signal {int(sig)}"):
            raise_if_interrupted()
        with pytest.raises(KeyboardInterrupt):
            Progress(enabled=False)("the next stage")
    raise_if_interrupted()  # the block is closed: nothing pending
    with sigterm_as_interrupt():
        raise_if_interrupted()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_outdir_not_published_after_a_dropped_interrupt(tmp_path):
    """atomic_outdir publishes nothing (and leaves no temporary folder) after a SIGTERM whose
    KeyboardInterrupt Python dropped while the output was being written."""
    from freeseg_cad.export import atomic_outdir

    with pytest.raises(KeyboardInterrupt):
        with atomic_outdir(tmp_path / "out") as tmp:
            (tmp / "manifest.json").write_text("{}")
            assert _drop_a_signal_in_a_weakref_callback(signal.SIGTERM) == [KeyboardInterrupt]
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_dropped_interrupt_prints_nothing_other_unraisables_do():
    """Inside the block the handler's dropped KeyboardInterrupt is not printed (no traceback for a
    Ctrl-C); any other exception Python drops still reaches the hook in place before the block."""

    def fail():
        raise ValueError("a real fault")

    seen = []

    def record(unraisable):
        seen.append(unraisable.exc_type)

    hook, sys.unraisablehook = sys.unraisablehook, record
    try:
        with sigterm_as_interrupt():
            _in_a_weakref_callback(lambda: signal.raise_signal(signal.SIGTERM))
            _in_a_weakref_callback(fail)
            assert seen == [ValueError]
            with pytest.raises(KeyboardInterrupt):
                raise_if_interrupted()
        restored = sys.unraisablehook
    finally:
        sys.unraisablehook = hook
    assert restored is record


def _an_import_system_frame() -> types.FrameType:
    """A frame of the import system's own code (its finder loop), taken from a real import."""
    frames = []

    class Finder:
        def find_spec(self, name, path=None, target=None):
            frames.append(sys._getframe(1))

    sys.meta_path.insert(0, Finder())
    try:
        with pytest.raises(ModuleNotFoundError):
            __import__("freeseg_cad_no_such_module")
    finally:
        del sys.meta_path[0]
    return frames[0]


def test_a_signal_inside_the_import_system_comes_again_outside():
    """The handler does not raise in the import system's code (that can leave the import lock held);
    it remembers the signal, which comes again a moment later and raises where the main thread is."""
    frame = _an_import_system_frame()
    assert frame.f_code.co_filename.startswith("<frozen importlib")
    with sigterm_as_interrupt():
        signal.getsignal(signal.SIGTERM)(signal.SIGTERM, frame)  # returns: nothing raised there
        with pytest.raises(KeyboardInterrupt, match="signal 15"):
            t0 = time.monotonic()
            while time.monotonic() - t0 < 10.0:  # a guard: the signal comes after RESEND_S
                time.sleep(0.001)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
