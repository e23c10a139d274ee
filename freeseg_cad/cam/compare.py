"""Whole-surface versus segmented finishing: the figures of DESIGN.md's ``comparison``."""

from __future__ import annotations

import numpy as np

from .library import Machine

__all__ = ["compare_plans", "whole_instead"]


def whole_instead(c: dict) -> dict:
    """The recommendation when segmenting cannot beat one raster even with the whole-surface tool
    everywhere: machine the surface in one raster (``whole.nc``). The per-region figures stay under
    ``segmented_by_region``; ``segmented`` becomes the plan that is recommended."""
    w, s = c["whole"], c["segmented"]
    extra = s["time_s"] - w["time_s"]
    note = (
        f"segmenting would take {extra:.1f} s ({extra / w['time_s']:.1%}) longer than one raster "
        f"with {w['tool_id']}: the plan is the whole-surface raster (whole.nc)"
    )
    seg = {k: w[k] for k in ("length_mm", "time_s", "motion_time_s", "cutting_mm", "tool_changes")}
    seg.update({"transfer_mm": 0.0, "transfer_s": 0.0, "order": ["whole"], "plan": "whole-surface raster"})
    return {
        "whole": w,
        "segmented": seg,
        "segmented_by_region": s,
        "path_reduction": 0.0,
        "time_reduction": 0.0,
        "note": note,
    }


def compare_plans(regions, chosen, results, whole_best, whole_tp: dict, mach: Machine) -> dict:
    """Whole vs segmented: motion + transfers between region programs + tool changes.

    Parameters
    ----------
    regions : sequence of RegionLike
    chosen : sequence
        Per region, an object with ``.tool`` (the planner's choice).
    results : sequence of (Program, dict)
        Per region, its program and toolpath figures.
    whole_best :
        The whole-surface choice (``.tool``).
    whole_tp : dict
        The whole-surface toolpath figures.
    mach : Machine

    Returns
    -------
    dict
        DESIGN.md's ``comparison`` and more: the regions are machined grouped by tool (largest
        first), each group's programs nearest-next; rapid transfers between programs and one tool
        change per distinct tool are added to the segmented time, one tool change to the whole.
    """
    # machining order: by tool (largest first), then nearest next program
    order = sorted(range(len(regions)), key=lambda k: (-chosen[k].tool.diameter_mm, chosen[k].tool.id, k))
    groups: dict[str, list[int]] = {}
    for k in order:
        groups.setdefault(chosen[k].tool.id, []).append(k)
    seq: list[int] = []
    cur = None
    for ks in groups.values():
        ks = [k for k in ks if len(results[k][0].xyz)]
        while ks:
            if cur is None:
                nxt = ks[0]
            else:
                nxt = min(ks, key=lambda k: float(np.linalg.norm(results[k][0].xyz[0] - cur)))
            ks.remove(nxt)
            seq.append(nxt)
            cur = results[nxt][0].xyz[-1]
    transfer = 0.0
    for a, b in zip(seq[:-1], seq[1:], strict=True):
        transfer += float(np.linalg.norm(results[b][0].xyz[0] - results[a][0].xyz[-1]))
    transfer_s = transfer / mach.rapid_mm_min * 60.0
    n_tools = len({chosen[k].tool.id for k in seq}) or 1
    motion = sum(results[k][1]["time_s"] for k in range(len(regions)))
    length = sum(results[k][1]["length_mm"] for k in range(len(regions))) + transfer
    seg_time = motion + transfer_s + n_tools * mach.tool_change_s
    whole_time = whole_tp["time_s"] + mach.tool_change_s
    return {
        "whole": {
            "tool_diameter_mm": float(whole_best.tool.diameter_mm),
            "tool_id": whole_best.tool.id,
            "length_mm": float(whole_tp["length_mm"]),
            "time_s": float(whole_time),
            "motion_time_s": float(whole_tp["time_s"]),
            "cutting_mm": float(whole_tp["cutting_mm"]),
            "tool_changes": 1,
        },
        "segmented": {
            "length_mm": float(length),
            "time_s": float(seg_time),
            "motion_time_s": float(motion),
            "cutting_mm": float(sum(results[k][1]["cutting_mm"] for k in range(len(regions)))),
            "transfer_mm": float(transfer),
            "transfer_s": float(transfer_s),
            "tool_changes": int(n_tools),
            "order": [regions[k].id for k in seq],
        },
        "path_reduction": float(1.0 - length / whole_tp["length_mm"]) if whole_tp["length_mm"] > 0 else 0.0,
        "time_reduction": float(1.0 - seg_time / whole_time) if whole_time > 0 else 0.0,
    }
