"""MoveBuffer: rows of moves gathered as Python tuples, handed out as fixed-size MoveBatch.

A row is (x, y, z, e, feed, dwell, line, rapid) with the end point only: each move starts where
the one before ended, so start columns are built when a batch is cut. Appending tuples to a list
and converting once per batch is several times cheaper than writing numpy rows one by one.
"""
from __future__ import annotations

from typing import Iterator

import numpy as np

from motion_planner.ingest.moves import MoveBatch

INF = float("inf")


class MoveBuffer:
    def __init__(self, start, batch_size: int, current_scale: float = 1.0, didt_scale: float = 1.0):
        self.rows: list = []
        self.last = np.asarray(start, dtype=np.float64).reshape(4)
        self.batch_size = int(batch_size)
        self.current_scale = current_scale
        self.didt_scale = didt_scale
        self.pending: Iterator[list] | None = None   # row chunks of a long arc, drawn lazily

    def full(self) -> bool:
        return len(self.rows) >= self.batch_size or self.pending is not None

    def settle(self) -> None:
        """Draw the pending arc whole, so that a row appended next comes after it."""
        while self.pending is not None:
            self._draw()

    def take(self) -> MoveBatch | None:
        """One batch of exactly batch_size rows, or None when fewer are left (after the pending
        arc is drawn)."""
        while self.pending is not None and len(self.rows) < self.batch_size:
            self._draw()
        if len(self.rows) < self.batch_size:
            return None
        return self._cut(self.batch_size)

    def _draw(self) -> None:
        chunk = next(self.pending, None)
        if chunk is None:
            self.pending = None
        else:
            self.rows.extend(chunk)

    def rest(self) -> MoveBatch | None:
        """Whatever is left at the end of the job, or None."""
        self.settle()
        return self._cut(len(self.rows)) if self.rows else None

    def _cut(self, n: int) -> MoveBatch:
        table = np.array(self.rows[:n], dtype=np.float64).reshape(n, 8)
        del self.rows[:n]
        end = table[:, :4]
        start = np.empty_like(end)
        start[0] = self.last
        start[1:] = end[:-1]
        self.last = end[-1].copy()
        return MoveBatch(
            start=start, end=np.ascontiguousarray(end), feed=table[:, 4].copy(),
            rapid=table[:, 7] != 0.0, dwell=table[:, 5].copy(), line=table[:, 6].astype(np.int64),
            current_scale=np.full(n, self.current_scale, np.float32),
            didt_scale=np.full(n, self.didt_scale, np.float32))
