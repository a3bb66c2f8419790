"""G-code tokenizer: one line of text -> words (letter, number, column), comments dropped.

Words are case-insensitive, with or without spaces (`g1x10y10`, `G1 X10 Y10`, `X 10`). Comments:
`;` to the end of the line, `( )` anywhere between words (`(msg,...)` is a comment too). A
RepRap checksum `*nn` (XOR of the bytes before `*`) is verified. A letter without a number is a
flag word (value None), which only G28's axis flags accept. RepRap M-codes take the rest of their
line as parameters (`M862.3 P "MINI"`, `M117 text`): it is not read, except that a G-word in it
is an error, since skipping it would silently drop a move.
"""
from __future__ import annotations

import math
import re
from functools import reduce
from operator import xor
from typing import Callable

from motion_planner.ingest.errors import ErrorLog

MAX_NUMBER = 1e9   # program units; beyond this no machine position makes sense
CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f]")   # newlines are split off by the reader
TOKEN = re.compile(r"[ \t]+|(?P<letter>[A-Za-z])(?:[ \t]*(?P<number>[+-]?(?:\d+\.?\d*|\.\d+)))?")
CHECKSUM = re.compile(r"\*[ \t]*(\d+)[ \t]*(?:;.*)?$")
# A G-code hidden in an M-code's parameters; `g29_before_print_flag` (BambuStudio's M1002) is not.
G_WORD = re.compile(r"(?<![^ \t])[Gg][ \t]*\d+(?:\.\d+)?(?![^ \t;])")
FLAG_END = " \t;(*"
COMMAND = re.compile(r"[A-Za-z][A-Za-z0-9_]*[A-Za-z_][A-Za-z0-9_]*")   # Klipper's GET_POSITION
UNSUPPORTED_CHARS = {
    "#": "parameters (#) are unsupported",
    "[": "expressions ([ ]) are unsupported",
    "]": "expressions ([ ]) are unsupported",
    "<": "named parameters (<name>) are unsupported",
    ")": "')' without '('",
}


class Word:
    __slots__ = ("letter", "value", "column", "text", "rest")

    def __init__(self, letter: str, value: float | None, column: int, text: str):
        self.letter = letter
        self.value = value
        self.column = column
        self.text = text
        self.rest = ""   # an M-code's unread parameters

    def __repr__(self) -> str:
        return f"Word({self.text!r} @{self.column})"


