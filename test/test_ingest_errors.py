"""Every kind of bad input is a located error (file, line, column, word), all are reported, and
a job holding any of them does not run."""
import pytest
from test_ingest_support import check, located, machine, only_error, write

from motion_planner import ingest


@pytest.mark.parametrize("text, where, message", [
    ("G1 X1 F100\nG1 X1.5.2\n", (2, 4, "X1.5.2"), "malformed number"),
    ("G1 X F100\n", (1, 4, "X"), "X word without a number"),
    ("G1 X1 X2 F100\n", (1, 7, "X2"), "X word repeated"),
    ("G0 G1 X1\n", (1, 4, "G1"), "one modal group"),
    ("G1 F100\nG2 X10 Y0\n", (2, 1, "G2"), "without a centre"),
    ("G1 F100\nG2 X10 R4\n", (2, 8, "R4"), "too small to reach"),
    ("G1 F100\nG2 X10 I4 J0\n", (2, 8, "I4"), "differs from radius to start"),
    ("G1 F100\nG2 X10 I5 R5\n", (2, 11, "R5"), "R and I/J/K"),
    ("G1 F100\nG2 X10 I5 K1\n", (2, 11, "K1"), "not in the G17 plane"),
    ("G1 F100\nG2 X0 R5\n", (2, 7, "R5"), "ends where it starts"),
    ("G1 F100\nG2 R5\n", (2, 1, "G2"), "without axis words"),
    ("G1 F100\nG2 X1 I1 P1.5\n", (2, 10, "P1.5"), "whole number"),
    ("G12 X1\n", (1, 1, "G12"), "unknown G-code"),
    ("G1.25 X1\n", (1, 1, "G1.25"), "unknown G-code"),
    ("M5000.55\n", (1, 1, "M5000.55"), "unknown M-code"),
    ("G41 D1\n", (1, 1, "G41"), "cutter radius compensation"),
    ("G55\n", (1, 1, "G55"), "other than G54"),
    ("G59.3\n", (1, 1, "G59.3"), "other than G54"),
    ("G28\n", (1, 1, "G28"), "G28 (home) is refused"),
    ("G29\n", (1, 1, "G29"), "G29 (bed probing) is refused"),
    ("G30\n", (1, 1, "G30"), "G30"),
    ("G81 X1 Y1 Z-1 R1\n", (1, 1, "G81"), "canned cycles"),
    ("G53 G0 X1\n", (1, 1, "G53"), "machine coordinates"),
    ("G93\n", (1, 1, "G93"), "inverse-time"),
    ("M98 P100\n", (1, 1, "M98"), "subprogram"),
    ("G1 A10 F100\n", (1, 4, "A10"), "axis A is unsupported"),
    ("X1\n", (1, 1, "X1"), "without a motion mode"),
    ("G80 X1\n", (1, 5, "X1"), "without a motion mode"),
    ("G92 G1 X1 F10\n", (1, 5, "G1"), "both claim the axis words"),
    ("G92\n", (1, 1, "G92"), "needs at least one axis word"),
    ("G1 X1 I1 F100\n", (1, 7, "I1"), "nothing on the line to use it"),
    ("G0 X1 P5\n", (1, 7, "P5"), "nothing on the line to use it"),
    ("G1 X1 F0\n", (1, 7, "F0"), "must be > 0"),
    ("G1 X1 F-20\n", (1, 7, "F-20"), "must be > 0"),
    ("G1 X1\n", (1, 1, "G1"), "no feed rate"),
    ("G0 X1\nG2 X2 I1\n", (2, 1, "G2"), "no feed rate"),
    ("G1 F100\nG4 P-1\n", (2, 4, "P-1"), "dwell"),
    ("G1 X1 F100 N5\n", (1, 12, "N5"), "N (line number) must begin"),
    ("/G1 X1 F100\n", (1, 1, "/"), "block delete"),
    ("G1 X1 F100*99\n", (1, 11, "*99"), "bad checksum"),
    ("G1 X1 F1\n\x00\x01\x02\n", (2, 1, "\\x00"), "non-text byte 0x00"),
    (b"G1 X1 \xff F100\n", (1, 7, "\udcff"), "non-text byte 0xff"),
    ("G1 X1 F100\nGET_POSITION\n", (2, 1, "GET_POSITION"), "unknown command"),
    ("M83\nG1 X1 E1e2 F100\n", (2, 7, "E1e2"), "exponent"),
])
def test_bad_input_is_a_located_error(tmp_path, text, where, message):
    error = only_error(tmp_path, text)
    assert located(error) == where
    assert message in error.message
    assert error.file == str(tmp_path / "job.gcode")
    assert str(error) == f"{error.file}:{where[0]}:{where[1]}: {error.message}"


