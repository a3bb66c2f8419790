"""G33 (spindle-synchronised motion) and G33.1 (rigid tapping) in LinuxCNC files: straight feed
moves at the nominal feed S * K, warned about in the check summary, refused where LinuxCNC
refuses them. Feeds, lengths and end points are worked out by hand in the comments."""
import dataclasses
import math
import os

import numpy as np
import pytest
from test_ingest_support import MM, REPO, check, located, machine, moves, only_error

from machine_models.tool_table import read_tool_table
from motion_planner import ingest

INCH = 0.0254


def ngc(tmp_path, text, **options):
    return moves(tmp_path, text, name="job.ngc", **options)


def feed_rows(batch):
    """The moving feed rows (neither rapids nor zero-length stop rows)."""
    length = batch.xyz_length()
    return (~batch.rapid) & (length > 0)


def stop_rows(batch):
    return np.isinf(batch.feed) & ~batch.rapid & (batch.xyz_length() == 0)


def test_g33_feeds_at_s_times_k_to_its_end_point(tmp_path):
    # S500 rpm * K1.5 mm/rev = 750 mm/min = 12.5 mm/s along the 15 mm move in z
    batch = ngc(tmp_path, "G21 G90\nG0 X10 Z5\nS500 M3\nG33 Z-10 K1.5\nG0 X20\nM5\nM2\n")
    sync = feed_rows(batch)
    assert sync.sum() == 1
    assert batch.feed[sync][0] == pytest.approx(500 * 1.5 * MM / 60)
    assert batch.xyz_length()[sync][0] == pytest.approx(15 * MM)
    assert np.allclose(batch.end[sync][0, :3], [10 * MM, 0, -10 * MM])
    assert np.allclose(batch.end[-1, :3], [20 * MM, 0, -10 * MM])


def test_g33_taper_follows_the_drive_line_in_inches_and_m4(tmp_path):
    # tapered: from (0.5, 0, 0.1) in to (0.45, 0, -0.9) in; K along that line.
    # S400 * K0.05 in/rev = 20 in/min; length sqrt(0.05**2 + 1**2) in
    batch = ngc(tmp_path, "G20 G90\nG0 X0.5 Z0.1\nS400 M4\nG33 X0.45 Z-0.9 K0.05\n")
    sync = feed_rows(batch)
    assert batch.feed[sync][0] == pytest.approx(20 * INCH / 60)
    assert batch.xyz_length()[sync][0] == pytest.approx(math.hypot(0.05, 1.0) * INCH)
    assert np.allclose(batch.end[-1, :3], [0.45 * INCH, 0, -0.9 * INCH])


def test_g33_is_modal_and_g91_counts_from_the_current_point(tmp_path):
    # two passes of -5 mm each at S600 * K1 = 600 mm/min = 10 mm/s
    batch = ngc(tmp_path, "G21 G91\nS600 M3\nG33 Z-5 K1\nZ-5 K1\n")
    sync = feed_rows(batch)
    assert np.allclose(batch.feed[sync], 10 * MM)
    assert batch.xyz_length()[sync].sum() == pytest.approx(10 * MM)
    assert batch.end[-1, 2] == pytest.approx(-10 * MM)


def test_g33_1_taps_in_rests_and_comes_back_out(tmp_path):
    # S200 rpm * K0.05 in = 10 in/min; in 1.2 in (0.25 -> -0.95), rest, out 1.2 in, rest;
    # ends where it started
    text = "G20 G90\nG0 X1 Y-7 Z0.25\nS200 M3\nG33.1 Z-0.95 K0.05\nM2\n"
    batch = ngc(tmp_path, text)
    sync = feed_rows(batch)
    assert np.allclose(batch.feed[sync], 10 * INCH / 60)
    assert batch.xyz_length()[sync].sum() == pytest.approx(2 * 1.2 * INCH)
    assert np.allclose(batch.end[sync][:, 2], [-0.95 * INCH, 0.25 * INCH])
    bottom = int(np.flatnonzero(sync)[0])
    assert stop_rows(batch)[bottom + 1]   # comes to rest at the bottom while the spindle reverses
    assert np.allclose(batch.end[-1, :3], [1 * INCH, -7 * INCH, 0.25 * INCH])


