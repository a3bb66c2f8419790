"""The RS274NGC machine state as LinuxCNC keeps it: canned cycles, work offsets, stored
positions, polar words, inverse time, full circles, M70-M73, and no cascade of errors after a
move the machine cannot make. Each program's path length and end point are computed here
independently (the comments give the sums)."""
import math

import numpy as np
import pytest
from test_ingest_support import MM, check, machine, moves, only_error

from motion_planner.ingest.cycles import PECK_CLEARANCE_M


def ngc(tmp_path, text, **options):
    return moves(tmp_path, text, name="job.ngc", **options)


def feed_length(batch):
    return float(np.sum(batch.xyz_length()[~batch.rapid]))


def test_g81_drills_a_grid_with_g99_retracts_to_r(tmp_path):
    # 3 holes at z 0 -> -5 from R 2: each 7 mm of feed; G99 ends each hole at R
    text = "G21 G90 F100\nG0 Z10\nG99 G81 X10 Y10 Z-5 R2\nX20\nX30\nG80\n"
    batch = ngc(tmp_path, text)
    assert feed_length(batch) == pytest.approx(3 * 7 * MM)
    assert np.allclose(batch.end[-1, :3], [30 * MM, 10 * MM, 2 * MM])


def test_g98_returns_to_the_starting_level(tmp_path):
    batch = ngc(tmp_path, "G21 G90 F100\nG0 Z10\nG98 G81 X10 Y10 Z-5 R2\nG80\n")
    assert batch.end[-1, 2] == pytest.approx(10 * MM)


def test_g91_cycle_with_l_repeats_steps_each_hole(tmp_path):
    # G91: R 2 below the start (z 10 -> 8), bottom 5 below R (z 3); 4 holes 10 mm apart in x
    batch = ngc(tmp_path, "G21 F100\nG0 Z10\nG91 G99 G81 X10 Z-5 R-2 L4\nG90 G80\n")
    assert feed_length(batch) == pytest.approx(4 * 5 * MM)
    assert np.allclose(batch.end[-1, :3], [40 * MM, 0, 8 * MM])


def test_g83_pecks_back_to_r_each_time(tmp_path):
    # from R 1 to Z -4 by Q 2: pecks at -1, -3, then -4. Feed: 2, then (clearance + 2),
    # then (clearance + 1) mm
    batch = ngc(tmp_path, "G21 G90 F100\nG0 Z5\nG83 X0 Y0 Z-4 R1 Q2\nG80\n")
    clearance = PECK_CLEARANCE_M
    assert feed_length(batch) == pytest.approx(2 * MM + (clearance + 2 * MM) + (clearance + 1 * MM))
    downs = [end for end, rapid in zip(batch.end[:, 2], batch.rapid) if not rapid]
    assert np.allclose(downs, [-1 * MM, -3 * MM, -4 * MM])


def test_g73_chip_breaking_backs_off_a_little(tmp_path):
    batch = ngc(tmp_path, "G21 G90 F100\nG0 Z5\nG73 X0 Y0 Z-4 R1 Q2\nG80\n")
    rapids_up = batch.end[batch.rapid, 2]
    assert np.isclose(rapids_up, -1 * MM + PECK_CLEARANCE_M).any()
    assert batch.end[-1, 2] == pytest.approx(5 * MM)


def test_g82_and_g89_dwell_at_the_bottom_and_g85_feeds_out(tmp_path):
    batch = ngc(tmp_path, "G21 G90 F100\nG0 Z5\nG82 X0 Y0 Z-3 R1 P0.5\nG89 X5 Z-3 R1 P0.25\nG85 X10 Z-3 R1\nG80\n")
    assert sorted(batch.dwell[batch.dwell > 0]) == [0.25, 0.5]
    # G82: 4 mm feed in; G89: 4 in + 4 out; G85: 4 in + 4 out
    assert feed_length(batch) == pytest.approx(20 * MM)


