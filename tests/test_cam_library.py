"""Tool libraries and machine profiles: presets, user files, and every kind of malformed file."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from freeseg_cad.cam import PRESETS, load_machine, load_tools
from freeseg_cad.cam.library import preset_path
from freeseg_cad.errors import InputError

REPO = Path(__file__).resolve().parents[1]

GOOD_TOOLS = """\
name = "shop"
gouge_safety_factor = 0.8
depth_of_cut_mm = 0.2

[[tool]]
id = "B6"
diameter_mm = 6.0
flutes = 2
cutting_speed_m_min = 200.0
feed_per_tooth_mm = 0.05

[[tool]]
id = "B3"
diameter_mm = 3
flutes = 3
cutting_speed_m_min = 180.0
feed_per_tooth_mm = 0.02
max_depth_of_cut_mm = 0.15
"""

GOOD_MACHINE = """\
name = "mill"
max_spindle_rpm = 12000
max_feed_mm_min = 5000.0
rapid_mm_min = 15000.0
tool_change_s = 4.0
clearance_mm = 3.0
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# -- presets ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", PRESETS)
def test_packaged_presets_are_the_repository_files(name):
    assert preset_path("tools", name).read_text() == (REPO / "models" / "tools" / f"{name}.toml").read_text()
    assert (
        preset_path("machine", name).read_text()
        == (REPO / "models" / "machines" / f"{name}.toml").read_text()
    )


def test_default_library_carbide_balls_with_chip_load_growing_with_diameter():
    lib = load_tools(None)
    assert lib.name == "default"
    d = [t.diameter_mm for t in lib.tools]
    assert d == sorted(d) and d[0] == 1.0 and d[-1] == 12.0
    fz = [t.feed_per_tooth_mm for t in lib.tools]
    assert all(b > a for a, b in zip(fz[:-1], fz[1:], strict=True))
    assert 0 < lib.gouge_safety_factor < 1
    assert load_tools("default") == lib
    m = load_machine(None)
    assert m == load_machine("default")
    assert m.max_spindle_rpm > 0 and m.rapid_mm_min > m.max_feed_mm_min * 0.5


def test_paper_preset_numbers():
    lib = load_tools("paper")
    assert [t.diameter_mm for t in lib.tools] == [2.0, 5.0, 8.0]
    for t in lib.tools:
        assert t.cutting_speed_m_min == 100.0
        assert t.feed_per_tooth_mm * t.flutes == pytest.approx(0.4)  # 0.4 mm/rev
    assert lib.depth_of_cut_mm == 0.3
    m = load_machine("paper")
    assert m.spindle_step_rpm == 100.0 and m.max_spindle_rpm >= 15900


def test_user_files(tmp_path):
    lib = load_tools(write(tmp_path, "t.toml", GOOD_TOOLS))
    assert [t.id for t in lib.tools] == ["B3", "B6"]  # sorted by diameter
    b3 = lib.by_id("B3")
    assert b3.number == 2 and b3.flutes == 3 and b3.max_depth_of_cut_mm == 0.15
    assert lib.by_id("B6").max_depth_of_cut_mm == 3.0  # default: the ball radius
    assert lib.gouge_safety_factor == 0.8 and lib.depth_of_cut_mm == 0.2
    m = load_machine(str(write(tmp_path, "m.toml", GOOD_MACHINE)))
    assert m.max_spindle_rpm == 12000.0 and m.plunge_mm == 0.5 and m.spindle_step_rpm == 0.0


# -- malformed files -------------------------------------------------------------------------------


def check(exc: pytest.ExceptionInfo, path: Path, *, line: int | None = None, words: tuple[str, ...] = ()):
    msg = str(exc.value)
    assert str(path) in msg
    if line is not None:
        assert re.search(rf"\bline {line}\b", msg), msg
    for w in words:
        assert w in msg, msg


def test_missing_files(tmp_path):
    with pytest.raises(InputError) as e:
        load_tools(tmp_path / "nope.toml")
    check(e, tmp_path / "nope.toml", words=("not found",))
    with pytest.raises(InputError) as e:
        load_machine(str(tmp_path / "nope.toml"))
    check(e, tmp_path / "nope.toml", words=("not found", "default"))


def test_toml_syntax_error_names_the_line(tmp_path):
    p = write(tmp_path, "t.toml", GOOD_TOOLS.replace("flutes = 3", "flutes = = 3"))
    with pytest.raises(InputError) as e:
        load_tools(p)
    line = GOOD_TOOLS.splitlines().index("flutes = 3") + 1
    check(e, p, line=line, words=("invalid TOML",))


def test_not_utf8(tmp_path):
    p = tmp_path / "t.toml"
    p.write_bytes(b'name = "\xff\xfe"\n')
    with pytest.raises(InputError) as e:
        load_tools(p)
    check(e, p, words=("UTF-8",))


def line_of(text: str, needle: str) -> int:
    """The last line starting with ``needle`` (the faults are put in the second tool)."""
    return [i for i, s in enumerate(text.splitlines(), 1) if s.startswith(needle)][-1]


