"""A mill's tool table: tool number -> cutter diameter (m), for cutter radius compensation.

The file is LinuxCNC's tool.tbl format, one tool a line: `T1 P1 D6.35 Z+12.7 ;1/4 end mill`.
T (tool number, a whole number >= 1) and D (diameter, >= 0) are read; P (pocket) and the
offset words (X Y Z A B C U V W I J Q) are accepted and not used here (tool length is 0);
`;` starts a comment; blank lines are skipped. Diameters are in the table's units, millimetres
unless machine.gcode.tool_table_units says "inch" (LinuxCNC keeps its table in the machine's
native units, so an inch configuration's table can be used as it is).
"""
from __future__ import annotations

IGNORED_WORDS = set("PXYZABCUVWIJQ")
UNIT_M = {"mm": 0.001, "inch": 0.0254}


class ToolTableError(ValueError):
    """A tool table that cannot be read; the message names file:line and the word."""


def parse_tool_table(text: str, source: str, unit_m: float) -> dict[int, float]:
    """{tool number: diameter (m)} of a tool table's text."""
    tools: dict[int, float] = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        words = line.split(";", 1)[0].split()
        if not words:
            continue
        values: dict[str, float] = {}
        for word in words:
            letter, number = word[:1].upper(), word[1:]
            where = f"{source}:{lineno}: {word!r}"
            if letter not in IGNORED_WORDS and letter not in "TD":
                raise ToolTableError(f"{where}: unknown word (T, P, D and the offset words only)")
            try:
                values[letter] = float(number)
            except ValueError:
                raise ToolTableError(f"{where}: not a number") from None
        tool, diameter = values.get("T"), values.get("D", 0.0)
        if tool is None or tool != int(tool) or tool < 1:
            raise ToolTableError(f"{source}:{lineno}: a tool line needs T<number>, a whole number >= 1")
        if diameter < 0:
            raise ToolTableError(f"{source}:{lineno}: diameter D{diameter:g} must be >= 0")
        if int(tool) in tools:
            raise ToolTableError(f"{source}:{lineno}: tool T{int(tool)} listed twice")
        tools[int(tool)] = diameter * unit_m
    return tools


def read_tool_table(path: str, units: str) -> dict[int, float]:
    with open(path, encoding="utf-8") as stream:
        return parse_tool_table(stream.read(), path, UNIT_M[units])
