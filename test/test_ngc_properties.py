"""Property tests of the RS274NGC layer: expressions against Python's own evaluation of the
same tree, loops against their unrolled form, a subroutine call against its inlined body."""
import math
import operator

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from test_ingest_support import check, moves

from motion_planner.ingest.ngc_expr import ExpressionParser, NgcValueError

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# name: (LinuxCNC precedence, Python function with LinuxCNC's meaning)
OPERATORS = {
    "**": (4, operator.pow), "*": (3, operator.mul), "/": (3, operator.truediv),
    "MOD": (3, lambda a, b: math.fmod(a, b) % abs(b) if b else 1 / 0),
    "+": (2, operator.add), "-": (2, operator.sub),
    "GT": (1, lambda a, b: float(a > b)), "LT": (1, lambda a, b: float(a < b)),
    "AND": (0, lambda a, b: float(bool(a) and bool(b))), "OR": (0, lambda a, b: float(bool(a) or bool(b))),
    "XOR": (0, lambda a, b: float(bool(a) != bool(b))),
}
FUNCTIONS = {"ABS": abs, "SIN": lambda x: math.sin(math.radians(x)), "FIX": math.floor, "FUP": math.ceil}
LEAF = 5   # precedence of an operand


def leaves():
    return st.one_of(st.integers(0, 9).map(lambda v: (str(v), float(v), LEAF)),
                     st.sampled_from(["0.5", "1.25", "2.5"]).map(lambda v: (v, float(v), LEAF)))


def extend(children):
    def binary(args):
        name, (left_text, left, left_level), (right_text, right, right_level) = args
        level, function = OPERATORS[name]
        left_text = left_text if left_level >= level else f"[{left_text}]"
        right_text = right_text if right_level > level else f"[{right_text}]"   # left-associative
        value = None
        if left is not None and right is not None:
            try:
                value = function(left, right)
            except (ZeroDivisionError, OverflowError, ValueError):
                value = None
        if value is not None and (isinstance(value, complex) or not math.isfinite(value)):
            value = None
        return f"{left_text} {name} {right_text}", value, level

    def function(args):
        name, (text, inner, _) = args
        return f"{name}[{text}]", None if inner is None else float(FUNCTIONS[name](inner)), LEAF

    def negate(child):
        text, inner, level = child
        return ("-" + (text if level == LEAF else f"[{text}]")), None if inner is None else -inner, LEAF

    return st.one_of(st.tuples(st.sampled_from(sorted(OPERATORS)), children, children).map(binary),
                     st.tuples(st.sampled_from(sorted(FUNCTIONS)), children).map(function),
                     children.map(negate))


EXPRESSIONS = st.recursive(leaves(), extend, max_leaves=12)


@given(EXPRESSIONS)
@settings(max_examples=400, deadline=None)
def test_expressions_match_python(expression):
    text, expected, _ = expression
    condensed = f"[{text}]".replace(" ", "").upper()
    compiled, end = ExpressionParser(condensed).real_value(0)
    assert end == len(condensed)
    if expected is None or abs(expected) > 1e12:
        assume(False)
    try:
        got = compiled(None)
    except NgcValueError:
        # LinuxCNC refuses a negative base to a non-integer power, which Python makes complex
        assume(False)
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9), text


STEPS = st.lists(st.tuples(st.integers(-5, 5), st.integers(-5, 5)), min_size=1, max_size=4)


def body(steps) -> str:
    return "".join(f"  G1 X{x} Y{y}\n" for x, y in steps)


@given(count=st.integers(0, 5), steps=STEPS)
@SETTINGS
def test_repeat_is_its_unrolled_form(tmp_path, count, steps):
    looped = f"G21 G91 F600\no1 repeat [{count}]\n{body(steps)}o1 endrepeat\nG1 Z1\n"
    unrolled = "G21 G91 F600\n" + body(steps) * count + "G1 Z1\n"
    a = moves(tmp_path, looped, name="looped.ngc")
    b = moves(tmp_path, unrolled, name="unrolled.ngc")
    assert np.allclose(a.end, b.end) and np.allclose(a.feed, b.feed)


@given(outer=st.integers(1, 3), inner=st.integers(0, 3), steps=STEPS)
@SETTINGS
def test_nested_while_loops_are_their_unrolled_form(tmp_path, outer, inner, steps):
    looped = (f"G21 G91 F600\n#1 = 0\no1 while [#1 LT {outer}]\n  #2 = 0\n  o2 while [#2 LT {inner}]\n"
              f"{body(steps)}    #2 = [#2 + 1]\n  o2 endwhile\n  G1 Z1\n  #1 = [#1 + 1]\no1 endwhile\n")
    unrolled = "G21 G91 F600\n" + (body(steps) * inner + "G1 Z1\n") * outer
    a = moves(tmp_path, looped, name="looped.ngc")
    b = moves(tmp_path, unrolled, name="unrolled.ngc")
    assert np.allclose(a.end, b.end)


@given(arguments=st.lists(st.integers(-20, 20), min_size=3, max_size=3),
       shape=st.lists(st.tuples(st.sampled_from([1, 2, 3]), st.sampled_from([1, 2, 3]),
                                st.integers(-3, 3)), min_size=1, max_size=5))
@SETTINGS
def test_a_call_is_its_inlined_body(tmp_path, arguments, shape):
    # the body moves to #a + k, #b - k; inlined, the same with the arguments written out
    def line(a, b, k, values):
        return f"  G1 X[{values[a]} + {k}] Y[{values[b]} - {k}]\n"

    called = "".join(line(a, b, k, {1: "#1", 2: "#2", 3: "#3"}) for a, b, k in shape)
    inlined = "".join(line(a, b, k, {i + 1: f"[{v}]" for i, v in enumerate(arguments)}) for a, b, k in shape)
    call = (f"G21 G90 F600\no<shape> sub\n{called}o<shape> endsub\n"
            f"o<shape> call {' '.join(f'[{v}]' for v in arguments)}\nG1 Z1\n")
    a = moves(tmp_path, call, name="called.ngc")
    b = moves(tmp_path, f"G21 G90 F600\n{inlined}G1 Z1\n", name="inlined.ngc")
    assert np.allclose(a.end, b.end) and len(a) == len(b)


def test_property_files_really_ran(tmp_path):
    # guard: the loop forms above are interpreted, not refused as a whole
    result = check(tmp_path, "G91 F600\no1 repeat [2]\nG1 X1\no1 endrepeat\n", name="job.ngc")
    assert result.ok and result.end_position_m[0] == pytest.approx(0.002)
