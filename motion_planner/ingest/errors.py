"""Located job errors: every refusal names the file, the 1-based line and column, and the word."""
from __future__ import annotations

from dataclasses import dataclass

MAX_ERRORS = 1000


@dataclass(frozen=True)
class GcodeError:
    file: str
    line: int
    column: int
    word: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}: {self.message}"

    def to_json_dict(self) -> dict:
        return {"file": self.file, "line": self.line, "column": self.column,
                "word": self.word, "message": self.message}


def summarise(errors: list[GcodeError], total: int, shown: int = 20) -> str:
    """The first `shown` errors, one a line, then '... N more' for the rest of `total`."""
    lines = [str(e) for e in errors[:shown]]
    if total > len(lines):
        lines.append(f"... {total - len(lines)} more")
    return "\n".join(lines)


class JobError(Exception):
    """A job was refused; `errors` holds up to MAX_ERRORS of them, `total` counts them all."""

    def __init__(self, errors: list[GcodeError], total: int | None = None):
        self.errors = list(errors)
        self.total = len(self.errors) if total is None else total
        super().__init__(summarise(self.errors, self.total))


class ErrorLog:
    """Collects errors of one file up to a cap, counting the ones beyond it."""

    def __init__(self, file: str, cap: int = MAX_ERRORS):
        self.file = file
        self.cap = cap
        self.errors: list[GcodeError] = []
        self.total = 0
        self.context = None   # () -> str: where a line runs from, when an RS274NGC program calls or loops
        self.muted = False    # while set, errors are counted in `seen` only (see gcode.run_words)
        self.muted_count = 0
        self.place = None     # (file, line) of a line run from a subroutine file (ngc_program.py)

    @property
    def seen(self) -> int:
        """Errors met, muted ones included: what tells a caller that a step went wrong."""
        return self.total + self.muted_count

    def add(self, line: int, column: int, word: str, message: str) -> None:
        if self.muted:
            self.muted_count += 1
            return
        self.total += 1
        if len(self.errors) < self.cap:
            where = self.context() if self.context is not None else ""
            file, line = self.place or (self.file, line)
            self.errors.append(GcodeError(file, line, max(1, column), word, message + where))

    def put_first(self, error: GcodeError) -> None:
        """An error that explains the others, in front of them."""
        self.total += 1
        self.errors.insert(0, error)
        del self.errors[self.cap:]

    def raise_if_any(self) -> None:
        if self.total:
            raise JobError(self.errors, self.total)

    def overflow_note(self) -> str:
        """'... N more' when the cap cut the list, else ''."""
        extra = self.total - len(self.errors)
        return f"... {extra} more" if extra > 0 else ""