def test_g33_1_i_speeds_up_the_way_out_and_i_below_one_counts_as_one(tmp_path):
    # S300 * K1 = 300 mm/min in; out at I2 times that; I0.5 is taken as 1
    batch = ngc(tmp_path, "G21 G90\nG0 Z2\nS300 M3\nG33.1 Z-8 K1 I2\nG33.1 Z-8 K1 I0.5\n")
    sync = feed_rows(batch)
    assert np.allclose(batch.feed[sync] * 60 / MM, [300, 600, 300, 300])
    assert batch.xyz_length()[sync].sum() == pytest.approx(4 * 10 * MM)
    assert batch.end[-1, 2] == pytest.approx(2 * MM)


def test_g33_1_off_the_z_axis_goes_there_and_back_as_linuxcnc(tmp_path):
    # LinuxCNC runs a G33.1 with other coordinates as a coordinated move there and back
    batch = ngc(tmp_path, "G21 G90\nS100 M3\nG33.1 X3 Z-4 K1\n")
    sync = feed_rows(batch)
    assert batch.xyz_length()[sync].sum() == pytest.approx(2 * 5 * MM)
    assert np.allclose(batch.end[-1, :3], [0, 0, 0])


def test_the_check_summary_warns_once_per_code_naming_the_first_line(tmp_path):
    text = "G21\nS500 M3\nG33 Z-5 K1\nG33 Z-10 K1\nG33.1 Z-12 K1\n"
    result = check(tmp_path, text, name="job.ngc")
    assert result.ok
    assert [(w.line, w.word) for w in result.warnings] == [(3, "G33"), (5, "G33.1")]
    assert "nominal spindle speed" in result.warnings[0].message
    assert "500" in result.warnings[0].message   # 500 rpm * 1 mm = 500 mm/min
    assert not result.warned   # nothing was skipped


@pytest.mark.parametrize("text, where, reason", [
    ("G21\nG33 Z-5 K1\n", (2, 1, "G33"), "spindle stopped"),
    ("G21\nS500 M3\nM5\nG33 Z-5 K1\n", (4, 1, "G33"), "spindle stopped"),
    ("G21\nM3\nG33.1 Z-5 K1\n", (3, 1, "G33.1"), "no spindle speed"),
    ("G21\nS0 M3\nG33 Z-5 K1\n", (3, 1, "G33"), "S must be > 0"),
    ("G21\nS500 M3\nG33 Z-5\n", (3, 1, "G33"), "needs K"),
    ("G21\nS500 M3\nG33 Z-5 K1\nZ-6\n", (4, 1, "Z-6"), "needs K"),
    ("G21\nS500 M3\nG33 Z-5 K0\n", (3, 1, "G33"), "K (distance per spindle revolution) > 0"),
    ("G21\nS500 M3\nG33 Z-5 K1 F100\n", (3, 12, "F100"), "F with G33"),
    ("G21\nS500 M3\nG33 K1\n", (3, 1, "G33"), "at least one axis word"),
    ("G21 G93\nS500 M3\nG33 Z-5 K1\n", (3, 1, "G33"), "inverse time (G93)"),
    ("G21\nS500 M3\nG33 Z-5 K1 I2\n", (3, 12, "I2"), "nothing on the line to use it"),
    ("G21\nS500 M3\nG41.1 D2\nG1 X5 F100\nG33.1 Z-5 K1\n", (5, 1, "G33.1"), "cutter compensation"),
])
def test_refusals_are_located(tmp_path, text, where, reason):
    error = only_error(tmp_path, text, name="job.ngc")
    assert located(error) == where
    assert reason in error.message


