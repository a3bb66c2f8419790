"""`motion-control check`: exit codes, the error listing and the JSON summary."""
import json

import pytest
from test_ingest_support import write

from motion_planner.ingest.check import main_check


def test_valid_job_exits_0_with_a_summary(tmp_path, capsys):
    path = write(tmp_path, "G21\nG1 X30 Y40 F600\nM104 S200\nM204 P100\n")
    assert main_check([path]) == 0
    out = capsys.readouterr().out
    assert f"{path}: valid" in out and "path 0.0500 m" in out
    assert "ignored: M204 x1" in out and "skipped: M104 x1" in out


def test_invalid_job_exits_1_and_lists_located_errors(tmp_path, capsys):
    path = write(tmp_path, "G1 X1\nG12\n")
    assert main_check([path]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"{path}:1:1: G1 with no feed rate: set F before the first G1/G2/G3"
    assert out[1] == f"{path}:2:1: unknown G-code G12"
    assert out[2] == f"{path}: INVALID: 2 error(s)"


def test_json_output_is_one_object(tmp_path, capsys):
    path = write(tmp_path, "G1 X10 F600\nG1 X250\n")
    assert main_check([path, "--machine", "corexy_printer", "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is False and report["error_count"] == 1
    assert report["errors"][0] == {"file": path, "line": 2, "column": 4, "word": "X250",
                                   "message": report["errors"][0]["message"]}
    # the refused move still advances the program (no cascade), so the bounds show where it goes
    assert report["bounds_m"] == [[0.0, 0.0, 0.0], [0.25, 0.0, 0.0]]
    assert report["end_position_m"] == [0.25, 0.0, 0.0] and report["move_count"] == 2


def test_homing_option(tmp_path, capsys):
    path = write(tmp_path, "G28\nG1 X1 F100\n")
    assert main_check([path]) == 1
    assert main_check([path, "--homing", "start"]) == 0


@pytest.mark.parametrize("argv, code", [(["--machine", "no_such_machine"], 2),
                                        (["--tolerance", "0"], 2)])
def test_bad_options_exit_2(tmp_path, capsys, argv, code):
    assert main_check([write(tmp_path, "G1 X1 F1\n"), *argv]) == code
    assert "motion-control check:" in capsys.readouterr().err


def test_unreadable_or_unknown_files_exit_1(tmp_path, capsys):
    assert main_check([str(tmp_path / "missing.gcode")]) == 1
    assert main_check([write(tmp_path, "x", name="job.txt")]) == 1
    err = capsys.readouterr().err
    assert "No such file" in err and "unknown job format" in err
