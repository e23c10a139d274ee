"""Safe motion (issue 11): the safe-start block, the datum, the job's safe height, rapids that clear the
unmachined stock under the whole ball (checked against the analytic surface), and programs run one
after another in the comparison's order."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from cam_helpers import SMALL_SIZE, ball_clearance, gcode_moves, sample_moves, small_plan

from freeseg_cad.cam import SAFE_START, load_machine, make_datum, parse_gcode, plan_cam
from freeseg_cad.cam.gcode import RAPID
from freeseg_cad.cam.shapes import part_shape

DOMAIN = (0.0, SMALL_SIZE, 0.0, SMALL_SIZE)


@pytest.fixture(scope="module")
def small():
    return small_plan()


def all_programs(plan):
    out = [r.program for r in (*plan.regions, plan.whole)]
    out += [p for p, _ in (plan.baseline_programs or {}).values()]
    return out


def test_every_program_starts_with_the_safe_start_block_and_rises_before_it_moves(small):
    *_, plan = small
    safe = plan.datum.safe_z_program_mm
    texts = plan.gcode_texts()
    assert set(texts) >= {f"{r.id}.nc" for r in plan.regions} | {"whole.nc"}
    for name, text in texts.items():
        lines = [ln for ln in text.splitlines() if ln and not ln.startswith("(") and ln != "%"]
        t = [r for r in (*plan.regions, plan.whole) if f"{r.id}.nc" == name]
        n = t[0].tool.number if t else int(lines[2].split()[0][1:])
        assert lines[:6] == [SAFE_START, "G54", f"T{n} M6", f"G43 H{n}", lines[4], f"G0 Z{safe:.4f}"], name
        assert lines[4].endswith(" M3") and lines[-2:] == ["M5", "M30"]
        moves = gcode_moves(text)
        # until the first descent: at the safe height only; the first descent is vertical
        first_down = next(i for i, (_, p) in enumerate(moves) if p[2] is not None and p[2] < safe - 1e-9)
        for _, p in moves[:first_down]:
            assert p[2] == pytest.approx(safe, abs=1e-9)
        assert moves[first_down][1][:2] == moves[first_down - 1][1][:2]
        assert moves[first_down][0] == "G0"  # a rapid down to the approach height, then fed
        assert moves[-1][1][2] == pytest.approx(safe, abs=1e-9)
        assert "(datum: work offset G54, program zero [cloud] at cloud X0.0000 Y0.0000 Z0.0000 mm" in text


def test_the_safe_height_clears_the_whole_part_and_its_stock(small):
    wp, _, _, _, plan = small
    m = plan.machine
    x = np.linspace(0, SMALL_SIZE, 801)
    X, Y = np.meshgrid(x, x, indexing="ij")
    top = float(wp.height(X, Y).max())
    d = plan.datum
    assert d.stock_mm == plan.library.depth_of_cut_mm == 0.3 and d.clearance_mm == m.clearance_mm
    assert d.safe_z_mm >= top + d.stock_mm + m.clearance_mm - 1e-3
    assert d.safe_z_mm <= top + d.stock_mm + m.clearance_mm + 0.01
    assert plan.machining.to_json()["safe_z_mm"] == pytest.approx(d.safe_z_mm, abs=1e-4)


def test_every_rapid_clears_the_unmachined_stock_under_the_whole_ball(small):
    """Lateral rapids by the machine's clearance, rapid descents by its plunge distance: as the ball
    grown by stock + clearance never meets the analytic surface anywhere along the move."""
    wp, surf, _, _, plan = small
    m = plan.machine
    stock = plan.library.depth_of_cut_mm
    x = np.random.default_rng(0).uniform(0, SMALL_SIZE, (4000, 2))
    fit = float(np.abs(surf.height(x[:, 0], x[:, 1]) - wp.height(x[:, 0], x[:, 1])).max())
    checked = 0
    for prog in all_programs(plan):
        R = prog.tool.radius_mm
        a, b = prog.xyz[:-1], prog.xyz[1:]
        rapid = prog.kind == RAPID
        lateral = rapid & (np.linalg.norm(b[:, :2] - a[:, :2], axis=1) > 1e-9)
        down = rapid & ~lateral & (b[:, 2] < a[:, 2])
        for sel, delta in ((lateral, m.clearance_mm), (down, m.plunge_mm)):
            if not sel.any():
                continue
            pts = sample_moves(a[sel], b[sel], 0.1)
            grow = stock + delta
            gap = ball_clearance(wp.height, pts - [0.0, 0.0, grow], R + grow, rings=16, domain=DOMAIN)
            assert gap.min() >= -fit - 1e-3, (prog.name, delta, gap.min())
            checked += len(pts)
    assert checked > 1000


def test_programs_run_one_after_another_in_the_order_are_safe(small):
    *_, plan = small
    order = plan.comparison["segmented"]["order"]
    assert sorted(order) == sorted(r.id for r in plan.regions)
    safe = plan.datum.safe_z_mm
    progs = [plan.region(i).program for i in order]
    for a, b in zip(progs[:-1], progs[1:], strict=True):
        # a transfer runs from A's last point to B's first, both at the job's safe height
        assert a.xyz[-1, 2] == pytest.approx(safe, abs=1e-4) and b.xyz[0, 2] == pytest.approx(safe, abs=1e-4)
    assert plan.machining.order == tuple(order)
    assert plan.machining.total_time_s == pytest.approx(plan.comparison["segmented"]["time_s"])


def test_work_zero_moves_the_program_coordinates_and_is_stated(small):
    wp, surf, regions, locate, plan = small
    ctr = plan_cam(surf, regions, locate, scallop_mm=0.1, toolpaths=False, work_zero="top-centre")
    zero = np.array(ctr.offset_mm)
    assert zero[:2] == pytest.approx([SMALL_SIZE / 2, SMALL_SIZE / 2])
    assert zero[2] == pytest.approx(ctr.datum.top_z_mm, abs=5e-5)  # rounded to the written 0.1 µm
    corner = plan_cam(
        surf, regions, locate, scallop_mm=0.1, toolpaths=False, work_zero="corner", work_offset="G55"
    )
    assert corner.offset_mm[:2] == (0.0, 0.0) and corner.datum.work_offset == "G55"
    # the same programs written with the top-centre datum: every coordinate shifted by program zero
    moved = dataclasses.replace(plan, machining=dataclasses.replace(plan.machining, datum=ctr.datum))
    a, b = plan.gcode_texts(baselines=False), moved.gcode_texts(baselines=False)
    for name in a:
        pa = np.array([p for _, p in gcode_moves(a[name])], float)
        pb = np.array([p for _, p in gcode_moves(b[name])], float)
        ok = np.isfinite(pa).all(axis=1)
        assert np.allclose(pb[ok], pa[ok] - zero, atol=1.5e-4), name
        assert f"program zero [top-centre] at cloud X{zero[0]:.4f} Y{zero[1]:.4f} Z{zero[2]:.4f}" in b[name]
    # lengths and times do not depend on the datum
    for name in ("R01.nc", "whole.nc"):
        k = load_machine("default")
        fa = plan.region("R01").toolpath if name == "R01.nc" else plan.whole.toolpath
        for text in (a[name], b[name]):
            path = _write(text)
            g = parse_gcode(path, tool_change_s=k.tool_change_s)
            assert g.length_mm == pytest.approx(fa["length_mm"], rel=1e-9)
            assert g.time_s == pytest.approx(fa["time_s"], rel=1e-9)


def _write(text: str):
    import tempfile
    from pathlib import Path

    p = Path(tempfile.mkdtemp()) / "p.nc"
    p.write_text(text)
    return p


def test_datum_options_and_the_rounded_program_zero(small):
    _, surf, _, locate, plan = small
    an = None
    from freeseg_cad.cam.analysis import analyse_surface

    an = analyse_surface(surf, locate, 5, 0.1)
    m = load_machine("default")
    part = part_shape(an.domain)
    d = make_datum(surf, an, part, stock_mm=0.3, machine=m, work_zero="corner")
    assert d.program_zero_mm[0] == 0.0 and d.program_zero_mm[2] == round(d.top_z_mm, 4)
    assert d.safe_z_program_mm == pytest.approx(d.safe_z_mm - d.program_zero_mm[2], abs=1e-4)
    assert plan.datum.work_zero == "cloud" and plan.offset_mm == (0.0, 0.0, 0.0)


def _bump_program(clearance_cls):
    from cam_helpers import surface_from

    from freeseg_cad.cam import load_tools
    from freeseg_cad.cam.dropcutter import BallDropper
    from freeseg_cad.cam.mesh import build_surface_mesh
    from freeseg_cad.cam.toolpath import build_program, drop_segments

    def bump(x, y):
        return 5.0 * np.exp(-((x - 10.0) ** 2 + (y - 10.0) ** 2) / 4.0)

    surf = surface_from(bump, 20.0, 0.25)
    mesh = build_surface_mesh(surf, tol_mm=0.01)
    tool = load_tools("default").by_id("BM2")
    m = load_machine("default")
    dc = BallDropper(mesh, tool.radius_mm)
    polys = drop_segments(
        dc,
        np.array([[2.0, 10.0], [15.0, 10.0]]),
        np.array([[5.0, 10.0], [18.0, 10.0]]),
        step_mm=1.0,
        tol_mm=0.005,
    )
    clear = clearance_cls(
        mesh, tool.radius_mm, stock_mm=0.3, traverse_mm=m.clearance_mm, approach_mm=m.plunge_mm, max_slope=3.0
    )
    prog, info = build_program(
        "B",
        polys,
        dropper=dc,
        clearance=clear,
        inside=lambda xy: np.abs(xy[:, 0] - 10) > 4,
        tool=tool,
        spindle_rpm=24000.0,
        feed_mm_min=768.0,
        machine=m,
        safe_z_mm=30.0,
        step_mm=1.0,
        tol_mm=0.005,
    )
    assert info["retract_links"] == 1
    a, b = prog.xyz[:-1], prog.xyz[1:]
    lat = (prog.kind == RAPID) & (np.linalg.norm(b[:, :2] - a[:, :2], axis=1) > 1e-9)
    pts = sample_moves(a[lat], b[lat], 0.05)
    grow = 0.3 + m.clearance_mm
    return ball_clearance(bump, pts - [0, 0, grow], tool.radius_mm + grow, rings=16).min()


def test_a_traverse_over_a_bump_clears_it_and_the_old_rule_did_not():
    """The old rule (clearance above the higher end of the traverse, sampled at its ends only) runs the
    ball through a 5 mm bump between two passes; the stock-aware traverse clears it."""
    from freeseg_cad.cam.clearance import Clearance

    class EndsOnly(Clearance):
        def traverse_z(self, p0, p1):
            return np.maximum(self.approach_z(p0), self.approach_z(p1)) - self.approach_mm + self.traverse_mm

    assert _bump_program(Clearance) >= -1e-3
    assert _bump_program(EndsOnly) < -2.0
