"""Time with acceleration (issue 11): a single move's trapezoid and triangle, corners by the junction
deviation rule, the vectorised planner against a plain sequential one, and the G-code re-parse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freeseg_cad.cam import Kinematics, load_machine, move_times, parse_gcode, trapezoid_time_s
from freeseg_cad.cam.timing import feed_only_times

A = 1000.0  # mm/s^2


def test_a_single_move_trapezoid_and_triangle():
    v = 100.0  # mm/s
    # long enough to cruise: L / v + v / a from rest to rest
    assert float(trapezoid_time_s(50.0, v, 0.0, 0.0, A)) == pytest.approx(50.0 / v + v / A)
    # too short: a triangle, 2 sqrt(L / a)
    L = 2.0
    assert L < v * v / A
    assert float(trapezoid_time_s(L, v, 0.0, 0.0, A)) == pytest.approx(2 * math.sqrt(L / A))
    xyz = np.array([[0, 0, 0], [30.0, 40.0, 0.0]])  # 50 mm
    t = move_times(xyz, np.array([v * 60.0]), accel_mm_s2=A)
    assert t[0] == pytest.approx(50.0 / v + v / A)
    assert feed_only_times(np.array([50.0]), np.array([v * 60.0]))[0] == pytest.approx(0.5)


def test_straight_on_moves_do_not_stop_and_a_reversal_does():
    v, f = 100.0, 6000.0
    line = np.array([[0, 0, 0], [10.0, 0, 0], [25.0, 0, 0], [50.0, 0, 0]])
    t = move_times(line, np.full(3, f), accel_mm_s2=A, junction_deviation_mm=0.01)
    assert t.sum() == pytest.approx(50.0 / v + v / A)  # one move of 50 mm
    back = np.array([[0, 0, 0], [50.0, 0, 0], [0, 0, 0]])
    t = move_times(back, np.full(2, f), accel_mm_s2=A, junction_deviation_mm=0.01)
    assert t == pytest.approx([50.0 / v + v / A] * 2)  # a full stop at the reversal


def test_a_right_angle_corner_by_the_junction_deviation_rule():
    v, f, jd = 100.0, 6000.0, 0.05
    s = math.sin(math.radians(45.0))
    vj = math.sqrt(A * jd * s / (1 - s))
    assert vj < v
    L = 40.0
    # one end at rest, the other at the corner speed
    one = (v / A) + (v - vj) / A + (L - v * v / (2 * A) - (v * v - vj * vj) / (2 * A)) / v
    corner = np.array([[0, 0, 0], [L, 0, 0], [L, L, 0]])
    t = move_times(corner, np.full(2, f), accel_mm_s2=A, junction_deviation_mm=jd)
    assert t == pytest.approx([one, one], rel=1e-12)
    assert float(trapezoid_time_s(L, v, 0.0, vj, A)) == pytest.approx(one)
    # a zero deviation stops at the corner
    t0 = move_times(corner, np.full(2, f), accel_mm_s2=A, junction_deviation_mm=0.0)
    assert t0 == pytest.approx([L / v + v / A] * 2)


def _sequential(xyz, rate, a, jd):
    """The two-pass planner written out move by move (the reference for the vectorised scan)."""
    seg = np.diff(xyz, axis=0)
    L = np.linalg.norm(seg, axis=1)
    keep = L > 0
    d, L, v = seg[keep] / L[keep, None], L[keep], rate[keep] / 60.0
    n = len(L)
    lim = [0.0]
    for i in range(1, n):
        c = -float(d[i - 1] @ d[i])
        sh = math.sqrt(max(0.0, 0.5 * (1 - c)))
        vj2 = math.inf if sh >= 1 - 1e-12 else a * jd * sh / (1 - sh)
        lim.append(min(vj2, v[i - 1] ** 2, v[i] ** 2))
    lim.append(0.0)
    q = list(lim)
    for i in range(n):
        q[i + 1] = min(q[i + 1], q[i] + 2 * a * L[i])
    for i in range(n - 1, -1, -1):
        q[i] = min(q[i], q[i + 1] + 2 * a * L[i])
    out = np.zeros(len(keep))
    out[np.flatnonzero(keep)] = [
        float(trapezoid_time_s(L[i], v[i], min(math.sqrt(q[i]), v[i]), min(math.sqrt(q[i + 1]), v[i]), a))
        for i in range(n)
    ]
    return out


def test_the_vectorised_planner_equals_the_sequential_one():
    rng = np.random.default_rng(0)
    xyz = np.cumsum(rng.normal(scale=[2.0, 2.0, 0.3], size=(400, 3)), axis=0)
    xyz[50] = xyz[49]  # a zero-length move
    rate = rng.choice([600.0, 1500.0, 24000.0], size=399)
    for a, jd in ((500.0, 0.01), (3000.0, 0.2), (2000.0, 0.0)):
        got = move_times(xyz, rate, accel_mm_s2=a, junction_deviation_mm=jd)
        assert got == pytest.approx(_sequential(xyz, rate, a, jd), rel=1e-9)
        assert got.sum() > feed_only_times(np.linalg.norm(np.diff(xyz, axis=0), axis=1), rate).sum()


def test_the_machine_profiles_carry_the_time_model_and_gcode_restates_it(tmp_path):
    m = load_machine("default")
    assert (m.max_acceleration_mm_s2, m.junction_deviation_mm) == (2000.0, 0.01)
    assert load_machine("paper").max_acceleration_mm_s2 == 1500.0
    k = Kinematics.of(m)
    assert Kinematics.from_comment(f"({k.comment()})") == k
    # an old file without the acceleration: the feed-only time
    p = tmp_path / "old.nc"
    p.write_text("(freeseg rapid_mm_min=24000)\nG21 G90\nG0 X0 Y0 Z5\nG1 X30 Y40 Z5 F600\nM30\n")
    g = parse_gcode(p)
    assert g.time_s == pytest.approx(5.0) and g.time_s_feed_only == pytest.approx(5.0)
    g2 = parse_gcode(p, kinematics=Kinematics(24000.0, A, 0.01))
    v = 10.0
    assert g2.time_s == pytest.approx(50.0 / v + v / A)
    with pytest.raises(Exception, match="arcs"):
        (tmp_path / "arc.nc").write_text("(freeseg rapid_mm_min=1)\nG0 X0 Y0 Z0\nG2 X1 Y1 I1 J0 F100\n")
        parse_gcode(tmp_path / "arc.nc")
