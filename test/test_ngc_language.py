"""RS274NGC as LinuxCNC's documentation writes it: parameters, expressions, O-word subroutines
and loops. Each program is checked for its end point and path length against a computation of
its own (by hand, in the comments), and every refusal is located."""
import math

import numpy as np
import pytest
from test_ingest_support import MM, check, moves, only_error

from motion_planner.ingest.ngc_expr import ExpressionParser, NgcValueError


def run(tmp_path, text, **options):
    result = check(tmp_path, text, name="job.ngc", **options)
    assert result.ok, [str(e) for e in result.errors]
    return result


def value(text, params=None):
    parsed, end = ExpressionParser(text.replace(" ", "").upper()).real_value(0)
    assert end == len(text.replace(" ", ""))
    return parsed(params)


@pytest.mark.parametrize("text, expected", [
    ("[1 + 2 * 3]", 7.0), ("[2 ** 3 ** 2]", 64.0), ("[-2 ** 2]", 4.0), ("[7 MOD 3]", 1.0),
    ("[-7 MOD 3]", 2.0), ("[1 + 2 EQ 3]", 1.0), ("[1 LT 2 AND 2 LT 1]", 0.0), ("[1 XOR 0]", 1.0),
    ("[3 GE 3.00001]", 1.0), ("[ATAN[1]/[1]]", 45.0), ("SIN[30]", 0.5), ("[ACOS[0]]", 90.0),
    ("[FIX[-1.5]]", -2.0), ("[FUP[1.2]]", 2.0), ("[ROUND[2.5]]", 3.0), ("[ROUND[-2.5]]", -3.0),
    ("[SQRT[16] + ABS[-2] + EXP[0] + LN[1]]", 7.0), ("[TAN[45]]", 1.0), ("[[1+2]*[3+4]]", 21.0),
])
def test_expressions_follow_linuxcnc(text, expected):
    assert value(text) == pytest.approx(expected)


@pytest.mark.parametrize("text, message", [
    ("[1/0]", "division by zero"), ("SQRT[-1]", "domain"), ("LN[0]", "domain"),
    ("ACOS[2]", "domain"), ("[[-8] ** 0.5]", "non-integer power"),
])
def test_expressions_without_a_value_are_refused(text, message):
    with pytest.raises(NgcValueError, match=message):
        value(text)


def test_a_square_from_a_subroutine_with_arguments(tmp_path):
    # o<square> [x0] [y0] [side]: four sides of 10 mm twice -> 80 mm of G1, plus the rapid there
    text = """G21 G90 F600
o<square> sub
  G0 X#1 Y#2
  G1 X[#1 + #3]
  G1 Y[#2 + #3]
  G1 X#1
  G1 Y#2
o<square> endsub
o<square> call [0] [0] [10]
o<square> call [20] [0] [10]
M2
"""
    batch = moves(tmp_path, text, name="job.ngc")
    feeds = ~batch.rapid
    assert np.sum(batch.xyz_length()[feeds]) == pytest.approx(80 * MM)
    assert np.allclose(batch.end[-1, :3], [20 * MM, 0, 0])


def test_nested_while_loops_raster_a_grid(tmp_path):
    # 3 rows of 4 points 5 mm apart, visited row by row: end at (15, 10)
    text = """G21 G90 F600
#<y> = 0
o100 while [#<y> LT 3]
  #<x> = 0
  o101 while [#<x> LT 4]
    G1 X[#<x> * 5] Y[#<y> * 5]
    #<x> = [#<x> + 1]
  o101 endwhile
  #<y> = [#<y> + 1]
o100 endwhile
"""
    batch = moves(tmp_path, text, name="job.ngc")
    # rows: 15 mm each (3 rows), two 5 mm steps back to x 0 at 15 mm across... computed by path:
    points = [(x * 5, y * 5) for y in range(3) for x in range(4)]
    expected = sum(math.dist(a, b) for a, b in zip([(0, 0)] + points, points)) * MM
    assert np.sum(batch.xyz_length()) == pytest.approx(expected)
    assert np.allclose(batch.end[-1, :2], [15 * MM, 10 * MM])


