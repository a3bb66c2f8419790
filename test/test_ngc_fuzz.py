"""A fuzzer over the RS274NGC language: programs built from a grammar of its fragments (O-word
control flow, parameters, expressions, words, comments) and from mutations of a valid program.
Whatever comes, the ingest ends (the executed-line limit stops runaways), raises nothing but
located errors, and both passes agree.

The unit test runs about 10,000 generated lines; with MOTION_CONTROL_SLOW_TESTS=1 (the
project's switch for slow tests) it runs the full 100,000 (50 s on a quiet machine here):
`MOTION_CONTROL_SLOW_TESTS=1 .venv/bin/python -m pytest -q test/test_ngc_fuzz.py`.
"""
import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_ingest_support import assert_errors_located, concatenate, machine

from motion_planner import ingest

TOTAL_LINES = 100_000 if os.environ.get("MOTION_CONTROL_SLOW_TESTS") else 10_000
LINES_PER_PROGRAM = 50
OPTIONS = ingest.IngestOptions(max_executed_lines=2000, max_errors=200)

NUMBER = st.one_of(st.integers(-50, 50).map(str), st.floats(-50, 50, allow_nan=False).map(lambda v: f"{v:.3f}"))
PARAMETER = st.one_of(st.integers(1, 40).map(lambda n: f"#{n}"), st.sampled_from(
    ["#<a>", "#<_g>", "#<b>", "#5220", "#5221", "#5420", "#5161", "#<_value>", "##1", "#[1+1]", "#<>"]))
OPERATOR = st.sampled_from(["+", "-", "*", "/", "**", "MOD", "EQ", "NE", "GT", "LT", "GE", "LE",
                            "AND", "OR", "XOR", "", "%"])
FUNCTION = st.sampled_from(["SIN", "COS", "TAN", "ASIN", "ACOS", "ATAN", "ABS", "EXP", "LN", "SQRT",
                            "FIX", "FUP", "ROUND", "EXISTS", "BOGUS"])
ATOM = st.one_of(NUMBER, PARAMETER)


def expressions():
    def extend(inner):
        return st.one_of(
            st.tuples(inner, OPERATOR, inner).map(lambda t: f"[{t[0]} {t[1]} {t[2]}]"),
            st.tuples(FUNCTION, inner).map(lambda t: f"{t[0]}[{t[1]}]"),
            st.tuples(inner, inner).map(lambda t: f"ATAN[{t[0]}]/[{t[1]}]"),
            inner.map(lambda e: f"-{e}"))
    return st.recursive(ATOM, extend, max_leaves=6)


VALUE = st.one_of(NUMBER, PARAMETER, expressions(), st.just(""), st.just("["))
LETTER = st.sampled_from(list("GMXYZIJKRPQLFSTHDNE@^A") + ["G1", "G2", "G81", "G10L2P", "M"])
WORD = st.tuples(LETTER, VALUE).map("".join)
LABEL = st.sampled_from(["o1", "o2", "o100", "o<s>", "o<t>", "o", "O1"])
KEYWORD = st.sampled_from(["sub", "endsub", "call", "do", "while", "endwhile", "if", "elseif", "else",
                           "endif", "repeat", "endrepeat", "break", "continue", "return", "bogus"])
OWORD = st.tuples(LABEL, KEYWORD, st.lists(VALUE.map(lambda v: f"[{v}]"), max_size=3)).map(
    lambda t: f"{t[0]} {t[1]} {' '.join(t[2])}")
SETTING = st.tuples(PARAMETER, VALUE).map(lambda t: f"{t[0]} = {t[1]}")
COMMENT = st.sampled_from(["(print, x=#1)", "(debug, #<a>)", "(msg, hi)", "; tail", "(", ")", "(a(b))"])
LINE = st.one_of(
    st.lists(st.one_of(WORD, SETTING, COMMENT), max_size=6).map(" ".join),
    OWORD, SETTING, st.just("G21 G90 F600"), st.just("G1 X1 Y1"), st.just("%"), st.just("M2"))
PROGRAM = st.lists(LINE, min_size=LINES_PER_PROGRAM, max_size=LINES_PER_PROGRAM).map(
    lambda lines: "\n".join(lines) + "\n")

SEED = """G21 G90 F600
#<side> = 10
o<sq> sub
  G1 X[#1] Y[#2]
  G1 X[#1 + #<side>]
  o<sq> return [#1 * 2]
o<sq> endsub
o1 repeat [3]
  o<sq> call [#5420] [2]
o1 endrepeat
o2 while [#<_value> LT 100]
  #<_value> = [#<_value> * 2 + 1]
o2 endwhile
G81 X5 Y5 Z-1 R1
G80
G2 I5 J0
"""
FRAGMENTS = st.sampled_from(["[", "]", "#", "<", ">", "o1", "while", "endsub", "**", "-", "0", "/0",
                             "(", ")", " ", "\n", "G", "X", "@", "^", "=", "MOD", ";"])
MUTATION = st.lists(st.tuples(st.integers(0, len(SEED)), st.integers(0, 4), FRAGMENTS), max_size=8)


def mutate(edits) -> str:
    text = SEED
    for position, cut, fragment in edits:
        position = min(position, len(text))
        text = text[:position] + fragment + text[position + cut:]
    return text


def check_program(tmp_path, text: str, machine_config=None) -> None:
    path = tmp_path / "fuzz.ngc"
    path.write_text(text, encoding="utf-8", errors="surrogateescape")
    result = ingest.validate_job(str(path), machine_config, OPTIONS)
    assert_errors_located(result, path)
    try:
        concatenate(ingest.iter_moves(str(path), machine_config, OPTIONS))
        streamed_ok = True
    except ingest.JobError as error:
        streamed_ok = False
        assert error.errors
    assert streamed_ok == result.ok


SEED_LINES = SEED.count("\n")
HEALTH = [HealthCheck.function_scoped_fixture, HealthCheck.too_slow, HealthCheck.data_too_large,
          HealthCheck.large_base_example]
# three quarters of the lines from the grammar, a quarter from mutations of the seed
GRAMMAR = settings(max_examples=max(1, TOTAL_LINES * 3 // 4 // LINES_PER_PROGRAM), deadline=None,
                   database=None, suppress_health_check=HEALTH)
MUTATIONS = settings(max_examples=max(1, TOTAL_LINES // 4 // SEED_LINES), deadline=None, database=None,
                     suppress_health_check=HEALTH)


@given(PROGRAM)
@GRAMMAR
def test_generated_programs_end_with_located_errors(tmp_path, text):
    check_program(tmp_path, text)


@given(MUTATION)
@MUTATIONS
def test_mutated_programs_end_with_located_errors(tmp_path, edits):
    check_program(tmp_path, mutate(edits), machine("cartesian_mill"))