def test_a_new_cycle_needs_its_r_and_z_again(tmp_path):
    error = only_error(tmp_path, "G21 F100\nG81 X1 Y1 Z-1 R1\nG82 X2 P1\n", name="job.ngc")
    assert (error.line, error.column) == (3, 1) and "needs R and Z" in error.message


def test_a_cycle_needs_r_and_z(tmp_path):
    error = only_error(tmp_path, "G21 F100\nG81 X1 Y1 Z-1\n", name="job.ngc")
    assert (error.line, error.column) == (2, 1) and "needs R" in error.message


def test_work_offsets_g54_to_g59_with_g10_l2_and_l20(tmp_path):
    text = """G21 G90
G10 L2 P2 X100 Y50
G10 L2 P9 X-20
G55 G0 X0 Y0
G59.3 G0 X0 Y0
G54 G0 X5 Y5
G10 L20 P1 X0 Y0
G0 X1 Y1
"""
    batch = ngc(tmp_path, text)
    ends = batch.end[:, :2] / MM
    assert np.allclose(ends, [[100, 50], [-20, 0], [5, 5], [6, 6]])


def test_g53_moves_in_machine_coordinates_for_one_line(tmp_path):
    batch = ngc(tmp_path, "G21 G90\nG10 L2 P1 X100\nG53 G0 X10\nG0 X10\n")
    assert np.allclose(batch.end[:, 0] / MM, [10, 110])


def test_g92_adds_to_the_work_offset(tmp_path):
    batch = ngc(tmp_path, "G21 G90\nG10 L2 P1 X100\nG0 X0\nG92 X50\nG0 X60\nG92.1\nG0 X0\n")
    assert np.allclose(batch.end[:, 0] / MM, [100, 110, 100])


def test_g28_and_g30_go_to_stored_positions(tmp_path):
    text = "G21 G90\nG0 X10 Y10 Z10\nG28.1\nG0 X20 Y0 Z0\nG30.1\nG0 X0\nG28 Z15\nG30\n"
    batch = ngc(tmp_path, text)
    # G28 Z15: through z 15, then z alone to the stored 10; G30: all axes to (20, 0, 0)
    assert np.allclose(batch.end[-3:, :3] / MM, [[0, 0, 15], [0, 0, 10], [20, 0, 0]])


def test_g28_position_parameters_are_in_mm_whatever_the_program_units(tmp_path):
    # LinuxCNC: 5161-5166 are absolute machine coordinates in the machine's native units
    text = "G20 G90\n#5161 = 25.4\n#5162 = 50.8\nG28\nG0 X[#5161]\n"
    batch = ngc(tmp_path, text)
    assert np.allclose(batch.end[0, :2], [25.4 * MM, 50.8 * MM])
    assert batch.end[1, 0] == pytest.approx(25.4 * 25.4 * MM)   # X25.4 in inches


def test_polar_words_drill_a_bolt_circle(tmp_path):
    # LinuxCNC's docs: G81 at @1 ^0, then ^120 and ^240 keep the radius
    batch = ngc(tmp_path, "G21 G90 F100\nG0 Z5\nG81 @10 ^0 Z-1 R1\n^120\n^240\nG80\n")
    bottoms = batch.end[(~batch.rapid) & np.isclose(batch.end[:, 2], -1 * MM), :2] / MM
    angles = sorted(math.degrees(math.atan2(y, x)) % 360 for x, y in bottoms)
    assert np.allclose(angles, [0, 120, 240]) and np.allclose(np.hypot(*bottoms.T), 10)


