"""Where independent jobs run: inline, a local process pool or a Dask cluster.

The stages never start processes or threads themselves: heavy independent jobs (the STEP
translation of the faces, tool paths per region and per baseline, verification per program) are
submitted to a standard :class:`concurrent.futures.Executor` handed to them, and their results are
gathered in a fixed order, so that every executor gives the same output. Job functions are
module-level and their arguments picklable.

:func:`open_executor` makes one from a ``workers`` setting and owns its life: start, interruption
(Ctrl-C, SIGTERM: the workers are killed at once) and cleanup.

- ``1`` (or ``FREESEG_WORKERS=1``): :class:`InlineExecutor`, every job runs at ``submit`` in this
  process: the reference against which parallel runs must give identical outputs;
- ``N > 1``: a local :class:`~concurrent.futures.ProcessPoolExecutor` of N workers started by a
  *forkserver* (a clean server process, started before this process has threads of its own, forks
  the workers: no inherited locks of BLAS, Arrow or OpenCascade pools); the workers ignore SIGINT (the
  owner decides) and die with their owner, even one killed outright (they watch its pid); ``spawn``
  where there is no forkserver (macOS, Windows);
- ``"dask://HOST:PORT"``: the executor of a ``dask.distributed`` client connected to that scheduler
  (Dask is an optional extra: ``pip install freeseg_cad[dask]``).

A worker that dies without a result (a segfault or an out-of-memory kill in a native library) is
an internal failure, :class:`WorkerCrashed` (exit code 1 on the command line), naming the job.
"""

from __future__ import annotations

import concurrent.futures as cf
import concurrent.futures.process as cf_process
import contextlib
import multiprocessing as mp
import os
import select
import signal
import sys
import threading
import time

from .errors import InputError

__all__ = [
    "InlineExecutor",
    "WorkerCrashed",
    "open_executor",
    "parse_workers",
    "gather",
    "submit_detached",
]

#: Modules the forkserver imports once, so that each worker it forks starts warm (not OCP: its 1.3 s
#: would hold up the first job, the outline, whose worker imports it afterwards: freeseg_cad.occ.warm),
#: the first the hook that keeps a worker abandoned at its start quiet (freeseg_cad.worker_start).
PRELOAD = (
    "freeseg_cad.worker_start",
    "numpy",
    "scipy.spatial",
    "scipy.sparse",
    "shapely",
    "freeseg_cad.outline",
)
#: The warning filter of the helper processes multiprocessing starts here (the resource tracker, the
#: forkserver and its workers): after an interruption the tracker removes the pool's semaphores, as it
#: should, and would warn the user about them in the terminal.
QUIET_TRACKER = "ignore::UserWarning:multiprocessing.resource_tracker"


class WorkerCrashed(RuntimeError):
    """A worker process died without a result: an internal failure, not bad input."""


class InlineExecutor(cf.Executor):
    """Run every job at ``submit`` in the calling thread; the future is already done."""

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as exc:  # handed over like a pool's future would
            fut.set_exception(exc)
        return fut


def parse_workers(value) -> int | str:
    """A ``--workers`` value: a whole number >= 1, ``"auto"`` (the CPU count) or ``dask://HOST:PORT``.

    Raises
    ------
    InputError
        Anything else.
    """
    if value is None or value == "auto":
        env = os.environ.get("FREESEG_WORKERS")
        if env and env != "auto":
            return parse_workers(env)
        return max(1, os.cpu_count() or 1)
    if isinstance(value, str) and value.startswith("dask://"):
        if len(value) <= len("dask://"):
            raise InputError(f"--workers {value!r}: give the scheduler as dask://HOST:PORT")
        return value
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise InputError(
            f"--workers {value!r}: give a whole number >= 1, auto, or dask://HOST:PORT"
        ) from None
    if n < 1 or n > 256:
        raise InputError(f"--workers {value!r}: give 1 to 256 workers (1 runs everything in this process)")
    return n