def test_g28_cannot_home_e(tmp_path):
    assert located(only_error(tmp_path, "G28 X E1\n", homing="start")) == (1, 7, "E1")


def test_g4_without_p_is_an_error_in_linuxcnc_files(tmp_path):
    assert located(only_error(tmp_path, "G4\n", name="job.ngc")) == (1, 1, "G4")


def test_m48_moves_on_a_reprap_printer_only(tmp_path):
    assert "probe repeatability" in only_error(tmp_path, "M48\n").message
    assert check(tmp_path, "M48\n", name="job.ngc").ok


def test_e_on_a_machine_without_an_e_axis(tmp_path):
    error = only_error(tmp_path, "G1 X1 E2 F100\n", name="job.ngc", machine=machine("cartesian_mill"))
    assert located(error) == (1, 7, "E2") and "cartesian_mill" in error.message


def test_a_move_outside_the_work_volume_names_the_axis_word(tmp_path):
    error = only_error(tmp_path, "G1 X10 F600\nG1 X10 Y250\n", machine=machine("corexy_printer"))
    assert located(error) == (2, 8, "Y250") and "y = 0.25 m" in error.message


def test_a_relative_move_outside_the_work_volume(tmp_path):
    error = only_error(tmp_path, "G91\nG1 F600 Z-1\n", machine=machine("corexy_printer"))
    assert located(error) == (2, 9, "Z-1")


def test_an_arc_bulging_out_of_the_work_volume_is_refused(tmp_path):
    error = only_error(tmp_path, "G1 X10 Y1 F600\nG3 X20 Y1 I5 J0\n", machine=machine("corexy_printer"))
    assert located(error) == (2, 1, "G3") and "y = " in error.message


def test_all_errors_are_reported_not_only_the_first(tmp_path):
    result = check(tmp_path, "G1 X1\nG12\nG1 X1 X2 F1\nG1 F100\nG2 X1\nM125\n")
    assert [e.line for e in result.errors] == [1, 2, 3, 5, 6]
    assert result.error_count == 5 and not result.ok


def test_errors_are_capped_with_a_count_of_the_rest(tmp_path):
    result = check(tmp_path, "G12\n" * 30, max_errors=10)
    assert len(result.errors) == 10 and result.error_count == 30
    error = ingest.JobError(result.errors, result.error_count)
    assert str(error).endswith("... 20 more")


def test_a_job_with_an_error_does_not_run(tmp_path):
    path = write(tmp_path, "G1 X1 F100\n" * 10 + "G12\n" + "G1 X2\n" * 10)
    with pytest.raises(ingest.JobError) as raised:
        list(ingest.iter_moves(path))
    assert [located(e) for e in raised.value.errors] == [(11, 1, "G12")]


def test_no_batch_at_or_after_an_error_is_handed_out(tmp_path):
    text = "G1 F100\n" + "".join(f"G1 X{i}\n" for i in range(1, 30)) + "G1 X1 F0\n"
    path = write(tmp_path, text)
    handed = []
    with pytest.raises(ingest.JobError):
        for batch in ingest.iter_moves(path, None, ingest.IngestOptions(batch_size=8)):
            handed.append(batch)
    assert sum(len(b) for b in handed) == 24 and max(b.line.max() for b in handed) < 31


def test_unknown_extension_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown job format '.txt'"):
        ingest.validate_job(write(tmp_path, "G1 X1\n", name="job.txt"))


def test_a_line_too_long_is_refused_without_being_held(tmp_path):
    result = check(tmp_path, "G1 X1 F100\n" + "G1 X1" + " " * 70000 + "Y2\nG1 X2\n")
    assert [(e.line, e.column) for e in result.errors] == [(2, 65536)]
    assert result.line_count == 3
