"""Ctrl-C and SIGTERM as one clean interruption: KeyboardInterrupt in the main thread, never lost.

The command line runs every command inside :func:`sigterm_as_interrupt`, so SIGTERM (a job
scheduler, ``kill``) ends a run exactly as Ctrl-C does: the workers are killed, the temporary output
is removed, one line is printed, exit 130. :func:`signals_deferred` holds both signals across the
few system calls that must not be cut in two (creating the temporary OUTDIR, publishing it).

Python runs a signal handler between two bytecodes of whatever the main thread executes, also of a
weak reference's callback or a ``__del__``, where it prints the handler's exception as "Exception
ignored" and drops it (a CI run met this: SIGTERM inside the callback of the import system's module
lock). So the handler here

- remembers the signal: :func:`raise_if_interrupted`, called at each stage's progress line, before
  OUTDIR is published and at the command's end, raises it again if its exception was dropped, and the
  dropped exception is not printed (no traceback for a Ctrl-C);
- does not raise inside the import system's own code (raising between its lock's acquisition and its
  ``try`` leaves the import lock held: other threads then hang in their next import): it sends the
  signal again a few milliseconds later, when the main thread is elsewhere.

Only the main thread can install handlers; elsewhere the blocks do nothing.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

__all__ = ["raise_if_interrupted", "sigterm_as_interrupt", "signals_deferred"]

#: The signals the handlers of :func:`sigterm_as_interrupt` took in the outermost block open now
#: (emptied when it closes; outside the blocks no handler of this module adds to it).
_taken: list[int] = []
_depth = 0
#: Code of the import system, where the handler does not raise.
_IMPORT_SYSTEM = "<frozen importlib."
#: Seconds before a signal that came inside the import system is sent again.
RESEND_S = 0.005


@contextlib.contextmanager
def _main_thread_handlers(handlers: dict):
    """``handlers`` ({signal: handler}) in place for the block, the previous ones restored after it;
    in the main thread (where Python runs signal handlers); elsewhere a no-op."""
    try:
        old = {s: signal.signal(s, h) for s, h in handlers.items()}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _resend(signum: int) -> None:
    if _depth:  # the block is still open: its handler takes it
        os.kill(os.getpid(), signum)


def _interrupt(signum, frame) -> None:
    _taken.append(signum)
    if frame is not None and frame.f_code.co_filename.startswith(_IMPORT_SYSTEM):
        later = threading.Timer(RESEND_S, _resend, (signum,))
        later.daemon = True
        later.start()
        return
    raise KeyboardInterrupt(f"signal {signum}")


def _quiet_dropped_interrupts(unraisable, *, previous) -> None:
    """``sys.unraisablehook`` in the block: an interruption's dropped KeyboardInterrupt says nothing
    (:func:`raise_if_interrupted` raises it again); anything else goes to the previous hook."""
    if not (issubclass(unraisable.exc_type, KeyboardInterrupt) and _taken):
        previous(unraisable)


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGINT and SIGTERM raise KeyboardInterrupt inside the block (see the module's text for the
    import system and for exceptions Python drops) and are remembered until the outermost block ends,
    so the cleanup that kills workers and removes temporary output runs as on a Ctrl-C."""
    global _depth
    previous = sys.unraisablehook
    _depth += 1
    try:
        sys.unraisablehook = lambda u: _quiet_dropped_interrupts(u, previous=previous)
        with _main_thread_handlers({signal.SIGINT: _interrupt, signal.SIGTERM: _interrupt}):
            yield
    finally:
        _depth -= 1
        sys.unraisablehook = previous
        if _depth == 0:
            _taken.clear()


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a block of :func:`sigterm_as_interrupt` took SIGINT or SIGTERM,
    also one whose exception Python dropped or that the handler kept for later; otherwise nothing."""
    if _taken:
        raise KeyboardInterrupt(f"signal {_taken[0]}")


@contextlib.contextmanager
def signals_deferred():
    """SIGINT and SIGTERM held for the block (a few system calls that must not be cut in two): one
    that comes meanwhile is raised again at its end, to the handler in place before it. In the main
    thread (Python runs signal handlers there, whichever thread the kernel chose); elsewhere a no-op.
    """
    held: list[int] = []

    def hold(signum, frame):
        held.append(signum)

    with _main_thread_handlers({signal.SIGINT: hold, signal.SIGTERM: hold}):
        yield
    if held:
        signal.raise_signal(held[0])