def test_incremental_polar_words_add_to_the_angle(tmp_path):
    # LinuxCNC's docs ("Polar Square"): G1 @.5 ^90, then G91 ^90 four times -> a square of
    # corners on the circle of radius .5; path .5 + 4 * .5 * sqrt(2)
    text = "G20 F100 G1 @.5 ^90\nG91 ^90\n^90\n^90\n^90\nG90 G0 X0 Y0 M2\n"
    batch = ngc(tmp_path, text)
    inch = 25.4 * MM
    corners = batch.end[:5, :2] / inch
    assert np.allclose(corners, [[0, .5], [-.5, 0], [0, -.5], [.5, 0], [0, .5]], atol=1e-12)
    assert feed_length(batch) == pytest.approx((.5 + 4 * .5 * math.sqrt(2)) * inch)


def test_an_incremental_polar_move_from_the_origin_is_refused(tmp_path):
    error = only_error(tmp_path, "G21 F100 G91\nG1 ^90\n", name="job.ngc")
    assert (error.line, error.column) == (2, 4) and "origin" in error.message


def test_full_circle_without_axis_words(tmp_path):
    # LinuxCNC: G2 I.5 J.5 with no end point is a full circle of radius sqrt(0.5)
    batch = ngc(tmp_path, "G21 G90 F100\nG2 I.5 J.5\n")
    n, radius = len(batch), math.sqrt(0.5) * MM   # n equal chords of the circle
    assert np.sum(batch.xyz_length()) == pytest.approx(2 * n * radius * math.sin(math.pi / n))
    assert np.allclose(batch.end[-1, :3], [0, 0, 0])


def test_inverse_time_feed(tmp_path):
    # G93 F2: the 10 mm move takes 1/2 min -> 20 mm/min; the arc of length pi*5 takes 1/4 min
    batch = ngc(tmp_path, "G21 G90 G93\nG1 X10 F2\nG2 X0 I-5 F4\nG94 F60\nG1 X1\n")
    assert batch.feed[0] == pytest.approx(20 * MM / 60)
    arc = batch.feed[1:-1]
    assert np.allclose(arc, math.pi * 5 * MM * 4 / 60, rtol=1e-3)
    assert batch.feed[-1] == pytest.approx(60 * MM / 60)


def test_inverse_time_needs_f_on_each_line(tmp_path):
    error = only_error(tmp_path, "G21 G93\nG1 X10 F2\nG1 X20\n", name="job.ngc")
    assert error.line == 3 and "inverse time" in error.message


def test_m70_m72_restore_units_and_distance_mode(tmp_path):
    batch = ngc(tmp_path, "G21 G90 F100\nM70\nG20 G91\nG0 X1\nM72\nG0 X1\n")
    assert np.allclose(batch.end[:, 0], [25.4 * MM, 1 * MM])


def test_m73_restores_the_state_when_the_subroutine_returns(tmp_path):
    text = "G21 G90\no1 sub\n  M73\n  G20 G91\n  G0 X1\no1 endsub\no1 call\nG0 X2\n"
    batch = ngc(tmp_path, text)
    assert np.allclose(batch.end[:, 0], [25.4 * MM, 2 * MM])


def test_a_program_outside_the_volume_gives_one_error_per_problem(tmp_path):
    # one rapid 400 mm out, then arcs that are right from where the program is: no cascade
    text = "G21 G90 F600\nG0 X400\nG2 X410 I5\nG3 X400 I-5\nG0 X0\nG1 X10\n"
    result = check(tmp_path, text, name="job.ngc", machine=machine("cartesian_mill"))
    lines = [e.line for e in result.errors]
    assert lines == [2, 3, 4], [str(e) for e in result.errors]


def test_a_program_larger_than_the_machine_says_so_first(tmp_path):
    text = "G21 G90 F600\nG1 X10\nG1 Y10 Z-1\nG1 X-200\nG1 X200\nG1 X0\n"
    result = check(tmp_path, text, name="job.ngc", machine=machine("cartesian_mill"))
    assert "fits no placement on cartesian_mill" in result.errors[0].message
    assert "x 0.4 m > 0.3" in result.errors[0].message


