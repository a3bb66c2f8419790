"""Cutter radius compensation G41/G42 (cutter_comp.py): offset paths against independent sums
(the comments give them), and LinuxCNC's refusals with their located errors."""
import dataclasses
import math

import numpy as np
import pytest
from test_ingest_support import MM, machine, moves, only_error

from machine_models.config import ConfigError, load_machine
from machine_models.tool_table import ToolTableError, parse_tool_table

# every test's tool is D10: radius 5 mm


def ngc(tmp_path, text, **kwargs):
    return moves(tmp_path, text, name="job.ngc", **kwargs)


def rows_of(batch, line):
    """(start, end) xy of the rows the given program line made."""
    keep = batch.line == line
    return batch.start[keep, :2], batch.end[keep, :2]


def length_of(batch, lines):
    keep = np.isin(batch.line, lines)
    return float(np.sum(np.hypot(*(batch.end[keep, :2] - batch.start[keep, :2]).T)))


# lines: 1 setup, 2 rapid, 3 G41/G42 entry, 4 north, 5 east, 6 south, 7 west, 8 north again, 9 G40 exit
SQUARE_CW = "G21 G90 F600\nG0 X-20 Y-20\nG{side}.1 D10 G1 X0 Y0\nY40\nX40\nY0\nX0\nY40\nG40 G1 X-20 Y60\n"


def test_g41_outside_square_profile_adds_a_corner_arc_per_corner(tmp_path):
    # clockwise with the tool on the left: outside. Lines 5-8 hold the square's four 40 mm sides
    # at 5 mm outside and the four convex corner arcs of radius 5: 160 mm + 2 pi 5 mm.
    batch = ngc(tmp_path, SQUARE_CW.format(side=41))
    assert length_of(batch, [5, 6, 7, 8]) == pytest.approx((160 + 2 * math.pi * 5) * MM, rel=1e-3)
    for line, corner in ((5, (40, 45)), (6, (45, 0)), (7, (0, -5)), (8, (-5, 40))):
        assert np.allclose(rows_of(batch, line)[1][-1], np.array(corner) * MM)
    starts, _ = rows_of(batch, 5)   # the corner arc begins at the end of the left side
    assert np.allclose(starts[0], [-5 * MM, 40 * MM])
    assert np.allclose(batch.end[-1, :2], [-20 * MM, 60 * MM])   # G40: exit to the programmed point


def test_g42_inside_square_pocket_cuts_concave_corners_at_the_intersections(tmp_path):
    # clockwise with the tool on the right: inside. Sides 40 - 2 * 5 = 30 mm between corner points
    # (5, 35) (35, 35) (35, 5) (5, 5); line 8 ends at its own offset end (5, 40) before G40: 35 mm.
    batch = ngc(tmp_path, SQUARE_CW.replace("X-20 Y-20", "X20 Y20").replace("X-20 Y60", "X20 Y20")
                .format(side=42))
    assert length_of(batch, [5, 6, 7, 8]) == pytest.approx((3 * 30 + 35) * MM)
    for line, corner in ((4, (5, 35)), (5, (35, 35)), (6, (35, 5)), (7, (5, 5)), (8, (5, 40))):
        assert np.allclose(rows_of(batch, line)[1][-1], np.array(corner) * MM)
    assert rows_of(batch, 5)[0].shape[0] == 1   # a concave corner adds no arc


def test_g42_square_counter_clockwise_is_outside(tmp_path):
    text = "G21 G90 F600\nG0 X-20 Y-20\nG42.1 D10 G1 X0 Y0\nX40\nY40\nX0\nY0\nX40\nG40 G1 X60 Y-20\n"
    batch = ngc(tmp_path, text)
    assert length_of(batch, [5, 6, 7, 8]) == pytest.approx((160 + 2 * math.pi * 5) * MM, rel=1e-3)