@pytest.mark.parametrize(
    ("old", "new", "key", "what"),
    [
        ("flutes = 3", "flutes = 0", "flutes", "out of range"),
        ("flutes = 3", "flutes = 2.5", "flutes", "not an integer"),
        ("flutes = 3", 'flutes = "two"', "flutes", "not an integer"),
        ("diameter_mm = 3", "diameter_mm = -3", "diameter_mm", "out of range"),
        ("diameter_mm = 3", "diameter_mm = nan", "diameter_mm", "out of range"),
        ("diameter_mm = 3", "diameter_mm = true", "diameter_mm", "not a number"),
        ("feed_per_tooth_mm = 0.02", "feed_per_tooth_mm = -0.02", "feed_per_tooth_mm", "out of range"),
        ("feed_per_tooth_mm = 0.02", "feed_per_tooth = 0.02", "feed_per_tooth", "unknown"),
        ('id = "B3"', 'id = "B 3"', "id", "not allowed"),
        ('id = "B3"', "id = 3", "id", "not a string"),
        ('id = "B3"', 'id = "B6"', "id", "repeats"),
        ("max_depth_of_cut_mm = 0.15", "max_depth_of_cut_mm = -1", "max_depth_of_cut_mm", "out of range"),
    ],
)
def test_bad_tool_values_name_file_line_and_key(tmp_path, old, new, key, what):
    text = GOOD_TOOLS.replace(old, new)
    assert text != GOOD_TOOLS
    p = write(tmp_path, "t.toml", text)
    with pytest.raises(InputError) as e:
        load_tools(p)
    check(e, p, line=line_of(text, new), words=(f"'{key}'", what, "#2"))


def test_missing_tool_key_names_the_table(tmp_path):
    text = GOOD_TOOLS.replace("cutting_speed_m_min = 180.0\n", "")
    p = write(tmp_path, "t.toml", text)
    with pytest.raises(InputError) as e:
        load_tools(p)
    second_table = [i for i, s in enumerate(text.splitlines(), 1) if s == "[[tool]]"][1]
    check(e, p, line=second_table, words=("cutting_speed_m_min", "add"))


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('name = "empty"\n', ("no tools", "[[tool]]")),
        ('tool = "BM2"\n', ("array of tables",)),
        (GOOD_TOOLS.replace("= 0.8", "= 1.5"), ("gouge_safety_factor", "out of range", "line 2")),
        ("colour = 3\n" + GOOD_TOOLS, ("'colour'", "unknown")),
    ],
)
def test_bad_library_level(tmp_path, text, words):
    p = write(tmp_path, "t.toml", text)
    with pytest.raises(InputError) as e:
        load_tools(p)
    check(e, p, words=words)


def test_duplicate_t_numbers(tmp_path):
    text = GOOD_TOOLS.replace('id = "B3"\n', 'id = "B3"\nnumber = 1\n').replace(
        'id = "B6"\n', 'id = "B6"\nnumber = 1\n'
    )
    p = write(tmp_path, "t.toml", text)
    with pytest.raises(InputError) as e:
        load_tools(p)
    check(e, p, words=("number", "repeats"))


@pytest.mark.parametrize(
    ("old", "new", "key", "what"),
    [
        ("max_spindle_rpm = 12000", "max_spindle_rpm = 0", "max_spindle_rpm", "out of range"),
        ("rapid_mm_min = 15000.0", "rapid_mm_min = -1.0", "rapid_mm_min", "out of range"),
        ("tool_change_s = 4.0", "tool_change_s = -4.0", "tool_change_s", "out of range"),
        ("tool_change_s = 4.0", "tool_change_s = inf", "tool_change_s", "out of range"),
        ("clearance_mm = 3.0", "clearance_mm = '3'", "clearance_mm", "not a number"),
        ("clearance_mm = 3.0", "clearence_mm = 3.0", "clearence_mm", "unknown"),
    ],
)
def test_bad_machine_values(tmp_path, old, new, key, what):
    text = GOOD_MACHINE.replace(old, new)
    p = write(tmp_path, "m.toml", text)
    with pytest.raises(InputError) as e:
        load_machine(p)
    check(e, p, line=line_of(text, new), words=(f"'{key}'", what))


def test_machine_missing_key_and_plunge_above_clearance(tmp_path):
    p = write(tmp_path, "m.toml", GOOD_MACHINE.replace("rapid_mm_min = 15000.0\n", ""))
    with pytest.raises(InputError) as e:
        load_machine(p)
    check(e, p, words=("rapid_mm_min", "add"))
    text = GOOD_MACHINE + "plunge_mm = 5.0\n"
    p = write(tmp_path, "m2.toml", text)
    with pytest.raises(InputError) as e:
        load_machine(p)
    check(e, p, line=line_of(text, "plunge_mm"), words=("plunge_mm", "clearance_mm"))


@pytest.mark.parametrize(
    ("line", "key"),
    [
        ("max_acceleration_mm_s2 = 0", "max_acceleration_mm_s2"),
        ("junction_deviation_mm = -0.1", "junction_deviation_mm"),
    ],
)
def test_bad_time_model_values(tmp_path, line, key):
    text = GOOD_MACHINE + line + "\n"
    p = write(tmp_path, "m.toml", text)
    with pytest.raises(InputError) as e:
        load_machine(p)
    check(e, p, line=line_of(text, line), words=(f"'{key}'", "out of range"))


def test_the_time_model_keys_default_for_older_profiles(tmp_path):
    m = load_machine(write(tmp_path, "m.toml", GOOD_MACHINE))
    assert (m.max_acceleration_mm_s2, m.junction_deviation_mm) == (2000.0, 0.01)
    m = load_machine(
        write(tmp_path, "m2.toml", GOOD_MACHINE + "max_acceleration_mm_s2 = 500\njunction_deviation_mm = 0\n")
    )
    assert (m.max_acceleration_mm_s2, m.junction_deviation_mm) == (500.0, 0.0)


def test_zero_tool_change_is_allowed(tmp_path):
    m = load_machine(
        write(tmp_path, "m.toml", GOOD_MACHINE.replace("tool_change_s = 4.0", "tool_change_s = 0"))
    )
    assert m.tool_change_s == 0.0 and math.isfinite(m.clearance_mm)