def test_a_program_that_fits_but_is_misplaced_says_how(tmp_path):
    text = "G21 G90 F600\nG1 X140\nG1 X160\n"
    result = check(tmp_path, text, name="job.ngc", machine=machine("cartesian_mill"))
    assert result.error_count == 1 and "extent fits cartesian_mill" in result.errors[0].message


@pytest.mark.parametrize("text, where, message", [
    ("G10 L1 P1 R0.5\n", (1, 5), "tool table edits"),
    ("G10 L2 P10 X1\n", (1, 8), "P1..P9"),
    ("G10 L2 P1 R30 X1\n", (1, 11), "rotated coordinate systems"),
    ("G91 G53 G0 X1\n", (1, 5), "G53 needs G90"),
    ("G53 G2 X1 I1 F10\n", (1, 1), "G0 or G1 only"),
    ("M72\n", (1, 1), "without a state saved"),
    ("G21 F100\nG83 X0 Y0 Z-1 R1\n", (2, 1), "Q (peck depth) > 0"),
    ("G21 F100\nG81 X0 Y0 Z2 R1\n", (2, 1), "above its R level"),
    ("G21 F100\nG81 X0 Y0 Z-1 R1 L1.5\n", (2, 18), "whole number"),
    ("G93 G81 X0 Y0 Z-1 R1 F1\n", (1, 5), "inverse time"),
])
def test_machine_state_errors_are_located(tmp_path, text, where, message):
    error = only_error(tmp_path, text, name="job.ngc")
    assert (error.line, error.column) == where and message in error.message, str(error)


def test_g5_1_quadratic_spline_matches_its_bezier(tmp_path):
    # from (0,0), control (10,10), to (20,0): the apex is (10, 5); chords within the tolerance
    batch = ngc(tmp_path, "G21 G90 F600\nG5.1 X20 Y0 I10 J10\n")
    assert np.allclose(batch.end[-1, :2], [20 * MM, 0])
    assert batch.end[:, 1].max() == pytest.approx(5 * MM, abs=2e-6)
    t = np.linspace(0, 1, 20001)
    curve = np.stack([2 * (1 - t) * t * 10 + t ** 2 * 20, 2 * (1 - t) * t * 10], axis=1) * MM
    exact = float(np.sum(np.linalg.norm(np.diff(curve, axis=0), axis=1)))
    assert np.sum(batch.xyz_length()) == pytest.approx(exact, rel=1e-4)


def test_g5_cubic_spline_continues_smoothly(tmp_path):
    # the second G5 without I J starts along the first one's end tangent: a symmetric S
    batch = ngc(tmp_path, "G21 G90 F600\nG5 X10 Y10 I0 J5 P0 Q-5\nG5 X20 Y20 P0 Q-5\n")
    assert np.allclose(batch.end[-1, :2], [20 * MM, 20 * MM])
    first = batch.line == 2
    assert np.allclose(batch.end[first][-1, :2], [10 * MM, 10 * MM])
    start_of_second = batch.end[~first][0, :2] - [10 * MM, 10 * MM]
    # its first chord heads up, as the first curve ended (a chord of a curving path: nearly)
    assert start_of_second[1] > 0 and abs(start_of_second[0]) < 0.1 * start_of_second[1]


def test_g5_needs_p_and_q(tmp_path):
    error = only_error(tmp_path, "G21 F600\nG5 X1 Y1 I1 J0\n", name="job.ngc")
    assert (error.line, error.column) == (2, 1) and "P and Q" in error.message


def test_a_refused_code_still_moves_the_program_on(tmp_path):
    # a code refused on a line that moves (here G95): it is refused once, and the arcs are
    # judged from where the program put the tool
    text = "G21 G90 F100\nG0 X20 Y10\nG95 G0 X10 Y5\nG3 X10 Y5 I0 J-5\n"
    result = check(tmp_path, text, name="job.ngc")
    assert [(e.line, e.word) for e in result.errors] == [(3, "G95")]
    assert result.end_position_m[:2] == pytest.approx([10 * MM, 5 * MM])