def test_arc_outside_offsets_by_plus_the_tool_radius(tmp_path):
    # G41 clockwise round a boss of radius 20: the tool circle is 25; the G1 west before it is
    # tangent to the circle at its bottom, so no corner arc joins them
    text = "G21 G90 F600\nG0 X40 Y-50\nG41.1 D10 G1 X30 Y-20\nX0\nG2 I0 J20\nG40 G1 X0 Y-40\n"
    batch = ngc(tmp_path, text)
    _, ends = rows_of(batch, 5)
    assert np.allclose(np.hypot(*ends.T), 25 * MM)
    assert length_of(batch, [5]) == pytest.approx(2 * math.pi * 25 * MM, rel=1e-4)


def test_arc_inside_offsets_by_minus_the_tool_radius(tmp_path):
    # G42 clockwise inside a pocket of radius 20: the tool circle is 15
    text = "G21 G90 F600\nG0 X0 Y0\nG42.1 D10 G1 X0 Y-20\nG2 I0 J20\nG40 G1 X0 Y0\n"
    batch = ngc(tmp_path, text)
    _, ends = rows_of(batch, 4)
    assert np.allclose(np.hypot(*ends.T), 15 * MM)


def test_z_moves_pass_through_at_the_held_moves_end(tmp_path):
    text = "G21 G90 F600\nG0 X-20 Y-20\nG41.1 D10 G1 X0 Y0\nY40\nG1 Z-2\nX40\nG40 G1 X60 Y60\n"
    batch = ngc(tmp_path, text)
    starts, ends = rows_of(batch, 5)
    assert np.allclose(ends[0], [-5 * MM, 40 * MM]) and batch.end[batch.line == 5][0, 2] == pytest.approx(-2 * MM)


def tool_machine(diameters):
    mill = machine("cartesian_mill")
    return dataclasses.replace(mill, gcode=dataclasses.replace(mill.gcode, tool_diameters_m=diameters))


def test_g41_takes_the_diameter_of_the_tool_in_the_spindle(tmp_path):
    text = "G21 G90 F600\nT3 M6\nG0 X10 Y10\nG41 G1 X50 Y20\nY60\nX90\nG40 G1 X100 Y100\n"
    batch = ngc(tmp_path, text, machine=tool_machine({3: 10 * MM}))
    assert np.allclose(rows_of(batch, 6)[1][-1], [90 * MM, 65 * MM])   # 5 mm left of the top side


@pytest.mark.parametrize("text, line, column, words", [
    ("G21 F600\nG41.1 D10 G1 X3\n", 2, 11, "entry move"),
    ("G21 F600\nG0 X-20\nG41.1 D10 G1 X0\nG3 X0 Y0 I4 J0\n", 4, 10, "not larger than the tool radius"),
    ("G21 F600\nG0 X-2\nG41.1 D10 G2 X2 I2 J0\n", 3, 17, "entry arc"),
    ("G21 F600\nG0 X4 Y4\nG41.1 D10 G1 X0 Y0\nX8\nY8\nX0\n", 5, 1, "gouging"),
    ("G21 F600\nG41.1 D10\nG41.1 D6\n", 3, 1, "already on"),
    ("G21 F600\nT1\nG41.1 D10\nM6\n", 4, 1, "cannot change"),
    ("G21 F600\nG19 G41.1 D10\n", 2, 5, "not G19"),
    ("G21 F600\nG41.1 D10\nG18\n", 3, 1, "plane cannot change"),
    ("G21 F600\nG41.1 D10 L2\n", 2, 11, "orientation"),
    ("G21 F600\nT7 M6\nG41\n", 3, 1, "tool 7 is not in the tool table"),
    ("G21 F600\nG41.1 D10\nG81 X1 Y1 Z-1 R1\n", 3, 1, "canned cycles"),
])
def test_refusals_are_located(tmp_path, text, line, column, words):
    error = only_error(tmp_path, text, name="job.ngc")
    assert (error.line, error.column) == (line, column) and words in error.message