def test_do_while_runs_once_even_when_false(tmp_path):
    text = "G21 F600\n#1 = 5\no1 do\n  G91 G1 X1\n  #1 = [#1 + 1]\no1 while [#1 LT 3]\nG90\n"
    batch = moves(tmp_path, text, name="job.ngc")
    assert len(batch) == 1 and batch.end[-1, 0] == pytest.approx(1 * MM)


def test_repeat_break_and_continue(tmp_path):
    # repeat 10: steps 1..10, skip the odd ones (continue), stop after 6 (break): 2+4+6 = 12 mm
    text = """G21 G91 F600
#1 = 0
o10 repeat [10]
  #1 = [#1 + 1]
  o11 if [#1 MOD 2 EQ 1]
    o10 continue
  o11 endif
  G1 X#1
  o12 if [#1 GE 6]
    o10 break
  o12 endif
o10 endrepeat
G1 Y1
"""
    batch = moves(tmp_path, text, name="job.ngc")
    assert batch.end[-1, 0] == pytest.approx(12 * MM) and batch.end[-1, 1] == pytest.approx(1 * MM)


def test_if_elseif_else(tmp_path):
    text = """G21 F600
#1 = 2
o1 if [#1 EQ 1]
  G1 X1
o1 elseif [#1 EQ 2]
  G1 X2
o1 elseif [#1 EQ 2]
  G1 X3
o1 else
  G1 X4
o1 endif
"""
    batch = moves(tmp_path, text, name="job.ngc")
    assert len(batch) == 1 and batch.end[0, 0] == pytest.approx(2 * MM)


def test_return_values_and_recursion(tmp_path):
    # factorial 5 = 120, returned through #<_value>, as LinuxCNC's nc_files/factorial.ngc
    text = """G21 F6000
o<fact> sub
  o1 if [#1 LE 1]
    o<fact> return [1]
  o1 endif
  o<fact> call [#1 - 1]
  o<fact> return [#1 * #<_value>]
o<fact> endsub
o<fact> call [5]
G1 X[#<_value> / 10]
(print, fact=#<_value>)
"""
    result = run(tmp_path, text)
    assert result.end_position_m[0] == pytest.approx(12 * MM)
    assert result.messages == [{"line": 11, "kind": "print", "text": "fact=120.000000"}]


def test_a_line_reads_the_old_values_of_the_parameters_it_sets(tmp_path):
    # LinuxCNC: "#1=1 #2=#1" sets #2 to the old #1 (0); a word on the line also sees the old value
    text = "G21 F600\n#1 = 5\n#1 = 1 #2 = #1 G1 X#1\nG1 Y#2\n"
    batch = moves(tmp_path, text, name="job.ngc")
    assert np.allclose(batch.end[-1, :2], [5 * MM, 5 * MM])


def test_named_parameters_are_local_to_a_subroutine_unless_global(tmp_path):
    text = """G21 F600
#<a> = 1
#<_b> = 2
o1 sub
  #<a> = 10
  #<_b> = 20
o1 endsub
o1 call
G1 X#<a> Y#<_b>
"""
    batch = moves(tmp_path, text, name="job.ngc")
    assert np.allclose(batch.end[-1, :2], [1 * MM, 20 * MM])


def test_numbered_parameters_mirror_offsets_and_position(tmp_path):
    # G10 L2 P1 X10 -> #5221 = 10; #5420 reads the current x in the current system
    text = "G21 F600\nG10 L2 P1 X10\nG0 X5\n#1 = #5221\n#2 = #5420\nG53 G0 X[#1 + #2]\n"
    result = run(tmp_path, text)
    assert result.end_position_m[0] == pytest.approx(15 * MM)


