"""Readying OpenCascade in a pool's worker before its STEP job comes.

A worker's first STEP translation costs 1.5-2.5 s more than the next ones: ``import OCP`` and its
submodules, then the translator's one-time set-up (schema, units, XCAF tables). The forkserver does
not preload that (:data:`freeseg_cad.executor.PRELOAD`): the outline, the first job, is forked from
the server at the start and would wait for it. Instead the outline job, when it runs in a pool's
worker, ends by starting :func:`warm_in_background`: that worker translates a two-face square to STEP
in a daemon thread while the command fits and segments, and the STEP job, submitted later to the
long idle worker, finds the writer ready. :data:`LOCK` keeps the warm-up and a job's own
OpenCascade work from ever running at once (a job that comes early waits for the warm-up to end).
A failure of the warm-up is silent: the job that needs OpenCascade then meets it itself.
"""

from __future__ import annotations

import threading

__all__ = ["LOCK", "warm_in_background", "warm_step_writer"]

#: Held by :func:`freeseg_cad.occ.files.step_texts` and by the warm-up (re-entrant: the warm-up
#: calls step_texts).
LOCK = threading.RLock()


def warm_step_writer() -> bool:
    """Translate a 10 mm square split into two faces to STEP text (region files and assembly).

    Returns
    -------
    bool
        True when the translation went through (False, not an exception, when it did not).
    """
    try:
        with LOCK:
            return _translate_square()
    except Exception:  # noqa: BLE001 - a warm-up must never fail a run; the real job reports it
        return False


def warm_in_background() -> threading.Thread:
    """Start :func:`warm_step_writer` in a daemon thread of this process and return the thread."""
    th = threading.Thread(target=warm_step_writer, daemon=True, name="freeseg-warm-occ")
    th.start()
    return th


def _translate_square() -> bool:
    import numpy as np

    from ..boundary import Partition
    from ..surface import BSplineSurface
    from .files import step_texts

    knots = 10.0 * np.array([0, 0, 0, 0, 1, 1, 1, 1], float)
    surface = BSplineSurface.from_heights(knots, knots, 3, 3, np.zeros((4, 4)))
    vertices = np.array([[0, 0], [5, 0], [10, 0], [10, 10], [5, 10], [0, 10]], float)
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 0], [1, 4]])
    sides = np.array([[0, -1], [1, -1], [1, -1], [1, -1], [0, -1], [0, -1], [1, 0]])
    loops = ((np.array([0, 6, 4, 5]),), (np.array([1, 2, 3, ~6]),))
    halves = Partition((0.0, 10.0, 0.0, 10.0), vertices, edges, sides, loops)
    texts = step_texts(surface, halves, ["R01", "R02"], [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
    return len(texts) == 4
