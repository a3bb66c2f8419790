"""o<name> call of a subroutine in its own file name.ngc (LinuxCNC's find_ngc_file): the
program's folder first, then machine.gcode.subroutine_path; errors name the file, line and
column and the call site."""
import dataclasses

import numpy as np
import pytest
from test_ingest_support import MM, check, machine, moves, only_error

from machine_models.config import ConfigError, load_machine

MAIN = "G21 G90 F600\nG0 X0 Y0\no<square> call [10]\nG0 X0 Y0\nM2\n"
SQUARE = "(a square of side #1 from where the tool is)\no<square> sub\nG91 G1 X#1\nY#1\nX-#1\nY-#1\nG90\no<square> endsub\n"


def test_a_subroutine_in_its_own_file_runs_with_its_arguments(tmp_path):
    (tmp_path / "square.ngc").write_text(SQUARE)
    batch = moves(tmp_path, MAIN, name="job.ngc")
    corners = np.array([[10, 0], [10, 10], [0, 10], [0, 0]]) * MM
    assert np.allclose(batch.end[batch.line == 3][:, :2], corners)
    assert set(batch.line.tolist()) == {3}   # the moves carry the main program's call line


def test_the_file_name_is_the_label_in_lower_case(tmp_path):
    (tmp_path / "square.ngc").write_text(SQUARE.replace("o<square>", "O<Square>"))
    batch = moves(tmp_path, MAIN.replace("o<square>", "o<SQUARE>"), name="job.ngc")
    assert np.count_nonzero(batch.line == 3) == 4


def test_lines_outside_the_sub_in_its_file_do_not_run(tmp_path):
    (tmp_path / "square.ngc").write_text("G0 X50\n" + SQUARE + "G0 Y50\nM2\n")
    batch = moves(tmp_path, MAIN.replace("G0 X0 Y0\nM2", "G0 X5 Y5\nM2"), name="job.ngc")
    assert batch.end[:-1, :2].max() == pytest.approx(10 * MM)
    assert batch.line[-1] == 4   # M2 of the subroutine file did not end the program


def test_a_subroutine_file_calls_another(tmp_path):
    (tmp_path / "square.ngc").write_text(SQUARE)
    (tmp_path / "two.ngc").write_text("o<two> sub\no<square> call [#1]\no<square> call [#1 * 2]\no<two> endsub\n")
    batch = moves(tmp_path, MAIN.replace("o<square> call [10]", "o<two> call [5]"), name="job.ngc")
    assert np.count_nonzero(batch.line == 3) == 8
    assert batch.end[:, 0].max() == pytest.approx(10 * MM)


def with_subroutine_path(folders):
    mill = machine("cartesian_mill")
    return dataclasses.replace(mill, gcode=dataclasses.replace(mill.gcode, subroutine_path=tuple(folders)))


def test_the_subroutine_path_is_searched_after_the_programs_folder(tmp_path):
    library = tmp_path / "library"
    library.mkdir()
    (library / "square.ngc").write_text(SQUARE)
    mill = with_subroutine_path([str(library)])
    assert np.count_nonzero(moves(tmp_path, MAIN, name="job.ngc", machine=mill).line == 3) == 4
    (tmp_path / "square.ngc").write_text(SQUARE.replace("Y#1\nX-#1\nY-#1\n", "X-#1\n"))   # two moves
    assert np.count_nonzero(moves(tmp_path, MAIN, name="job.ngc", machine=mill).line == 3) == 2


def test_an_error_in_a_subroutine_file_names_that_file_and_the_call(tmp_path):
    (tmp_path / "square.ngc").write_text(SQUARE.replace("Y#1\n", "Y#1 Q\n"))
    error = only_error(tmp_path, MAIN, name="job.ngc")
    assert error.file == str(tmp_path / "square.ngc") and error.line == 4
    assert "called from line 3" in error.message


def test_a_nested_call_site_in_a_subroutine_file_is_named_by_file_and_line(tmp_path):
    (tmp_path / "square.ngc").write_text("o<square> sub\nG1 X[1 / 0]\no<square> endsub\n")
    (tmp_path / "two.ngc").write_text("o<two> sub\no<square> call\no<two> endsub\n")
    error = only_error(tmp_path, MAIN.replace("o<square> call [10]", "o<two> call"), name="job.ngc")
    assert (error.file, error.line) == (str(tmp_path / "square.ngc"), 2)
    assert "in o<square> called from two.ngc:2; in o<two> called from line 3" in error.message


def test_a_missing_subroutine_file_is_refused_at_the_call(tmp_path):
    error = only_error(tmp_path, MAIN, name="job.ngc")
    assert (error.line, error.column) == (3, 1)
    assert "square.ngc" in error.message and str(tmp_path) in error.message


def test_a_file_that_does_not_define_the_subroutine_is_refused_at_the_call(tmp_path):
    (tmp_path / "square.ngc").write_text("o<other> sub\nG1 X1\no<other> endsub\n")
    error = only_error(tmp_path, MAIN, name="job.ngc")
    assert (error.line, error.column) == (3, 1) and "does not define" in error.message


def test_callsub_is_refused_as_linuxcnc_refuses_it(tmp_path):
    # LinuxCNC reads "call" and then stops at "sub": "Unexpected character after O-word"
    (tmp_path / "square.ngc").write_text(SQUARE)
    error = only_error(tmp_path, MAIN.replace("call [10]", "callsub"), name="job.ngc")
    assert (error.line, error.column) == (3, 15) and "unexpected 'SUB'" in error.message


def test_subroutine_path_from_the_machine_config(tmp_path):
    source = load_machine("cartesian_mill").source
    text = open(source, encoding="utf-8").read()
    assert "      gcode:\n" in text
    (tmp_path / "subs").mkdir()
    (tmp_path / "subs" / "square.ngc").write_text(SQUARE)
    config = tmp_path / "mill.yaml"
    config.write_text(text.replace("      gcode:\n", "      gcode:\n        subroutine_path: [subs]\n", 1))
    mill = load_machine(str(config))
    assert mill.gcode.subroutine_path == (str(tmp_path / "subs"),)
    program = tmp_path / "jobs"
    program.mkdir()
    assert check(program, MAIN, name="job.ngc", machine=mill).ok


@pytest.mark.parametrize("value, words", [("[missing]", "is not a folder"), ("subs", "must be a list"),
                                          ("[1]", "must be a list")])
def test_subroutine_path_errors_name_the_key(tmp_path, value, words):
    source = load_machine("cartesian_mill").source
    text = open(source, encoding="utf-8").read()
    (tmp_path / "subs").mkdir()
    config = tmp_path / "mill.yaml"
    config.write_text(text.replace("      gcode:\n", f"      gcode:\n        subroutine_path: {value}\n", 1))
    with pytest.raises(ConfigError, match=f"gcode.subroutine_path: .*{words}"):
        load_machine(str(config))
