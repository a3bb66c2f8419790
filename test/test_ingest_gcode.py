"""The G-code interpreter's modal state: units, distance modes, offsets, E, feeds, stops."""
import numpy as np
import pytest
from test_ingest_support import (MM, assert_contiguous, check, machine, machine_starting_at, moves)

from motion_planner import ingest
from motion_planner.ingest import gcode

INCH = 0.0254


def ends(batch, columns=slice(0, 4)):
    return batch.end[:, columns].tolist()


def test_millimetres_and_per_minute_feeds_become_metres_and_m_s(tmp_path):
    batch = moves(tmp_path, "G21 G90\nG1 X10 Y20 Z5 F600\n")
    assert np.allclose(batch.end[0], [10 * MM, 20 * MM, 5 * MM, 0.0])
    assert batch.feed[0] == pytest.approx(0.01)


def test_inches_and_inches_per_minute(tmp_path):
    batch = moves(tmp_path, "G20\nG1 X1 Y-2 F10\n", name="job.ngc")
    assert np.allclose(batch.end[0, :2], [INCH, -2 * INCH])
    assert batch.feed[0] == pytest.approx(10 * INCH / 60)


def test_a_feed_number_is_read_in_the_units_of_the_move(tmp_path):
    batch = moves(tmp_path, "G21 F60\nG20\nG1 X1\n", name="job.ngc")
    assert batch.feed[0] == pytest.approx(60 * INCH / 60)


def test_units_change_mid_program_keeps_the_position(tmp_path):
    batch = moves(tmp_path, "G21 G1 X25.4 F100\nG20 G91\nG1 X1\n")
    assert np.allclose(batch.end[:, 0], [25.4 * MM, 2 * INCH])


def test_relative_and_absolute_distance(tmp_path):
    batch = moves(tmp_path, "G1 X10 F100\nG91\nG1 X5 Y5\nG1 X5\nG90\nG1 X0\n")
    assert np.allclose(np.array(ends(batch, slice(0, 2))) / MM, [[10, 0], [15, 5], [20, 5], [0, 5]])


def test_rapids_have_infinite_feed_and_the_flag(tmp_path):
    batch = moves(tmp_path, "G0 X1\nG1 X2 F60\n")
    assert batch.rapid.tolist() == [True, False]
    assert np.isinf(batch.feed[0]) and batch.feed[1] == pytest.approx(0.001)


def test_modal_motion_continues_on_lines_of_axis_words(tmp_path):
    batch = moves(tmp_path, "G1 F100 X1\nY2\nX3 Y3\nG0 Z1\nX0\n")
    assert batch.rapid.tolist() == [False, False, False, True, True]
    assert np.allclose(np.array(ends(batch, slice(0, 3))) / MM, [[1, 0, 0], [1, 2, 0], [3, 3, 0],
                                                                [3, 3, 1], [0, 3, 1]])


def test_feed_only_and_same_point_lines_make_no_move(tmp_path):
    batch = moves(tmp_path, "G1 X1 F100\nG1 F200\nG1 X1\nG1 X2\n")
    assert batch.line.tolist() == [1, 4]
    assert batch.feed[1] == pytest.approx(200 * MM / 60)


def test_g92_shifts_program_coordinates_and_moves_stay_contiguous(tmp_path):
    batch = moves(tmp_path, "G1 X10 F100\nG92 X0\nG1 X5\nG92.1\nG1 X1\n")
    assert np.allclose(batch.end[:, 0] / MM, [10, 15, 1])
    assert_contiguous(batch, start=[0, 0, 0, 0])


def test_g92_e0_resets_the_e_count_not_the_extruder(tmp_path):
    batch = moves(tmp_path, "M82\nG1 X1 E10 F100\nG92 E0\nG1 X2 E5\n")
    assert np.allclose(batch.end[:, 3] / MM, [10, 15])
    assert_contiguous(batch)


def test_m83_and_g91_make_e_relative(tmp_path):
    batch = moves(tmp_path, "M83\nG1 X1 E1 F100\nG1 X2 E1\nM82\nG1 X3 E5\nG91\nG1 X1 E1\n")
    assert np.allclose(batch.end[:, 3] / MM, [1, 2, 5, 6])


def test_e_only_moves_are_moves(tmp_path):
    batch = moves(tmp_path, "M83\nG1 E-0.8 F1800\nG1 E0.8\n")
    assert np.allclose(batch.end[:, 3] / MM, [-0.8, 0.0]) and np.all(batch.xyz_length() == 0)


def test_start_position_is_the_machine_start(tmp_path):
    printer = machine_starting_at("corexy_printer", [0.1, 0.05, 0.01, 0.002])
    batch = moves(tmp_path, "G91\nG1 X1 E1 F100\n", machine=printer)
    assert np.allclose(batch.start[0], [0.1, 0.05, 0.01, 0.002])
    assert np.allclose(batch.end[0], [0.101, 0.05, 0.01, 0.003])


def test_a_machine_without_e_keeps_the_e_column_at_zero(tmp_path):
    batch = moves(tmp_path, "G1 X1 Y1 F100\n", name="job.ngc", machine=machine("cartesian_mill"))
    assert np.all(batch.start[:, 3] == 0) and np.all(batch.end[:, 3] == 0)


@pytest.mark.parametrize("name, text, dwell", [
    ("job.gcode", "G4 P250", 0.25), ("job.gcode", "G4 S2", 2.0), ("job.gcode", "G4", 0.0),
    ("job.ngc", "G4 P1.5", 1.5), ("job.gcode", "M400", 0.0), ("job.ngc", "M0", 0.0),
    ("job.ngc", "M1", 0.0)])