class Tokenizer:
    """Splits lines into words, logging located errors; `owns_rest(m_value)` says which M-codes
    take the rest of their line as parameters."""

    def __init__(self, log: ErrorLog, owns_rest: Callable[[float], bool]):
        self.log = log
        self.owns_rest = owns_rest

    def words(self, text: str, lineno: int) -> list[Word] | None:
        """The line's words, or None when the line holds an error (all of them logged)."""
        control = CONTROL.search(text)
        if control:
            byte = ord(control.group())
            self.log.add(lineno, control.start() + 1, f"\\x{byte:02x}", f"non-text byte 0x{byte:02x}")
            return None
        errors_before = self.log.total
        words: list[Word] = []
        pos, n = 0, len(text)
        while pos < n:
            pos = self._token(text, pos, lineno, words)
        return words if self.log.total == errors_before else None

    def _token(self, text: str, pos: int, lineno: int, words: list[Word]) -> int:
        """Read one token at pos; return where the next one starts."""
        char = text[pos]
        if char == ";":
            return len(text)
        if char == "(":
            return self._paren(text, pos, lineno)
        if char == "*":
            self._checksum(text, pos, lineno)
            return len(text)
        match = TOKEN.match(text, pos)
        if match is None:
            return self._bad_char(text, pos, lineno)
        if match.group("letter") is None:
            return match.end()
        return self._word(text, match, lineno, words)

    def _word(self, text: str, match: re.Match, lineno: int, words: list[Word]) -> int:
        letter, number = match.group("letter").upper(), match.group("number")
        end, column, word_text = match.end(), match.start() + 1, match.group().strip()
        after = text[end:end + 1]
        if letter == "O":
            self.log.add(lineno, column, word_text, "an O-word must begin its line, and O-words run in "
                                                    "LinuxCNC files only (.ngc .nc .tap)")
            return len(text)
        if number is None and after in UNSUPPORTED_CHARS:
            return self._bad_char(text, end, lineno)
        if number is None and after and after not in FLAG_END:
            chunk = _chunk(text, match.start())
            command = not words and COMMAND.fullmatch(chunk)
            message = (f"unknown command {chunk!r} (extended commands are unsupported)" if command
                       else f"malformed number after {letter}")
            return self._malformed(text, match.start(), lineno, message)
        if number is not None and after and (after in ".0123456789" or after in "eE" and _exponent(text, end)):
            what = "exponent notation is not G-code (write the E word apart)" if after in "eE" else "malformed number"
            return self._malformed(text, match.start(), lineno, f"{what}: {_chunk(text, match.start())!r}")
        value = None if number is None else float(number)
        if value is not None and not (math.isfinite(value) and abs(value) <= MAX_NUMBER):
            self.log.add(lineno, column, word_text, f"number out of range (|value| <= {MAX_NUMBER:g}): {word_text}")
            return end
        word = Word(letter, value, column, word_text)
        words.append(word)
        if letter == "M" and value is not None and self.owns_rest(value):
            return self._rest(text, end, lineno, word)
        return end

    def _rest(self, text: str, pos: int, lineno: int, word: Word) -> int:
        """An M-code's parameters: to ';' or a checksum, unread but for G-words."""
        rest = text[pos:]
        semicolon = rest.find(";")
        if semicolon >= 0:
            rest = rest[:semicolon]
        star = rest.rfind("*")
        if star >= 0 and CHECKSUM.match(text, pos + star):
            self._checksum(text, pos + star, lineno)
            rest = rest[:star]
        word.rest = rest.strip()
        g_word = G_WORD.search(rest)
        if g_word:
            column = pos + g_word.start() + 1
            self.log.add(lineno, column, _chunk(text, column - 1),
                         f"G-code after {word.text}'s parameters: put it on a line of its own")
        return len(text)

    def _paren(self, text: str, pos: int, lineno: int) -> int:
        close = text.find(")", pos + 1)
        nested = text.find("(", pos + 1)
        if close < 0:
            self.log.add(lineno, pos + 1, "(", "comment '(' is not closed on its line")
            return len(text)
        if 0 <= nested < close:
            self.log.add(lineno, nested + 1, "(", "nested comment '(' inside '( )'")
            return len(text)
        return close + 1

    def _checksum(self, text: str, pos: int, lineno: int) -> None:
        match = CHECKSUM.match(text, pos)
        word = _chunk(text, pos)
        if match is None:
            self.log.add(lineno, pos + 1, word, "malformed checksum: '*' must be followed by a number and end the line")
            return
        expected = int(match.group(1))
        actual = reduce(xor, text[:pos].encode("utf-8", "surrogateescape"), 0)
        if expected != actual:
            self.log.add(lineno, pos + 1, word, f"bad checksum {expected} (the line's is {actual})")

    def _bad_char(self, text: str, pos: int, lineno: int) -> int:
        char = text[pos]
        if "\udc80" <= char <= "\udcff":
            message = f"non-text byte 0x{ord(char) - 0xdc00:02x}"
        elif char in "+-.0123456789":
            message = "number without a letter"
        else:
            message = UNSUPPORTED_CHARS.get(char, f"unexpected character {char!r}")
        return self._malformed(text, pos, lineno, message)

    def _malformed(self, text: str, pos: int, lineno: int, message: str) -> int:
        """Log an error for the chunk at pos and skip to the next blank (one error a chunk)."""
        chunk = _chunk(text, pos)
        self.log.add(lineno, pos + 1, chunk, message)
        return pos + len(chunk)


def _chunk(text: str, pos: int) -> str:
    """The text from pos to the next blank, comment or end: what an error quotes and skips."""
    end = pos + 1
    while end < len(text) and text[end] not in " \t;(":
        end += 1
    return text[pos:end]


def _exponent(text: str, pos: int) -> bool:
    """True when an 'e' at pos continues a number as an exponent (1e5, 2E-3)."""
    following = text[pos + 1:pos + 2]
    return following != "" and following in "+-0123456789"
