"""Where a program itself acts on its job: pause points (M0, M1, M600, M601) and feed overrides
(M220), found in the move stream by their source lines, so the ingest can cut its trajectory
chunks there: a chunk ends with a pause point's stop row (the ingest holds the rest of the path
back until the job is resumed) and a chunk starts with the first move under a new M220 factor
(the ingest sets the job's feed override, which the planner applies to what it plans next,
before it sends that chunk).

A pause point's stop row is the zero-length row the interpreter writes for it (moves.py): the
planners come to rest there. M1 is an optional stop: a pause point only with the optional stop
switch on (LinuxCNC's), else the machine just comes to rest and goes on.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Iterator

import numpy as np

from motion_planner.ingest.moves import MoveBatch

WHAT = {"M0": "program pause", "M1": "optional stop", "M600": "filament change", "M601": "pause"}


@dataclass(frozen=True)
class PausePoint:
    line: int
    code: str
    source: str     # the job file's name, for the reason

    @property
    def reason(self) -> str:
        """What JobStatus.reason says while the job waits there, e.g. 'M600 filament change at
        part.gcode:123'."""
        return f"{self.code} {WHAT.get(self.code, 'pause')} at {self.source}:{self.line}"


@dataclass(frozen=True)
class Piece:
    """A run of consecutive moves; pause: the piece ends with that pause point's stop row;
    feed_override: the piece starts the moves under that M220 factor."""
    moves: MoveBatch
    pause: PausePoint | None = None
    feed_override: float | None = None


class ProgramPoints:
    def __init__(self, pauses: dict[int, str], feed_overrides: list[tuple[int, float]], source: str):
        self.pauses = dict(pauses)                        # line -> code
        self.feed_overrides = sorted(feed_overrides)      # (line, factor), in file order
        self.source = source

    @classmethod
    def from_check(cls, pauses: list[dict], feed_overrides: list[dict], source: str,
                   optional_stop: bool) -> "ProgramPoints":
        """From a check result's pauses ({"line", "code"}) and feed_overrides ({"line", "factor"})."""
        kept = {p["line"]: p["code"] for p in pauses if optional_stop or p["code"] != "M1"}
        return cls(kept, [(o["line"], o["factor"]) for o in feed_overrides], source)

    def pieces(self, batches: Iterable[MoveBatch]) -> Iterator[Piece]:
        """The job's moves cut at its pause points and feed overrides. M220 is a RepRap code,
        whose files run line after line: a factor holds from the first move after its line."""
        next_override = 0
        pause_lines = np.array(sorted(self.pauses), dtype=np.int64)
        for batch in batches:
            cuts: dict[int, tuple[PausePoint | None, float | None]] = {}   # start row -> labels
            line = batch.line
            while next_override < len(self.feed_overrides):
                at_line, factor = self.feed_overrides[next_override]
                row = int(np.searchsorted(line, at_line, side="right"))
                if row >= len(batch):
                    break
                cuts[row] = (None, factor)   # a later M220 before the same move wins
                next_override += 1
            stop_rows = np.flatnonzero(np.all(batch.end == batch.start, axis=1) & (batch.dwell == 0)
                                       & np.isin(line, pause_lines))
            pause_after = {int(r): PausePoint(int(line[r]), self.pauses[int(line[r])], self.source)
                           for r in stop_rows}
            yield from _cut(batch, cuts, pause_after)


def _cut(batch: MoveBatch, override_at: dict, pause_after: dict) -> Iterator[Piece]:
    bounds = sorted({0, len(batch), *override_at, *(r + 1 for r in pause_after)})
    for begin, end in zip(bounds, bounds[1:]):
        override = override_at.get(begin, (None, None))[1]
        yield Piece(batch.slice(begin, end), pause_after.get(end - 1), override)