def test_dwells_and_pauses_are_stop_rows(tmp_path, name, text, dwell):
    batch = moves(tmp_path, f"G1 X1 F100\n{text}\nG1 X2\n", name=name)
    assert batch.stops().tolist() == [False, True, False]
    assert np.array_equal(batch.start[1], batch.end[1]) and batch.dwell[1] == pytest.approx(dwell)
    assert batch.line[1] == 2 and not batch.rapid[1]


def test_a_pause_after_an_arc_on_one_line_comes_after_the_arc(tmp_path):
    batch = moves(tmp_path, "G1 F100\nG2 X2 I1 M0\nG1 X0\n", name="job.ngc")
    assert batch.stops().tolist().index(True) == len(batch) - 2
    assert np.allclose(batch.end[-2, :2], [2 * MM, 0])


def test_m2_ends_the_program_and_nothing_after_it_is_read(tmp_path):
    result = check(tmp_path, "G1 X1 F100\nM2\nthis is not G-code\n", name="job.ngc")
    assert result.ok and result.line_count == 2 and result.move_count == 1


def test_percent_lines_delimit_the_program(tmp_path):
    result = check(tmp_path, "%\nG1 X1 F100\n%\ngarbage\n", name="job.tap")
    assert result.ok and result.move_count == 1 and result.line_count == 3


def test_line_numbers_are_accepted(tmp_path):
    batch = moves(tmp_path, "n0080 G90 M9\nn0090 G43 H1 g20\nn0140 F16.0 S3500 M3\nn0160 G1 X1\n",
                  name="job.ngc")
    assert np.allclose(batch.end[0, 0], INCH)


def test_ignored_and_skipped_codes_are_counted(tmp_path):
    text = ("M201 X1000\nM203 X500\nM204 P1500\nM204 S300\nM205 X10\nG64 P0.01\nG61\nG43 H1\nG49\n"
            "M104 S200\nM106 S255\nM106\nT0\nS1000 M3\nM5\nM6 T2\nM862.3 P \"MINI\"\nM73 P5 R1\n")
    result = check(tmp_path, text)
    assert result.ok
    assert result.ignored == {"G43": 1, "G49": 1, "G61": 1, "G64": 1,
                              "M201": 1, "M203": 1, "M204": 2, "M205": 1}
    assert result.skipped == {"M104": 1, "M106": 2, "M3": 1, "M5": 1, "M6": 1, "M73": 1,
                              "M862.3": 1, "S": 1, "T": 2}
    assert result.move_count == 0


def test_limit_settings_do_not_move_the_machine(tmp_path):
    result = check(tmp_path, "M201 X1000 Y1000 Z500 E5000\nM92 X80 Y80\n")
    assert result.ok and result.move_count == 0 and result.path_length_m == 0


def test_homing_to_the_start_position(tmp_path):
    printer = machine_starting_at("corexy_printer", [0.01, 0.02, 0.0, 0.0])
    batch = moves(tmp_path, "G1 X50 Y50 Z5 F600\nG92 X0\nG28 X\nG1 X1\nG28\nG29\n",
                  machine=printer, homing="start")
    assert np.allclose(batch.end[1, :3], [0.01, 0.05, 0.005]) and batch.rapid[1]
    assert batch.stops()[2]
    assert np.allclose(batch.end[3, 0], 0.001), "G28 cleared the G92 offset of x"
    assert np.allclose(batch.end[4, :3], [0.01, 0.02, 0.0])


def test_g29_is_skipped_when_homing_to_start(tmp_path):
    result = check(tmp_path, "G28\nG29\n", homing="start")
    assert result.ok and result.skipped == {"G29": 1}


def test_default_state_ignores_accepted_modal_codes(tmp_path):
    result = check(tmp_path, "G17 G21 G40 G49 G54 G80 G90 G94\nG1 X1 F10\n", name="job.ngc")
    assert result.ok and result.move_count == 1


def test_batches_are_at_most_batch_size_and_contiguous(tmp_path):
    text = "G1 F600\n" + "".join(f"G1 X{i % 7} Y{i % 5}\n" for i in range(1, 60))
    path = tmp_path / "job.gcode"
    path.write_text(text)
    batches = list(ingest.iter_moves(str(path), None, ingest.IngestOptions(batch_size=7)))
    assert [len(b) for b in batches] == [7] * 8 + [3]
    whole = batches[0]
    for batch in batches[1:]:
        assert np.array_equal(batch.start[0], whole.end[-1])
        whole = whole.concatenate(batch)
    assert whole.line.tolist() == list(range(2, 61))


def test_effort_scales_come_from_the_options(tmp_path):
    batch = moves(tmp_path, "G1 X1 F100\n", current_scale=0.5, didt_scale=0.25)
    assert batch.current_scale[0] == pytest.approx(0.5) and batch.didt_scale[0] == pytest.approx(0.25)


FAST_AND_GENERAL = """G21
M83
G92 E0
G1 X10 Y10 F1200
G1 X20 Y10.5 E1.25
G1 E-.8 F1800
G0 X30 Y30
G1 Z.2 F720
G1 X-5 Y.5 Z0 E.00901
G91
G1 X1 Y-1 E0.1
G90
G20
G1 X1 Y1
G1 X1.000 Y1.000
"""


def test_fast_path_and_general_path_agree(tmp_path, monkeypatch):
    fast = moves(tmp_path, FAST_AND_GENERAL)
    monkeypatch.setattr(gcode, "FAST", gcode.re.compile(r"(?!)"))
    monkeypatch.setattr(gcode, "FAST_M", gcode.re.compile(r"(?!)"))
    general = moves(tmp_path, FAST_AND_GENERAL)
    for a, b in zip(fast.fields(), general.fields()):
        assert np.array_equal(a, b)
