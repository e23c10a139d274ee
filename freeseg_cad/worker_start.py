"""Imported by the forkserver (:data:`freeseg_cad.executor.PRELOAD`), so that the server and a worker
the owner abandons while they talk with it end quietly.

The owner asks the server for a worker over a socket and hands the forked worker its job through a
pipe. When the owner is interrupted (Ctrl-C, SIGTERM) in between, the server or the new worker reads a
connection that ends early and would print a traceback into the terminal the owner shares, after the
owner's own one-line "interrupted": an ``EOFError`` (the socket or the pipe ends early) or an
``OSError`` (the pool's semaphores, already removed by the resource tracker). The hook installed here
drops exactly those, raised in the server's loop (``multiprocessing.forkserver``) or while a worker
reads its job (``multiprocessing.spawn._main``; a job's own exceptions are caught below that and go
back to the owner); anything else goes to the previous hook.
"""

from __future__ import annotations

import os
import sys
import traceback

_previous = sys.excepthook


def _talking_to_owner(tb) -> bool:
    for frame, _ in traceback.walk_tb(tb):
        path = frame.f_code.co_filename.replace(os.sep, "/")
        if path.endswith("multiprocessing/forkserver.py"):
            return True
        if path.endswith("multiprocessing/spawn.py") and frame.f_code.co_name == "_main":
            return True
    return False


def quiet_abandoned(exc_type, exc, tb) -> None:
    """``sys.excepthook``: silent for a connection the owner left while starting a worker."""
    if issubclass(exc_type, (EOFError, OSError)) and _talking_to_owner(tb):
        return
    _previous(exc_type, exc, tb)


sys.excepthook = quiet_abandoned
