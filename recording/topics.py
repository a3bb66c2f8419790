"""Which topics a recording takes: names, globs and regular expressions.

- `/job/status`: exactly that topic.
- `/motors/*/state`: `*` stands for one name segment (no `/`), so per-motor topics match.
- `/motors/**`: `**` stands for anything, `/` included.
- `re:^/motors/[ab]/state$`: a Python regular expression, matched against the whole name.
"""
from __future__ import annotations

import re
from typing import Iterable

REGEX_PREFIX = "re:"
_NAME_CHARS = re.compile(r"^[A-Za-z0-9_/*]+$")

DEFAULT_TOPICS = (
    "/job/trajectory",
    "/job/status",
    "/planner/setpoints",
    "/planner/status",
    "/model/params",
    "/diagnostics",
    "/joint_states",
    "/motors/*/state",
    "/motors/faults",
)


def _glob_regex(pattern: str) -> str:
    parts = re.split(r"(\*\*|\*)", pattern)
    wildcards = {"**": ".*", "*": "[^/]+"}
    return "".join(wildcards.get(part, re.escape(part)) for part in parts)


def compile_pattern(pattern: str) -> re.Pattern:
    """One topic pattern as a regular expression; ValueError names what is wrong with it."""
    if not isinstance(pattern, str) or not pattern:
        raise ValueError(f"topic pattern must be a non-empty string, got {pattern!r}")
    if pattern.startswith(REGEX_PREFIX):
        try:
            return re.compile(pattern[len(REGEX_PREFIX):])
        except re.error as error:
            raise ValueError(f"topic pattern {pattern!r}: bad regular expression: {error}") from None
    if not pattern.startswith("/"):
        raise ValueError(f"topic pattern {pattern!r}: must be an absolute name starting with '/'")
    if not _NAME_CHARS.match(pattern) or "//" in pattern or pattern.endswith("/") or "***" in pattern:
        raise ValueError(f"topic pattern {pattern!r}: only letters, digits, '_', '/' and '*' or '**' "
                         "segments are allowed, with no empty segment")
    return re.compile(_glob_regex(pattern))


class TopicFilter:
    """Matches topic names against a list of patterns (any pattern matching is enough)."""

    def __init__(self, patterns: Iterable[str]):
        self.patterns = tuple(patterns)
        if not self.patterns:
            raise ValueError("at least one topic pattern is needed")
        self._compiled = [compile_pattern(pattern) for pattern in self.patterns]

    def matches(self, topic: str) -> bool:
        return any(regex.fullmatch(topic) for regex in self._compiled)
