"""Programs run one after another: their order, the transfers between them, the totals.

Every program starts and ends at the job's safe height (above the part's top, the finishing stock
and the clearance), so a transfer between two programs is a lateral rapid at that height: it
clears everything. Its time follows the acceleration model (from rest to rest). A tool change
costs the machine's ``tool_change_s``; one per distinct tool, the first one included.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .gcode import Program
from .library import Machine
from .results import ProgramSummary, ToolpathFigures
from .timing import trapezoid_time_s

__all__ = ["machining_order", "summarise"]


def machining_order(programs: Sequence[Program]) -> list[int]:
    """Indices of ``programs`` grouped by tool (largest first, then tool id), each group nearest-next
    (from the previous program's end to the next one's start), empty programs left out."""
    keys = sorted(range(len(programs)), key=lambda k: (-programs[k].tool.diameter_mm, programs[k].tool.id, k))
    groups: dict[str, list[int]] = {}
    for k in keys:
        groups.setdefault(programs[k].tool.id, []).append(k)
    seq: list[int] = []
    cur = None
    for ks in groups.values():
        ks = [k for k in ks if len(programs[k].xyz)]
        while ks:
            nxt = (
                ks[0]
                if cur is None
                else min(ks, key=lambda k: float(np.linalg.norm(programs[k].xyz[0] - cur)))
            )
            ks.remove(nxt)
            seq.append(nxt)
            cur = programs[nxt].xyz[-1]
    return seq


def summarise(
    names: Sequence[str],
    programs: Sequence[Program],
    figures: Sequence[ToolpathFigures],
    seq: Sequence[int],
    machine: Machine,
) -> ProgramSummary:
    """Totals of the programs ``seq`` (indices, in machining order): motion, transfers, tool changes.

    ``time_s`` = motion with acceleration + transfers + one tool change per distinct tool;
    ``time_s_feed_only`` the same with feed-only motion and transfers.
    """
    ends = [programs[k].xyz[-1] for k in seq]
    starts = [programs[k].xyz[0] for k in seq]
    gaps = np.array([float(np.linalg.norm(b - a)) for a, b in zip(ends[:-1], starts[1:], strict=True)])
    v = machine.rapid_mm_min / 60.0
    t_acc = trapezoid_time_s(gaps, v, 0.0, 0.0, machine.max_acceleration_mm_s2) if len(gaps) else np.zeros(0)
    transfer_mm = float(gaps.sum())
    transfer_s = float(np.sum(t_acc))
    n_tools = max(1, len({programs[k].tool.id for k in seq}))
    changes = n_tools * machine.tool_change_s
    motion = float(sum(figures[k].time_s for k in seq))
    motion0 = float(sum(figures[k].time_s_feed_only for k in seq))
    return ProgramSummary(
        length_mm=float(sum(figures[k].length_mm for k in seq)) + transfer_mm,
        time_s=motion + transfer_s + changes,
        time_s_feed_only=motion0 + transfer_mm / v + changes,
        motion_time_s=motion,
        cutting_mm=float(sum(figures[k].cutting_mm for k in seq)),
        transfer_mm=transfer_mm,
        transfer_s=transfer_s,
        tool_changes=int(n_tools),
        order=tuple(names[k] for k in seq),
    )
