"""Cut a job's move stream into fixed-size chunks for the trajectory topic.

One chunk of look-ahead tells which chunk is the last, so the end-of-job flag rides on the
last real chunk instead of an extra empty one. Memory: one batch plus two chunks.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Iterator

from motion_planner.ingest.moves import MoveBatch


@dataclass
class Chunk:
    sequence: int
    moves: MoveBatch
    end_of_job: bool


def rechunk(batches: Iterable[MoveBatch], size: int) -> Iterator[MoveBatch]:
    """Regroup batches of any size into batches of exactly `size` moves (the last may be shorter)."""
    pending = MoveBatch.empty()
    for batch in batches:
        pending = pending.concatenate(batch) if len(pending) else batch
        while len(pending) >= size:
            yield pending.slice(0, size)
            pending = pending.slice(size)
    if len(pending):
        yield pending


def chunks(batches: Iterable[MoveBatch], size: int) -> Iterator[Chunk]:
    """Number the chunks and flag the last one. A job with no moves yields one empty last chunk."""
    previous = None
    sequence = 0
    for moves in rechunk(batches, size):
        if previous is not None:
            yield Chunk(sequence, previous, False)
            sequence += 1
        previous = moves
    yield Chunk(sequence, previous if previous is not None else MoveBatch.empty(), True)
