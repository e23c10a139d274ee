"""Honest baselines (issue 11): single_raster (the old whole-surface raster), constant_scallop (spacing
adapted pass by pass) and big_tool_plus_rest, each finishing the part to the same scallop (test-only
z-map), with ``time_reduction_vs`` = 1 - segmented / baseline."""

from __future__ import annotations

import numpy as np
import pytest
from cam_helpers import SMALL_SIZE, ZMap, small_plan

from freeseg_cad.cam import BASELINE_NAMES
from freeseg_cad.cam.analysis import analyse_surface
from freeseg_cad.cam.baselines import adaptive_offsets
from freeseg_cad.surface import BSplineSurface


@pytest.fixture(scope="module")
def small():
    return small_plan()


def test_the_baselines_and_the_reductions_against_them(small):
    *_, plan = small
    c = plan.comparison
    names = [b["name"] for b in c["baselines"]]
    assert tuple(names) == BASELINE_NAMES
    single = c["baselines"][0]
    assert single["time_s"] == c["whole"]["time_s"] and single["length_mm"] == c["whole"]["length_mm"]
    assert single["tool"] == c["whole"]["tool_id"] == plan.whole.cam["tool_id"]
    seg = c["segmented"]["time_s"]
    for b in c["baselines"]:
        assert {"name", "tool", "length_mm", "time_s", "time_s_feed_only", "tool_changes"} <= set(b)
        assert c["time_reduction_vs"][b["name"]] == pytest.approx(1 - seg / b["time_s"])
        assert b["time_s"] > b["motion_time_s"] > 0 and b["time_s_feed_only"] > 0
    assert c["time_reduction"] == pytest.approx(c["time_reduction_vs"]["single_raster"])
    m = plan.machine
    big = c["baselines"][2]
    progs = [plan.baseline_programs[f"{n}.nc"][0] for n in big["programs"]]
    assert big["motion_time_s"] == pytest.approx(sum(p.stats().time_s for p in progs))
    assert big["tool_changes"] == len({p.tool.id for p in progs}) == 2
    assert big["time_s"] >= big["motion_time_s"] + 2 * m.tool_change_s
    # the big ball is larger than the whole-surface ball; the rest ball smaller than the big one
    lib = plan.library
    assert lib.by_id(big["tool"]).diameter_mm > single["tool_diameter_mm"]
    assert lib.by_id(big["rest_tool"]).diameter_mm < big["tool_diameter_mm"] and big["rest_area_mm2"] > 0


def test_constant_scallop_spacing_varies_and_is_shorter_than_one_step_over(small):
    *_, plan = small
    prog, _ = plan.baseline_programs["constant_scallop.nc"]
    assert prog.tool == plan.whole.tool
    cs = plan.comparison["baselines"][1]
    assert cs["length_mm"] < plan.comparison["whole"]["length_mm"]
    assert "adaptive spacing" in prog.comment


@pytest.mark.parametrize(
    "names", [("constant_scallop.nc",), ("big_tool_plus_rest_1.nc", "big_tool_plus_rest_2.nc")]
)
def test_each_baseline_finishes_the_part_to_the_same_scallop(small, names):
    _, surf, _, _, plan = small
    h = plan.scallop_mm
    zm = ZMap.stock(surf.height, (0, SMALL_SIZE, 0, SMALL_SIZE), 0.04, 0.3)
    for n in names:
        zm.cut(plan.baseline_programs[n][0])
    X, Y = zm.centres()
    res = zm.z - surf.height(X.ravel(), Y.ravel()).reshape(X.shape)
    assert -res.min() <= 0.002 and np.percentile(res, 99) <= 1.1 * h and np.mean(res > 2 * h) <= 0.001


def test_adaptive_offsets_follow_the_tightest_cell_of_each_strip():
    """Step-over 0.2 mm in a band 4 <= y <= 6, 1 mm elsewhere: passes 0.2 apart across the band only."""
    surf = BSplineSurface.from_heights([0, 0, 10, 10], [0, 0, 10, 10], 1, 1, np.zeros((2, 2)))
    an = analyse_surface(surf, lambda xy: np.zeros(len(xy), np.int64), 1, 0.05)
    X, Y = np.meshgrid(an.xs, an.ys, indexing="ij")
    sel = np.ones_like(X, bool)
    d = np.where((Y[sel] >= 4) & (Y[sel] <= 6), 0.2, 1.0)
    offs = adaptive_offsets(an, sel, d, 0.0, (0.0, 10.0), cap_mm=1.0)
    gaps = np.diff(offs)
    assert offs[0] == 0.0 and offs[-1] == 10.0
    half = 0.5 * np.hypot(an.px, an.py)
    for a, b, g in zip(offs[:-1], offs[1:], gaps, strict=True):
        strip = (Y[sel] >= a - half) & (Y[sel] <= b + half)
        assert g <= d[strip].min() + 1e-9  # every gap holds the scallop of the cells it spans
    # and is not smaller than it needs to be (within one analysis cell of the band)
    away = ((offs[1:] < 4 - 2 * half) | (offs[:-1] > 6 + 2 * half))[:-1]  # the last gap is what remains
    assert gaps[:-1][away].min() >= 1.0 - 2 * an.py - 1e-9
    assert 10 <= (gaps < 0.5).sum() <= 13  # ~2 mm / 0.2 mm, the band's edges blurred by a cell


def test_a_faster_baseline_is_named_with_its_true_saving():
    """The warning says how much less time the baseline takes than the plan recommended (not the
    plan's excess over it), and says nothing where the recommended plan is the fastest."""
    from freeseg_cad.cam.planner import _faster_notices
    from freeseg_cad.cam.results import Baseline, Comparison, ProgramSummary

    def summary(t, order=("R01",)):
        return ProgramSummary(t, t, t, t, t, 0.0, 0.0, 1, order)

    def comparison(seg_s, by_region=None):
        return Comparison(
            "BM2",
            2.0,
            summary(2531.6, ("whole",)),
            summary(seg_s),
            (
                Baseline("single_raster", "BM2", 2.0, summary(2531.6, ("whole",))),
                Baseline("constant_scallop", "BM2", 2.0, summary(1700.1)),
                Baseline("big_tool_plus_rest", "BM12", 12.0, summary(884.7), rest_tool="BM2"),
            ),
            segmented_by_region=by_region,
        )

    (n,) = _faster_notices(comparison(1044.9))
    assert n.code == "baseline_faster" and "big_tool_plus_rest baseline (BM12 + BM2)" in n.message
    assert "15.3% less than the region programs" in n.message  # 1 - 884.7 / 1044.9
    assert _faster_notices(comparison(800.0)) == []
    # the single raster recommended (the region programs lost to it): measured against it
    names = [m.message.split()[1] for m in _faster_notices(comparison(2531.6, summary(2600.0)))]
    assert names == ["constant_scallop", "big_tool_plus_rest"]
