"""Reading our G-code for the simulator: both layouts, program zero, tools, and clear refusals."""

from __future__ import annotations

import numpy as np
import pytest

from freeseg_cad.errors import InputError
from freeseg_cad.verify.nc import read_program

OLD = """%
(freeseg_cad finishing program R01)
(freeseg rapid_mm_min=24000)
(tool T10 BM12: ball end mill D12 mm, 2 flutes)
G21 G90 G94 G17
T10 M6
S6632 M3
G0 Z5.0
G0 X1.0 Y2.0
G0 X1.0 Y2.0 Z0.5
G1 X1.0 Y2.0 Z0.0 F600.0
X9.0 Y2.0 Z-1.0 F1200.0 ; a comment after a semicolon
G0 X9.0 Y2.0 Z5.0
M5
M30
%
"""

# the safe-start layout: work offset, tool-length offset, a program zero at (10, 20, -30) in the cloud
NEW = """%
(freeseg_cad finishing program R01)
(tool T10 BM12: ball end mill D12 mm, 2 flutes)
G17 G21 G90 G94 G40 G49 G80
G54
T10 M6
G43 H10 G0 Z35.0
S6632 M3
G0 X-9.0 Y-18.0
G0 X-9.0 Y-18.0 Z30.5
G1 X-9.0 Y-18.0 Z30.0 F600.0
X-1.0 Y-18.0 Z29.0 F1200.0
G0 X-1.0 Y-18.0 Z35.0
M5
M30
%
"""


def test_old_and_new_layouts_give_the_same_tool_path():
    a = read_program(OLD, name="R01")
    b = read_program(NEW, name="R01", program_zero_mm=(10.0, 20.0, -30.0))
    assert np.allclose(a.tip_mm, b.tip_mm, atol=1e-12)
    assert a.tip_mm[0].tolist() == [1.0, 2.0, 5.0]
    assert a.rapid.tolist() == [True, False, False, True]
    assert a.radius_mm.tolist() == [6.0] * 4
    assert a.line.tolist() == [10, 11, 12, 13]
    assert b.work_offset == "G54" and b.length_offsets == (10,)
    assert a.tools_mm == b.tools_mm == {10: 12.0}
    # the moves before X, Y and Z are all known: where the program comes in from the last one
    assert np.isnan(a.lead_in_mm[0, :2]).all() and a.lead_in_mm[0, 2] == 5.0
    assert b.lead_in_mm[0, 2] == 5.0 and np.isnan(b.lead_in_mm[0, 0])


def test_the_manifest_tool_wins_and_a_disagreement_is_an_error():
    text = OLD.replace("(tool T10 BM12: ball end mill D12 mm, 2 flutes)\n", "")
    assert read_program(text, tools={10: 8.0}).radius_mm[0] == 4.0
    with pytest.raises(InputError, match="T10: no ball diameter"):
        read_program(text)
    with pytest.raises(InputError, match="D12 mm in the file's comment but D8 mm in the manifest"):
        read_program(OLD, tools={10: 8.0})


@pytest.mark.parametrize(
    ("insert", "match"),
    [
        ("G20", "line 8: G20 \\(inch units\\) is not supported"),
        ("G91", "line 8: G91 \\(incremental coordinates\\) is not supported"),
        ("G2 X3 Y3 I1 J0", "line 8: arcs \\(G2\\) are not supported"),
        ("G3 X3 Y3 R1", "line 8: arcs \\(G3\\) are not supported"),
        ("G81 X1 Y1 Z-1 R1", "line 8: canned cycles"),
        ("G41", "line 8: cutter radius compensation"),
        ("G0 X1 A30", "line 8: axis A is not supported"),
        ("G55", "line 8: G55 after G54"),
        ("G1 X3 Y3 Z3 F0", "line 8: G1 without a feed rate"),
        ("G0 X1 (unclosed", "line 8: unbalanced"),
        ("G0 X1 Y1 Q", "line 8: cannot read"),
    ],
)
def test_what_the_simulator_cannot_follow_is_refused_with_file_and_line(tmp_path, insert, match):
    lines = NEW.splitlines()
    lines.insert(7, insert)  # line 8, after T10 M6 and G43
    path = tmp_path / "R07.nc"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=match) as err:
        read_program(path)
    assert str(path) in str(err.value)


def test_a_move_before_a_tool_and_coordinates_without_motion_are_refused():
    with pytest.raises(InputError, match="line 2: a move before the first tool change"):
        read_program("%\nG0 X1 Y1 Z1\nT1 M6\n", tools={1: 2.0})
    with pytest.raises(InputError, match="line 3: coordinates without a motion mode"):
        read_program("%\nT1 M6 G80\nX1 Y1 Z1\n", tools={1: 2.0})


def test_a_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read the program"):
        read_program(tmp_path / "nope.nc")


def test_tool_changes_inside_a_program_change_the_ball():
    text = (
        "%\n(tool T1 a: ball end mill D2 mm)\n(tool T2 b: ball end mill D6 mm)\nT1 M6\nS1000 M3\n"
        "G0 X0 Y0 Z5\nG1 Z0 F100\nG0 Z5\nT2 M6\nG0 X5\nG1 Z0\nM30\nG1 X99 (after the end: ignored)\n"
    )
    p = read_program(text)
    assert p.radius_mm.tolist() == [1.0, 1.0, 3.0, 3.0]
    assert p.tool.tolist() == [1, 1, 2, 2]
    assert p.tools_mm == {1: 2.0, 2: 6.0}
    assert p.tip_mm[-1].tolist() == [5.0, 0.0, 0.0]


def test_a_feed_move_with_the_spindle_stopped_is_a_notice():
    p = read_program("%\nT1 M6\nG0 X0 Y0 Z5\nG1 Z0 F100\nM30\n", tools={1: 2.0})
    assert [n.code for n in p.notices] == ["gcode_feed_spindle_off"]


def test_comments_in_either_form_hide_their_text():
    ok = read_program(
        "%\n(tool T1 a; b: ball end mill D2 mm)\nT1 M6 ; change (to T1\nG0 X0 Y0 Z5 (up)\n"
        "G0 X1 ; G20 here is a comment\nM30\n"
    )
    assert ok.tip_mm.tolist() == [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0]]
    assert ok.tools_mm == {1: 2.0}
    with pytest.raises(InputError, match="line 3: unbalanced or nested"):
        read_program("%\nT1 M6\nG0 X0 ((nested)) Y0\n", tools={1: 2.0})