def test_tool_table_from_the_machine_config(tmp_path):
    source = load_machine("cartesian_mill").source
    text = open(source, encoding="utf-8").read()
    (tmp_path / "tools.tbl").write_text("T1 P1 D6.35 Z+12.7 ;1/4 end mill\n\nT2 P2 D3\n")
    assert "      gcode:\n" in text   # the key goes into the mill's gcode section
    (tmp_path / "mill.yaml").write_text(text.replace("      gcode:\n", "      gcode:\n        tool_table: tools.tbl\n", 1))
    mill = load_machine(str(tmp_path / "mill.yaml"))
    assert mill.gcode.tool_diameters_m == pytest.approx({1: 6.35 * MM, 2: 3 * MM})
    (tmp_path / "tools.tbl").write_text("T1 D-1\n")
    with pytest.raises(ConfigError, match="tools.tbl:1"):
        load_machine(str(tmp_path / "mill.yaml"))


def test_straight_entry_ends_offset_square_to_the_move(tmp_path):
    # east to (20, 0) with the tool on the left: it ends at (20, 5); after G40 an incremental move
    # counts from the tool's point
    batch = ngc(tmp_path, "G21 G90 F600\nG41.1 D10 G1 X20 Y0\nG40\nG91 G1 X10\n")
    assert np.allclose(rows_of(batch, 2)[1][-1], [20 * MM, 5 * MM])
    assert np.allclose(batch.end[-1, :2], [30 * MM, 5 * MM])


def test_arc_entry_ends_on_the_radius_of_its_programmed_end(tmp_path):
    # G3 from (0, 0) about (20, 0) to (40, 0), tool left: inside, so it ends 5 mm towards the
    # centre at (35, 0), on an arc centred on the x axis equally far from both ends: (17.5, 0)
    batch = ngc(tmp_path, "G21 G90 F600\nG41.1 D10 G3 X40 Y0 I20 J0\nG40 G1 X35 Y10\n")
    _, ends = rows_of(batch, 2)
    assert np.allclose(ends[-1], [35 * MM, 0])
    assert np.allclose(np.hypot(ends[:, 0] - 17.5 * MM, ends[:, 1]), 17.5 * MM)


def test_a_pause_waits_with_the_held_move_at_its_end(tmp_path):
    text = "G21 G90 F600\nG0 X-20 Y-20\nG41.1 D10 G1 X0 Y0\nY40\nM0\nX40\nG40 G1 X60 Y60\n"
    result = ngc(tmp_path, text)
    stop = result.line == 5
    assert np.allclose(result.end[stop][0, :2], [-5 * MM, 40 * MM])   # before the corner arc


def test_a_rapid_goes_round_a_convex_corner_straight(tmp_path):
    # G0 after the north side: a straight traverse from (-5, 40) to (0, 45), then the top side
    batch = ngc(tmp_path, "G21 G90 F600\nG0 X-20 Y-20\nG41.1 D10 G1 X0 Y0\nY40\nG0 X40\nG40 G1 X60 Y60\n")
    starts, ends = rows_of(batch, 5)
    assert len(ends) == 2 and batch.rapid[batch.line == 5].all()
    assert np.allclose(ends[0], [0, 45 * MM]) and np.allclose(ends[1], [40 * MM, 45 * MM])


def test_a_nearly_straight_join_adds_no_corner(tmp_path):
    # 0.02 rad to the right (under LinuxCNC's 0.05): no corner arc, the next move starts where
    # the tool is
    text = "G21 G90 F600\nG0 X-20 Y0\nG41.1 D10 G1 X0 Y0\nG1 X100 Y-2\nG40 G1 X100 Y20\n"
    batch = ngc(tmp_path, text)
    assert rows_of(batch, 4)[0].shape[0] == 1


@pytest.mark.parametrize("text, words", [
    ("T1 P1 D3 K2\n", "unknown word"),
    ("P1 D3\n", "needs T"),
    ("T1 D3\nT1 D4\n", "listed twice"),
    ("T1 Dx\n", "not a number"),
])
def test_tool_table_errors_name_the_line(text, words):
    with pytest.raises(ToolTableError, match=words) as caught:
        parse_tool_table(text, "tools.tbl", MM)
    assert "tools.tbl:" in str(caught.value)


