"""Importing this module readies OpenCascade's STEP writer in this process (a pool's preload).

The forkserver imports it once (:data:`freeseg_cad.executor.PRELOAD`), so every worker it forks
starts with OCP's extension modules loaded and the STEP translator's one-time set-up done (its
schema, units and XCAF tables): without it each worker pays ~1.5 s for that in its first STEP job,
on the critical path of ``freeseg segment`` (docs/benchmarks.md). The work is a real translation of
a two-face square, the same calls the writer makes; nothing is written outside a temporary folder,
and a failure here is silent (the job that needs the writer then meets it itself).
"""

from __future__ import annotations

__all__ = ["warm_step_writer"]


def warm_step_writer() -> bool:
    """Translate a 10 mm square split into two faces to STEP text (region files and assembly).

    Returns
    -------
    bool
        True when the translation went through.
    """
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


try:
    READY = warm_step_writer()
except Exception:  # noqa: BLE001 - a preload must never stop the server; the real job reports it
    READY = False
