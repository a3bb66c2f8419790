"""RS274NGC expressions, as LinuxCNC reads them: `[...]` with binary operators, functions,
parameter references and unary minus, compiled once into Python closures.

Precedence (LinuxCNC's, highest first), each level left-associative:
    **  |  * / MOD  |  + -  |  EQ NE GT GE LT LE  |  AND OR XOR
A unary minus binds to its operand before any binary operator, so `[-2**2]` is 4 (LinuxCNC's
read_real_value reads the sign with the operand), unlike Python's -4. Comparisons give 1.0 or
0.0; EQ, NE, LE and GE count values within 0.0001 as equal (LinuxCNC's TOLERANCE_EQUAL). Logic
treats any non-zero value as true. Angles are degrees: SIN[30] is 0.5, ATAN[1]/[1] is 45.

The input is a line with its blanks removed and upper-cased (ngc_line.py keeps the map back to
the source columns); `pos` is an index into it. A syntax error raises NgcSyntaxError at a
position; an evaluation error (division by zero, a function out of its domain, an undefined
parameter) raises NgcValueError, which the interpreter locates at the word holding it.
"""
from __future__ import annotations

import math
import re
from typing import Callable

Value = Callable[[object], float]   # compiled expression: params -> value
TOLERANCE_EQUAL = 0.0001
NUMBER = re.compile(r"\d+\.?\d*|\.\d+")
DIGITS = frozenset("0123456789")
NAME = re.compile(r"<([^>]*)>")
FUNCTIONS = ("ABS", "ACOS", "ASIN", "ATAN", "COS", "EXISTS", "EXP", "FIX", "FUP", "LN", "ROUND",
             "SIN", "SQRT", "TAN")


class NgcSyntaxError(ValueError):
    def __init__(self, pos: int, message: str):
        super().__init__(message)
        self.pos = pos


class NgcValueError(ValueError):
    """An expression that reads well but has no value (the message says why)."""


def _divide(a, b):
    if b == 0.0:
        raise NgcValueError("division by zero")
    return a / b


def _modulo(a, b):
    if b == 0.0:
        raise NgcValueError("MOD by zero")
    result = math.fmod(a, b)
    return result + abs(b) if result < 0.0 else result   # LinuxCNC: always >= 0


def _power(a, b):
    if a < 0.0 and math.floor(b) != b:
        raise NgcValueError(f"negative number to a non-integer power ({a:g} ** {b:g})")
    if a == 0.0 and b < 0.0:
        raise NgcValueError("zero to a negative power")
    try:
        return math.pow(a, b)
    except OverflowError:
        raise NgcValueError(f"{a:g} ** {b:g} overflows") from None


def _equal(a, b):
    return abs(a - b) < TOLERANCE_EQUAL


BINARY = {
    "**": (4, _power),
    "*": (3, lambda a, b: a * b), "/": (3, _divide), "MOD": (3, _modulo),
    "+": (2, lambda a, b: a + b), "-": (2, lambda a, b: a - b),
    "EQ": (1, lambda a, b: float(_equal(a, b))), "NE": (1, lambda a, b: float(not _equal(a, b))),
    "GT": (1, lambda a, b: float(a > b)), "LT": (1, lambda a, b: float(a < b)),
    "GE": (1, lambda a, b: float(a > b or _equal(a, b))),
    "LE": (1, lambda a, b: float(a < b or _equal(a, b))),
    "AND": (0, lambda a, b: float(a != 0.0 and b != 0.0)),
    "OR": (0, lambda a, b: float(a != 0.0 or b != 0.0)),
    "XOR": (0, lambda a, b: float((a != 0.0) != (b != 0.0))),
}
LOWEST = 0
OPERATOR = re.compile(r"\*\*|[*/+-]|MOD|EQ|NE|GT|GE|LT|LE|AND|OR|XOR")


def _domain(name: str, ok: Callable[[float], bool], function: Callable[[float], float]):
    def apply(x: float) -> float:
        if not ok(x):
            raise NgcValueError(f"{name}[{x:g}] is out of its domain")
        try:
            return function(x)
        except OverflowError:
            raise NgcValueError(f"{name}[{x:g}] overflows") from None
    return apply


def _round(x: float) -> float:
    return float(math.floor(x + 0.5) if x >= 0 else -math.floor(-x + 0.5))   # half away from zero