def _worker_init(owner: int) -> None:  # pragma: no cover - runs in the workers
    """In each pool worker: leave SIGINT to the owner, and die when the owner dies.

    The workers' parent is the forkserver, which itself lives as long as any worker does, so the
    kernel's parent-death signal cannot chain: a daemon thread waits on the owner's pidfd (Linux;
    elsewhere it polls the pid) and kills this worker when the owner is gone, even one killed outright.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    threading.Thread(target=_watch_owner, args=(owner,), daemon=True, name="freeseg-owner-watch").start()


def _watch_owner(owner: int) -> None:  # pragma: no cover - runs in the workers
    try:
        fd = os.pidfd_open(owner)
    except (AttributeError, OSError):
        fd = None
    if fd is not None:
        select.select([fd], [], [])
    else:
        while True:
            time.sleep(0.5)
            try:
                os.kill(owner, 0)
            except ProcessLookupError:
                break
            except PermissionError:
                continue
    os.kill(os.getpid(), signal.SIGKILL)


def _context():
    methods = mp.get_all_start_methods()
    if "forkserver" in methods and sys.platform.startswith("linux"):
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(list(PRELOAD))
        return ctx
    return mp.get_context("spawn")


def _kill_pool(ex: cf.ProcessPoolExecutor, *, patience_s: float = 5.0) -> None:
    """Kill a process pool's workers now (Python < 3.14 has no public way) and shut it down, waiting
    at most ``patience_s`` for either.

    The shutdown takes the pool's lock, which a thread starting a worker holds until the forkserver
    answers, and which an interruption can leave taken (a signal between a lock's acquisition and
    the ``with`` block that releases it): it runs in a daemon thread, so that a Ctrl-C never hangs
    here (the workers are killed first, and die with their owner in any case).
    """
    procs = list((getattr(ex, "_processes", None) or {}).values())
    for p in procs:
        with contextlib.suppress(Exception):
            p.kill()
    closer = threading.Thread(
        target=ex.shutdown, kwargs={"wait": False, "cancel_futures": True}, daemon=True, name="freeseg-close"
    )
    closer.start()
    closer.join(timeout=patience_s)
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(timeout=patience_s)


@contextlib.contextmanager
def open_executor(workers=1):
    """The executor for a ``workers`` setting (see the module notes), closed on leaving.

    Parameters
    ----------
    workers : int, "auto", "dask://HOST:PORT" or a concurrent.futures.Executor
        An executor given is used as it is and not shut down.

    Yields
    ------
    concurrent.futures.Executor
    """
    if isinstance(workers, cf.Executor):
        yield workers
        return
    w = parse_workers(workers)
    if w == 1:
        yield InlineExecutor()
        return
    if isinstance(w, str):
        with _dask_executor(w) as ex:
            yield ex
        return
    # one BLAS thread per worker: the workers are the parallelism (they inherit the server's env);
    # and the helper processes quiet about what an interruption leaves to the resource tracker
    saved = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    saved["PYTHONWARNINGS"] = os.environ.get("PYTHONWARNINGS")
    os.environ.update({k: "1" for k in saved if k != "PYTHONWARNINGS"})
    os.environ["PYTHONWARNINGS"] = ",".join(v for v in (saved["PYTHONWARNINGS"], QUIET_TRACKER) if v)
    try:
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
        ctx = _context()
        ex = cf.ProcessPoolExecutor(
            max_workers=w, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),)
        )
        if ctx.get_start_method() == "forkserver":
            # start the server now without waiting for it: it imports PRELOAD while this process
            # reads and fits (a worker's start blocks until the server is ready; spawned workers
            # start on the first job, their imports in their own process)
            from multiprocessing import forkserver

            forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    # ... and in this process, which works beside them: a second BLAS thread here would take a core
    # from a worker (scipy.linalg first, so that its own OpenBLAS is loaded and limited too)
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits

    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield ex
    except BaseException:
        _kill_pool(ex)
        raise
    else:
        ex.shutdown(wait=True)


@contextlib.contextmanager
def _dask_executor(address: str):
    try:
        from distributed import Client
    except ImportError:
        raise InputError(
            f"--workers {address}: Dask is not installed; pip install 'freeseg_cad[dask]' or give a number"
        ) from None
    try:
        client = Client(address[len("dask://") :] if address.startswith("dask://") else address, timeout=10)
    except OSError as exc:
        raise InputError(f"--workers {address}: cannot reach the Dask scheduler ({exc})") from exc
    try:
        yield client.get_executor()
    finally:
        client.close()


def submit_detached(ex, fn, /, *args, **kwargs) -> cf.Future:
    """``ex.submit(fn, *args, **kwargs)`` without waiting for a worker to start.

    A process pool starts a worker in ``submit``; a forkserver's first worker waits there until the
    server has imported :data:`PRELOAD`. On a process pool the submit is made from a helper thread
    and the returned future follows the job's; other executors submit here (inline: the job runs
    now).
    """
    if not isinstance(ex, cf.ProcessPoolExecutor):
        return ex.submit(fn, *args, **kwargs)
    out: cf.Future = cf.Future()

    def follow(job: cf.Future) -> None:
        if job.cancelled():
            out.cancel()
            return
        exc = job.exception()
        if exc is not None:
            out.set_exception(exc)
        else:
            out.set_result(job.result())

    def run() -> None:
        try:
            job = ex.submit(fn, *args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed over through the future
            out.set_exception(exc)
            return
        job.add_done_callback(follow)

    threading.Thread(target=run, daemon=True, name="freeseg-submit").start()
    return out


def gather(futures, what) -> list:
    """The results of ``futures`` in their order; a dead worker becomes :class:`WorkerCrashed`.

    Parameters
    ----------
    futures : sequence of concurrent.futures.Future
    what : str or sequence of str
        What each job does (``"the STEP writer"``), for the message of a crash.
    """
    names = [what] * len(futures) if isinstance(what, str) else list(what)
    out = []
    for fut, name in zip(futures, names, strict=True):
        try:
            out.append(fut.result())
        except cf_process.BrokenProcessPool as exc:
            raise WorkerCrashed(
                f"a worker process died while running {name} (killed by a signal or out of memory)"
            ) from exc
    return out
