"""One RS274NGC line -> its parts: words with value expressions, parameter settings, an O-word,
and the comments that speak ((print,...), (debug,...), (msg,...)).

As LinuxCNC reads a line: blanks outside comments do not count (`G 1 X 1 0` is `G1 X10`),
case does not matter, `( )` comments may sit between words and `;` ends the line. A word's
value is a number, a parameter (`#1`, `#<name>`, `#<_global>`, `##1`, `#[expr]`), an
expression `[...]`, a function (`SIN[30]`) or any of these signed. `#ref=value` sets a
parameter, after the line's other words are read (ngc_program.py). `@` and `^` are the polar
radius and angle words. Nothing is evaluated here: values are compiled closures.

Every part carries its 1-based column in the source line, so that errors can be located.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

from motion_planner.ingest.ngc_expr import ExpressionParser, NgcSyntaxError, Value

O_KEYWORDS = ("sub", "endsub", "call", "do", "while", "endwhile", "if", "elseif", "else", "endif",
              "repeat", "endrepeat", "break", "continue", "return")
LONGEST_FIRST = sorted(O_KEYWORDS, key=len, reverse=True)   # endwhile before end..., elseif before else
O_LABEL = re.compile(r"\d+|<[^>]*>")
SPEAKING_COMMENT = re.compile(r"\(\s*(print|debug|msg)\s*,(.*)\)$", re.IGNORECASE | re.DOTALL)
WORD_LETTERS = set("ABCDEFGHIJKLMNPQRSTUVWXYZ@^")


@dataclass
class NgcWord:
    letter: str
    value: Value
    column: int
    text: str


@dataclass
class OWord:
    label: str          # "100" or "<name>" (lower case)
    keyword: str
    column: int
    text: str
    arguments: list = field(default_factory=list)   # call arguments, or one condition/count/value


@dataclass
class NgcLine:
    words: list = field(default_factory=list)          # NgcWord
    settings: list = field(default_factory=list)       # (reference, Value, column, text)
    oword: OWord | None = None
    messages: list = field(default_factory=list)       # (kind, text, column)


class NgcLineError(ValueError):
    def __init__(self, column: int, word: str, message: str):
        super().__init__(message)
        self.column, self.word = column, word


def condense(text: str) -> tuple[str, list[int], list[tuple[str, str, int]], int | None]:
    """Upper-cased text without blanks or comments, each kept character's 0-based source index,
    the speaking comments (kind, text, column), and the column of an unclosed '(' (or None)."""
    columns, messages = [], []
    pos, n = 0, len(text)
    while pos < n:
        stop = min((i for i in (text.find("(", pos), text.find(";", pos)) if i >= 0), default=n)
        columns += [i for i in range(pos, stop) if text[i] != " " and text[i] != "\t"]
        if stop == n or text[stop] == ";":
            break
        close = text.find(")", stop + 1)
        if close < 0:
            return _kept(text, columns), columns, messages, stop + 1
        nested = text.find("(", stop + 1, close)
        if nested >= 0:
            raise NgcLineError(nested + 1, "(", "nested comment '(' inside '( )'")
        speaking = SPEAKING_COMMENT.match(text, stop, close + 1)
        if speaking:
            messages.append((speaking.group(1).lower(), speaking.group(2).strip(), stop + 1))
        pos = close + 1
    return _kept(text, columns), columns, messages, None


def _kept(text: str, columns: list[int]) -> str:
    return "".join([text[i] for i in columns]).upper()


def parse_line(text: str) -> NgcLine:
    """The parts of one line (without its newline); raises NgcLineError, located."""
    condensed, columns, messages, unclosed = condense(text)
    if unclosed is not None:
        raise NgcLineError(unclosed, "(", "comment '(' is not closed on its line")
    line = NgcLine(messages=messages)
    reader = _Reader(condensed, columns, text)
    try:
        reader.read(line)
    except NgcSyntaxError as error:
        column = reader.column(error.pos)
        raise NgcLineError(column, reader.chunk(column), str(error)) from None
    return line


class _Reader:
    def __init__(self, condensed: str, columns: list[int], source: str):
        self.text, self.columns, self.source = condensed, columns, source
        self.expressions = ExpressionParser(condensed)

    def column(self, pos: int) -> int:
        if pos < len(self.columns):
            return self.columns[pos] + 1
        return (self.columns[-1] + 2) if self.columns else 1

    def chunk(self, column: int) -> str:
        """The source from column to the next blank or comment: what an error quotes."""
        end = column
        while end < len(self.source) and self.source[end] not in " \t;(":
            end += 1
        return self.source[column - 1:end] or self.source[column - 2:column - 1]

    def span(self, begin: int, end: int) -> str:
        """The source text of condensed[begin:end], comments and all, trimmed."""
        if begin >= end:
            return ""
        return self.source[self.columns[begin]:self.columns[end - 1] + 1].strip()

    def read(self, line: NgcLine) -> None:
        pos, text = 0, self.text
        if text.startswith("N") and pos + 1 < len(text) and (text[1].isdigit() or text[1] == "."):
            pos = self.expressions.real_value(1)[1]   # a line number: read and dropped
        if text.startswith("O", pos):
            line.oword = self._oword(pos)
            return
        while pos < len(text):
            char = text[pos]
            if char == "#":
                pos = self._setting(pos, line)
            elif char in WORD_LETTERS:
                value, end = self.expressions.real_value(pos + 1)
                line.words.append(NgcWord(char, value, self.column(pos), self.span(pos, end)))
                pos = end
            elif char == "O":
                raise NgcSyntaxError(pos, "an O-word must begin its line (after an optional N word)")
            elif char in "+-.0123456789":
                raise NgcSyntaxError(pos, "number without a letter")
            else:
                raise NgcSyntaxError(pos, f"unexpected character {char!r}")

    def _setting(self, pos: int, line: NgcLine) -> int:
        reference, end = self.expressions.reference(pos)
        if not self.text.startswith("=", end):
            raise NgcSyntaxError(end, "'=' expected after a parameter that begins a setting "
                                      "(a parameter read goes after a word's letter)")
        value, stop = self.expressions.real_value(end + 1)
        line.settings.append((reference, value, self.column(pos), self.span(pos, stop)))
        return stop

    def _oword(self, pos: int) -> OWord:
        text = self.text
        start = pos
        label_match = O_LABEL.match(text, pos + 1)
        if label_match is None:
            raise NgcSyntaxError(pos + 1, "an O-word needs a number or a <name> after O")
        label = label_match.group().lower()
        if label[0] != "<":
            label = str(int(label))   # o0100 is o100
        pos = label_match.end()
        keyword = next((k for k in LONGEST_FIRST if text.startswith(k.upper(), pos)), None)
        if keyword is None:
            raise NgcSyntaxError(pos, f"unknown O-word keyword (known: {', '.join(O_KEYWORDS)})")
        pos += len(keyword)
        if text[pos:pos + 1].isalpha():   # o<x> callsub: LinuxCNC "Unexpected character after O-word"
            raise NgcSyntaxError(pos, f"O{label} {keyword}: unexpected '{text[pos:]}' after the keyword "
                                      "(LinuxCNC refuses it too)")
        oword = OWord(label, keyword, self.column(start), "", [])
        while pos < len(text):
            if text[pos] != "[":
                raise NgcSyntaxError(pos, f"O{label} {keyword}: '[' expected")
            value, pos = self.expressions.bracketed(pos)
            oword.arguments.append(value)
        oword.text = self.span(start, len(text)) or f"o{label} {keyword}"
        _check_arguments(oword, start)
        return oword


def _check_arguments(oword: OWord, pos: int) -> None:
    count, keyword = len(oword.arguments), oword.keyword
    if keyword in ("if", "elseif", "repeat", "while") and count != 1:
        raise NgcSyntaxError(pos, f"o{oword.label} {keyword} needs one [expression], got {count}")
    if keyword in ("sub", "do", "else", "endif", "endwhile", "endrepeat", "break", "continue") and count:
        raise NgcSyntaxError(pos, f"o{oword.label} {keyword} takes no [expression]")
    if keyword in ("return", "endsub") and count > 1:
        raise NgcSyntaxError(pos, f"o{oword.label} {keyword} takes at most one [expression]")