UNARY = {
    "ABS": abs,
    "ACOS": _domain("ACOS", lambda x: -1.0 <= x <= 1.0, lambda x: math.degrees(math.acos(x))),
    "ASIN": _domain("ASIN", lambda x: -1.0 <= x <= 1.0, lambda x: math.degrees(math.asin(x))),
    "COS": lambda x: math.cos(math.radians(x)),
    "EXP": _domain("EXP", lambda x: x < 709.0, math.exp),
    "FIX": lambda x: float(math.floor(x)),
    "FUP": lambda x: float(math.ceil(x)),
    "LN": _domain("LN", lambda x: x > 0.0, math.log),
    "ROUND": _round,
    "SIN": lambda x: math.sin(math.radians(x)),
    "SQRT": _domain("SQRT", lambda x: x >= 0.0, math.sqrt),
    "TAN": lambda x: math.tan(math.radians(x)),
}


class ExpressionParser:
    """Reads values out of one upper-cased, blank-free line; `params` is the parameter store at
    evaluation time (ngc_params.Parameters: read(number), named(name), exists(name))."""

    def __init__(self, text: str):
        self.text = text

    def real_value(self, pos: int) -> tuple[Value, int]:
        """A value where a word's number goes: number, #ref, [expr], FUNC[...] or a signed one."""
        text = self.text
        if pos >= len(text):
            raise NgcSyntaxError(pos, "a value is missing at the end of the line")
        char = text[pos]
        if char in DIGITS:
            match = NUMBER.match(text, pos)
            value = float(match.group())
            return (lambda p: value), match.end()
        if char == "[":
            return self.bracketed(pos)
        if char == "#":
            return self.parameter(pos)
        if char in "+-":
            operand, end = self.real_value(pos + 1)
            if char == "+":
                return operand, end
            return (lambda p: -operand(p)), end
        if char.isalpha():
            return self.function(pos)
        match = NUMBER.match(text, pos)
        if match is None:
            raise NgcSyntaxError(pos, f"a number, #parameter or [expression] is expected, not {char!r}")
        value = float(match.group())
        return (lambda p: value), match.end()

    def bracketed(self, pos: int) -> tuple[Value, int]:
        """`[ expression ]` starting at pos (which holds '[')."""
        value, end = self.binary(pos + 1, LOWEST)
        if end >= len(self.text) or self.text[end] != "]":
            raise NgcSyntaxError(end, "']' expected to close the expression")
        return value, end + 1

    def binary(self, pos: int, level: int) -> tuple[Value, int]:
        """Operators of `level` and above from pos (precedence climbing, left-associative)."""
        left, pos = self.real_value(pos)
        match = OPERATOR.match
        while True:
            found = match(self.text, pos)
            if found is None:
                return left, pos
            precedence, operation = BINARY[found.group()]
            if precedence < level:
                return left, pos
            right, pos = self.binary(found.end(), precedence + 1)
            left = _combine(operation, left, right)

    def function(self, pos: int) -> tuple[Value, int]:
        name = next((f for f in FUNCTIONS if self.text.startswith(f, pos)), None)
        if name is None:
            raise NgcSyntaxError(pos, f"unknown function or operator at {self.text[pos:pos + 8]!r}")
        end = pos + len(name)
        if not self.text.startswith("[", end):
            raise NgcSyntaxError(end, f"{name} needs its argument in [ ]")
        if name == "EXISTS":
            return self._exists(end)
        argument, end = self.bracketed(end)
        if name == "ATAN":
            if not self.text.startswith("/[", end):
                raise NgcSyntaxError(end, "ATAN is written ATAN[y]/[x]")
            divisor, end = self.bracketed(end + 1)
            return (lambda p: math.degrees(math.atan2(argument(p), divisor(p)))), end
        apply = UNARY[name]
        return (lambda p: apply(argument(p))), end

    def _exists(self, pos: int) -> tuple[Value, int]:
        match = NAME.match(self.text, pos + 2) if self.text.startswith("[#", pos) else None
        if match is None or not self.text.startswith("]", match.end()):
            raise NgcSyntaxError(pos, "EXISTS is written EXISTS[#<name>]")
        name = match.group(1).lower()
        return (lambda p: float(p.exists(name))), match.end() + 1

    def parameter(self, pos: int) -> tuple[Value, int]:
        """A parameter read `#...` at pos: its value."""
        reference, end = self.reference(pos)
        kind, key = reference
        if kind == "named":
            return (lambda p: p.named(key)), end
        return (lambda p: p.read(key(p))), end

    def reference(self, pos: int) -> tuple[tuple, int]:
        """`#<name>` -> (("named", name), end); `#n`, `#[expr]`, `##n` -> (("number", value fn), end)."""
        match = NAME.match(self.text, pos + 1)
        if match is not None:
            name = match.group(1).lower()
            if not name:
                raise NgcSyntaxError(pos, "empty parameter name #<>")
            return ("named", name), match.end()
        index, end = self.real_value(pos + 1)
        return ("number", index), end


def _combine(operation, left: Value, right: Value) -> Value:
    return lambda p: operation(left(p), right(p))
