"""The check summary of a job: validity, located errors, and what the path amounts to."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motion_planner.ingest.errors import ErrorLog, GcodeError
from motion_planner.ingest.moves import MoveBatch


@dataclass
class CheckResult:
    file: str
    ok: bool
    errors: list[GcodeError]        # at most IngestOptions.max_errors of them
    error_count: int                # all of them
    line_count: int
    move_count: int                 # MoveBatch rows, stop rows included
    path_length_m: float            # xyz, rapids included, arcs as linearised
    end_position_m: list[float]     # x, y, z in machine coordinates
    bounds_m: list[list[float]]     # [[xmin, ymin, zmin], [xmax, ymax, zmax]] over all vertices
    ignored: dict[str, int] = field(default_factory=dict)   # accepted, no effect (M204, G64, ...)
    skipped: dict[str, int] = field(default_factory=dict)   # do not move (M104, S, T, ...)
    warned: dict[str, int] = field(default_factory=dict)    # unknown codes skipped by the "warn" policy
    warnings: list[GcodeError] = field(default_factory=list)   # the first place of each warned code
    pauses: list[dict] = field(default_factory=list)   # {"line", "code"}: M0/M1/M600/M601 stop rows
    messages: list[dict] = field(default_factory=list)  # {"line", "kind", "text"}: (print,) (debug,) (msg,)
    feed_overrides: list[dict] = field(default_factory=list)   # {"line", "factor"}: M220, in file order

    def to_json_dict(self) -> dict:
        return {
            "file": self.file, "ok": self.ok,
            "errors": [e.to_json_dict() for e in self.errors], "error_count": self.error_count,
            "line_count": self.line_count, "move_count": self.move_count,
            "path_length_m": self.path_length_m, "end_position_m": self.end_position_m,
            "bounds_m": self.bounds_m, "ignored": dict(self.ignored), "skipped": dict(self.skipped),
            "warned": dict(self.warned), "warnings": [w.to_json_dict() for w in self.warnings],
            "pauses": list(self.pauses), "messages": list(self.messages),
            "feed_overrides": list(self.feed_overrides),
        }


class Summary:
    """Accumulates path length, bounds and end point over a job's batches."""

    def __init__(self, start):
        start = np.asarray(start, dtype=float)[:3]
        self.length = 0.0
        self.moves = 0
        self.low = start.copy()
        self.high = start.copy()
        self.end = start.copy()

    def add(self, batch: MoveBatch) -> None:
        if not len(batch):
            return
        ends = batch.end[:, :3]
        self.length += float(np.sum(batch.xyz_length()))
        self.moves += len(batch)
        self.low = np.minimum(self.low, ends.min(axis=0))
        self.high = np.maximum(self.high, ends.max(axis=0))
        self.end = ends[-1].copy()

    def result(self, log: ErrorLog, line_count: int, ignored=None, skipped=None, **details) -> CheckResult:
        return CheckResult(**details,
            file=log.file, ok=log.total == 0, errors=list(log.errors), error_count=log.total,
            line_count=line_count, move_count=self.moves, path_length_m=self.length,
            end_position_m=self.end.tolist(), bounds_m=[self.low.tolist(), self.high.tolist()],
            ignored=dict(sorted((ignored or {}).items())), skipped=dict(sorted((skipped or {}).items())))
