"""Reading a job file line by line in bounded memory, whatever its size or contents."""
from __future__ import annotations

from typing import Iterator

MAX_LINE = 65536   # characters; a longer line is refused whole, without being held in memory
TOO_LONG = "\x00<line too long>"   # yielded in place of such a line; compared by identity


def read_lines(path: str) -> Iterator[str]:
    """Lines with their newline (universal newlines, UTF-8, a BOM dropped). Undecodable bytes
    come through as lone surrogates (surrogateescape), so each still holds one column."""
    with open(path, encoding="utf-8-sig", errors="surrogateescape", newline=None) as stream:
        read = stream.readline
        while True:
            line = read(MAX_LINE)
            if not line:
                return
            if len(line) == MAX_LINE and line[-1] != "\n":
                while line and line[-1] != "\n":
                    line = read(MAX_LINE)
                yield TOO_LONG
            else:
                yield line


def too_long_message() -> str:
    return f"line of {MAX_LINE} characters or more"
