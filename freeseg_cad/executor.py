"""Where independent jobs run: inline, a local process pool or a Dask cluster.

The stages never start processes or threads themselves; heavy independent jobs (tool paths per
region and per baseline, verification per program, STEP translation) are submitted to a standard
:class:`concurrent.futures.Executor` handed to them. Job functions are module-level and their
arguments picklable, so the same code runs on any executor.

:class:`InlineExecutor` runs each job when it is submitted (``FREESEG_WORKERS=1``): the reference
against which parallel runs must give identical outputs.
"""

from __future__ import annotations

import concurrent.futures as cf

__all__ = ["InlineExecutor"]


class InlineExecutor(cf.Executor):
    """Run every job at ``submit`` in the calling thread; the future is already done."""

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # handed over like a pool's future would
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            fut.set_exception(exc)
        return fut