@pytest.mark.parametrize("select", ["T3 M6", "M61 Q3"])
def test_the_tool_in_the_spindle_gives_the_diameter(tmp_path, select):
    text = f"G21 G90 F600\n{select}\nG41 G1 X20 Y0\nG40\n"
    batch = ngc(tmp_path, text, machine=tool_machine({3: 10 * MM}))
    assert np.allclose(batch.end[-1, :2], [20 * MM, 5 * MM])


def test_tool_0_compensates_by_nothing(tmp_path):
    # LinuxCNC: no tool in the spindle has diameter 0; the path stays as programmed
    batch = ngc(tmp_path, "G21 G90 F600\nG41 G1 X20 Y0\nY20\nG2 X40 Y20 I10\nG40 G1 X50\n")
    assert np.allclose(batch.end[:, :2][[0, 1, -2]], np.array([[20, 0], [20, 20], [40, 20]]) * MM)


# --- the G18 (ZX) plane: LinuxCNC compensates in its first two axes, Z then X (left seen from +Y)

def in_zx(text):
    """A G17 program written in G18: X words become Z, Y words X, J centre words I and I words K."""
    swapped = text.translate(str.maketrans({"X": "Z", "Y": "X", "I": "K", "J": "I"}))
    return swapped.replace("G21", "G18 G21", 1)


@pytest.mark.parametrize("side", [41, 42])
def test_g18_square_is_the_g17_square_in_z_and_x(tmp_path, side):
    xy = ngc(tmp_path, SQUARE_CW.format(side=side))
    zx = ngc(tmp_path, in_zx(SQUARE_CW.format(side=side)))
    assert np.allclose(zx.end[:, [2, 0]], xy.end[:, [0, 1]]) and np.allclose(zx.end[:, 1], 0.0)
    assert np.array_equal(zx.line, xy.line)


def test_g18_outside_square_profile_corners(tmp_path):
    # the G17 outside profile's corner points with (x, y) read as (z, x): 160 mm + 2 pi 5 mm
    batch = ngc(tmp_path, in_zx(SQUARE_CW.format(side=41)))
    for line, (z, x) in ((5, (40, 45)), (6, (45, 0)), (7, (0, -5)), (8, (-5, 40))):
        assert np.allclose(batch.end[batch.line == line][-1, [2, 0]], np.array([z, x]) * MM)
    keep = np.isin(batch.line, [5, 6, 7, 8])
    length = np.sum(np.hypot(*(batch.end[keep][:, [2, 0]] - batch.start[keep][:, [2, 0]]).T))
    assert length == pytest.approx((160 + 2 * math.pi * 5) * MM, rel=1e-3)


def test_g18_arc_outside_offsets_by_plus_the_tool_radius(tmp_path):
    # G2 in G18 round a boss of radius 20 in the ZX plane (centre words K, I): the tool circle is 25
    text = "G18 G21 G90 F600\nG0 Z40 X-50\nG41.1 D10 G1 Z30 X-20\nZ0\nG2 K0 I20\nG40 G1 Z0 X-40\n"
    batch = ngc(tmp_path, text)
    ends = batch.end[batch.line == 5]
    assert np.allclose(np.hypot(ends[:, 2], ends[:, 0]), 25 * MM) and np.allclose(ends[:, 1], 0.0)


def test_g18_y_moves_wait_with_the_held_move(tmp_path):
    # Y is the G18 plane's normal: a Y-only move happens at the held move's offset end
    text = "G18 G21 G90 F600\nG0 Z-20 X-20\nG41.1 D10 G1 Z0 X0\nX40\nG1 Y-2\nZ40\nG40 G1 Z60 X60\n"
    batch = ngc(tmp_path, text)
    first = batch.end[batch.line == 5][0]
    assert np.allclose(first[[2, 0]], [-5 * MM, 40 * MM]) and first[1] == pytest.approx(-2 * MM)
