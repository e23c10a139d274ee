"""Two cores for independent work: a thread for GIL-free library calls, a forked child for the rest.

- :class:`Background`: ``fn(*args)`` in a daemon thread (pyarrow's CSV writer drops the GIL).
- :class:`Forked`: ``fn()`` in a forked child process whose return value (or exception) comes back
  pickled through a pipe: OpenCascade and most numpy-heavy Python hold the GIL, so only a second
  process runs them beside this one.
- :class:`Inline`: the same interface where no fork is allowed (:func:`can_fork`).

Interrupts: SIGINT and SIGTERM are blocked while a thread starts or a child forks (a Ctrl-C landing
inside the fork was raised in logging's at-fork callback, where Python ignores exceptions, and the
run carried on; one landing inside ``ThreadPoolExecutor.submit`` left its shutdown waiting forever),
then unblocked, so a pending one is raised at a known point. A child restores their default actions
(a Ctrl-C just ends it) and leaves by ``os._exit``; the owner must ``wait``/``result`` or ``kill``
every job it started, in a ``finally``, before removing what the job writes into.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import threading

from .errors import ExportError

__all__ = ["Background", "Forked", "Inline", "can_fork", "sigterm_as_interrupt"]

_SIGS = {signal.SIGINT, signal.SIGTERM}


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM raises KeyboardInterrupt inside the block (in the main thread; elsewhere a no-op), so
    the ``finally`` clauses that kill workers and remove temporary output run as on a Ctrl-C."""
    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def can_fork() -> bool:
    """Linux only (on macOS a fork without exec is unsafe once system frameworks are loaded, and
    Windows has none), and only from a process with one Python thread: a child inherits the locks
    other threads hold (an import lock held mid-import would hang its own first import), so inside
    a threaded host such as a GUI the jobs run inline. ``FREESEG_NO_FORK=1`` turns it off."""
    return (
        hasattr(os, "fork")
        and sys.platform.startswith("linux")
        and not os.environ.get("FREESEG_NO_FORK")
        and threading.active_count() == 1
    )


class Background:
    """``fn(*args)`` in a daemon thread, started by :meth:`start`; :meth:`result` joins it and
    re-raises its exception. The function must import nothing (see the module notes)."""

    def __init__(self, fn, *args) -> None:
        self._exc: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(fn, args), daemon=True, name="freeseg-background")

    def start(self) -> None:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGS)
        try:
            self._thread.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def _run(self, fn, args) -> None:
        try:
            fn(*args)
        except BaseException as exc:  # handed to the main thread by result()
            self._exc = exc

    def join(self) -> None:
        if self._thread.is_alive():
            self._thread.join()

    def result(self) -> None:
        self.join()
        if self._exc is not None:
            raise self._exc


def _die_with(parent: int) -> None:
    """Have the kernel kill this (child) process when ``parent`` dies (Linux ``PR_SET_PDEATHSIG``):
    a parent killed outright (SIGKILL, or SIGTERM before its handler is installed) must not leave
    its worker computing on."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if os.getppid() != parent:  # it died before the request took effect
        os._exit(1)


class Forked:
    """``fn()`` in a forked child, started by :meth:`start`; :meth:`result` returns its value or
    raises its exception (the same type where it pickles, else :class:`ExportError` with its
    message). Start it before any thread of this process."""

    def __init__(self, fn, *, what: str = "a worker process") -> None:
        self._fn = fn
        self._what = what
        self._pid: int | None = None
        self._r: int | None = None

    def start(self) -> None:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGS)
        try:
            r, w = os.pipe()
            parent = os.getpid()
            pid = os.fork()
            if pid == 0:  # pragma: no cover - the child (coverage does not follow it)
                self._child(r, w, old, parent)
            os.close(w)
            self._pid, self._r = pid, r
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a pending Ctrl-C is raised here

    def _child(self, r: int, w: int, mask, parent: int) -> None:  # pragma: no cover - runs in the child
        code = 0
        try:
            os.close(r)
            _die_with(parent)
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            try:
                payload = pickle.dumps(("ok", self._fn()))
            except BaseException as exc:
                code = 1
                try:
                    payload = pickle.dumps(("err", exc))
                    pickle.loads(payload)  # an exception whose __init__ wants other arguments fails here
                except BaseException:
                    payload = pickle.dumps(("msg", str(exc) or type(exc).__name__))
            with os.fdopen(w, "wb") as f:
                f.write(payload)
        except BaseException:
            code = 2
        finally:
            os._exit(code)

    def result(self):
        if self._pid is None:
            return None
        with os.fdopen(self._r, "rb") as f:  # read to the end first: a full pipe would block the child
            data = f.read()
        self._r = None
        _, status = os.waitpid(self._pid, 0)
        self._pid = None
        code = os.waitstatus_to_exitcode(status)
        if not data:
            raise ExportError(f"{self._what} ended with status {code} and no result")
        tag, value = pickle.loads(data)
        if tag == "ok":
            return value
        if tag == "err":
            raise value
        raise ExportError(value)

    wait = result

    def kill(self) -> None:
        if self._pid is None:
            return
        try:
            os.kill(self._pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(self._pid, 0)
        self._pid = None
        if self._r is not None:
            os.close(self._r)
            self._r = None


class Inline:
    """:class:`Forked`'s interface where there is no fork: :meth:`result` runs ``fn()`` here."""

    def __init__(self, fn, **_) -> None:
        self._fn = fn

    def start(self) -> None:
        pass

    def result(self):
        return self._fn()

    wait = result

    def kill(self) -> None:
        pass


def job(fn, *, what: str = "a worker process"):
    """A :class:`Forked` job where :func:`can_fork`, else :class:`Inline` (neither started)."""
    return Forked(fn, what=what) if can_fork() else Inline(fn)
