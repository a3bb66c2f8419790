"""The ingest's output: batches of straight moves in machine coordinates, SI units.

A job is an iterator of MoveBatch, each a few thousand moves, so memory stays constant on a file
of any size. Consecutive moves are contiguous (end[i] == start[i + 1]), across batches too:
G92 shifts the program's coordinates, never the machine's. Arcs arrive already linearised.

A stop row is a zero-length move (end == start in every column, feed inf, rapid False): the
machine comes to rest there and waits `dwell` s: G4's time, 0 for M0/M1 pauses, M400 and the end
of a G28. The ingest writes no other zero-length rows.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Columns of start/end: x, y, z in m, then e (filament) in m when the job has an extruder.
AXES = ("x", "y", "z", "e")


@dataclass
class MoveBatch:
    start: np.ndarray          # (n, 4) float64, m
    end: np.ndarray            # (n, 4) float64, m
    feed: np.ndarray           # (n,) requested speed along the path, m/s; inf for rapids (G0)
    rapid: np.ndarray          # (n,) bool
    dwell: np.ndarray          # (n,) s: > 0 comes to rest at the end of the move and waits
    line: np.ndarray           # (n,) int64, 1-based source line
    current_scale: np.ndarray  # (n,) float32 in [0, 1]: effort fraction for the optimizing planner
    didt_scale: np.ndarray     # (n,) float32 in [0, 1]

    def __len__(self) -> int:
        return len(self.feed)

    @classmethod
    def empty(cls) -> "MoveBatch":
        return cls.from_arrays(np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0))

    @classmethod
    def from_arrays(cls, start, end, feed, rapid=None, dwell=None, line=None,
                    current_scale=None, didt_scale=None) -> "MoveBatch":
        n = len(feed)
        return cls(
            start=np.asarray(start, dtype=np.float64).reshape(n, 4),
            end=np.asarray(end, dtype=np.float64).reshape(n, 4),
            feed=np.asarray(feed, dtype=np.float64),
            rapid=np.zeros(n, bool) if rapid is None else np.asarray(rapid, bool),
            dwell=np.zeros(n) if dwell is None else np.asarray(dwell, np.float64),
            line=np.zeros(n, np.int64) if line is None else np.asarray(line, np.int64),
            current_scale=np.ones(n, np.float32) if current_scale is None else np.asarray(current_scale, np.float32),
            didt_scale=np.ones(n, np.float32) if didt_scale is None else np.asarray(didt_scale, np.float32),
        )

    def stops(self) -> np.ndarray:
        """(n,) bool: rows that end at rest, by a dwell or as a zero-length stop row."""
        return (self.dwell > 0) | np.all(self.end == self.start, axis=1)

    def xyz_length(self) -> np.ndarray:
        return np.linalg.norm(self.end[:, :3] - self.start[:, :3], axis=1)

    def concatenate(self, other: "MoveBatch") -> "MoveBatch":
        return MoveBatch(*(np.concatenate([a, b]) for a, b in zip(self.fields(), other.fields())))

    def slice(self, begin: int, stop: int | None = None) -> "MoveBatch":
        return MoveBatch(*(a[begin:stop] for a in self.fields()))

    def fields(self) -> tuple[np.ndarray, ...]:
        return (self.start, self.end, self.feed, self.rapid, self.dwell, self.line,
                self.current_scale, self.didt_scale)