def test_the_tool_in_the_spindle_is_parameter_5400(tmp_path):
    result = run(tmp_path, "G21 F600\nT3 M6\nG1 X#5400\nT5\nM61 Q7\nG1 Y#5400\n")
    assert result.end_position_m[:2] == pytest.approx([3 * MM, 7 * MM])


def test_an_undefined_named_parameter_is_a_located_error(tmp_path):
    error = only_error(tmp_path, "G21 F600\nG1 X#<nothing>\n", name="job.ngc")
    assert (error.line, error.column, error.word) == (2, 4, "X#<nothing>")
    assert "not defined" in error.message


def test_an_error_inside_a_subroutine_names_the_call_and_the_pass(tmp_path):
    text = """G21 F600
o1 sub
  G1 X[1 / #1]
o1 endsub
o2 repeat [3]
  o1 call [#3]
  #3 = 1
o2 endrepeat
"""
    error = only_error(tmp_path, text, name="job.ngc")
    assert (error.line, error.column) == (3, 6)
    assert "division by zero" in error.message
    assert error.message.endswith("(in o1 called from line 6; pass 1 of o2 repeat at line 5)")


def test_a_runaway_loop_is_stopped_where_it_loops(tmp_path):
    text = "G21 F600\n#1 = 0\no7 while [1]\n  #1 = [#1 + 1]\no7 endwhile\nG1 X1\n"
    error = only_error(tmp_path, text, name="job.ngc", max_executed_lines=500)
    assert "more than 500 lines executed in the loop o7 while at line 3" in error.message
    assert 3 <= error.line <= 5


@pytest.mark.parametrize("text, where, message", [
    ("o1 while [1]\nG0 X1\n", (1, 1), "without its o1 endwhile"),
    ("o1 endwhile\n", (1, 1), "without its o1 while"),
    ("o<nope> call\n", (1, 1), "not defined"),
    ("o1 return\n", (1, 1), "outside a subroutine"),
    ("o1 if\n", (1, 1), "needs one [expression]"),
    ("o1 frobnicate\n", (1, 4), "unknown O-word keyword"),
    ("G0 X[1 + ]\n", (1, 10), "a number, #parameter"),
    ("G0 X[1 + 2\n", (1, 11), "']' expected"),
    ("#1 5\n", (1, 5), "'=' expected"),   # blanks do not count: this is #15
    ("G0 X1 o1 sub\n", (1, 7), "must begin its line"),
    ("G0 X#1 o1 sub\n", (1, 8), "must begin its line"),
    ("#5420 = 1\n", (1, 1), "read-only"),
    ("#9999 = 1\n", (1, 1), "whole number in 1..5602"),
    ("G0 X[10 ** 20]\n", (1, 4), "out of range"),
    ("G0 @1 X1\n", (1, 4), "polar words"),
])
def test_language_errors_are_located(tmp_path, text, where, message):
    error = only_error(tmp_path, text, name="job.ngc")
    assert (error.line, error.column) == where and message in error.message, str(error)


def test_plain_linuxcnc_files_stream_and_programs_are_interpreted(tmp_path):
    from motion_planner import ingest
    from test_ingest_support import write
    plain = ingest.open_reader(write(tmp_path, "G21 F600\nG1 X1 (a comment)\n", "plain.ngc"))
    program = ingest.open_reader(write(tmp_path, "G21 F600\n#1 = 1\nG1 X#1\n", "program.ngc"))
    assert plain.program is None and program.program is not None


def test_the_check_command_prints_pauses_and_messages(tmp_path, capsys):
    from motion_planner.ingest.check import main_check
    from test_ingest_support import write
    path = write(tmp_path, "G21 F600\n#1 = 2\n(print, one=#1)\nG1 X#1\nM0\n", "job.ngc")
    assert main_check([path]) == 0
    out = capsys.readouterr().out
    assert "pauses at line 5 (M0)" in out and "print (line 3): one=2.000000" in out