def test_a_refused_g33_still_advances_the_position(tmp_path):
    # no cascade: the G0 after a refused G33 is judged from the G33's end point
    result = check(tmp_path, "G21\nG33 Z-5 K1\nG91 G0 Z-1\n", name="job.ngc")
    assert result.error_count == 1
    assert result.end_position_m[2] == pytest.approx(-6 * MM)


def test_g33_in_a_reprap_file_is_refused_as_marlins_delta_calibration(tmp_path):
    error = only_error(tmp_path, "G33\n", name="job.gcode")
    assert "delta calibration" in error.message


def test_a_threading_loop_with_parameters(tmp_path):
    # threading.ngc's pattern: three passes down 0.1 in per pass in x, each a G33 in z of
    # 0.6 in at S400 * K0.05 = 20 in/min, then a synchronised 45 degree exit
    text = """G20 G90
S400 M3
F20
#1 = 0
o100 while [#1 LT 3]
G0 X[0.3 - #1 * 0.01] Z0.8
G33 Z0.2 K0.05
G33 X[0.4 - #1 * 0.01] Z0.1 K[SQRT[2] * 0.05]
G0 X0.5
#1 = [#1 + 1]
o100 endwhile
M2
"""
    batch = ngc(tmp_path, text)
    sync = feed_rows(batch)
    assert sync.sum() == 6
    assert np.allclose(batch.feed[sync][0::2], 20 * INCH / 60)
    assert np.allclose(batch.feed[sync][1::2], math.sqrt(2) * 20 * INCH / 60)
    assert batch.xyz_length()[sync].sum() == pytest.approx(3 * (0.6 + math.hypot(0.1, 0.1)) * INCH)
    assert np.allclose(batch.end[-1, :3], [0.5 * INCH, 0, 0.1 * INCH])


def test_the_warning_inside_a_loop_says_which_pass(tmp_path):
    text = "G21\nS500 M3\n#1 = 0\no7 while [#1 LT 2]\nG33 Z[-1 - #1] K1\n#1 = [#1 + 1]\no7 endwhile\n"
    result = check(tmp_path, text, name="job.ngc")
    assert result.ok and len(result.warnings) == 1
    assert result.warnings[0].line == 5 and "pass 1 of o7" in result.warnings[0].message


NC_FILES = os.environ.get("LINUXCNC_NC_FILES")   # a directory of LinuxCNC's nc_files/ (see the report)


@pytest.mark.skipif(not NC_FILES, reason="set LINUXCNC_NC_FILES to LinuxCNC's nc_files/ directory")
@pytest.mark.parametrize("name, warned", [("threading.ngc", [(36, "G33")]), ("mmount.ngc", [(314, "G33.1")])])
def test_linuxcnc_threading_and_tapping_programs_check_clean(name, warned):
    # as benchmarks/bench_ingest.py --corpus checks them: a 20 m cube mill with their tool table
    mill = machine("cartesian_mill")
    tools = read_tool_table(str(REPO / "benchmarks" / "nc_files_tools.tbl"), "inch")
    big = dataclasses.replace(mill, workspace_min_m=np.full(3, -10.0), workspace_max_m=np.full(3, 10.0),
                              gcode=dataclasses.replace(mill.gcode, tool_diameters_m=tools))
    result = ingest.validate_job(os.path.join(NC_FILES, name), big)
    assert result.ok, [str(e) for e in result.errors]
    assert [(w.line, w.word.upper()) for w in result.warnings] == warned


def test_a_g33_1_refused_under_cutter_compensation_stays_where_it_started(tmp_path):
    result = check(tmp_path, "G21\nS500 M3\nG41.1 D2\nG1 X5 F100\nG33.1 Z-5 K1\nG40\nG0 X20\n", name="job.ngc")
    assert result.error_count == 1
    assert result.end_position_m[2] == pytest.approx(0.0)
