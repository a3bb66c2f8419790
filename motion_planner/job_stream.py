"""Cut a job's move stream into fixed-size chunks for the trajectory topic.

One chunk of look-ahead tells which chunk is the last, so the end-of-job flag rides on the
last real chunk instead of an extra empty one. Memory: one batch plus two chunks.
With the program's points (program_points.py) a chunk also ends at a pause point and starts at
a new M220 factor, and says so.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Iterator

from motion_planner.ingest.moves import MoveBatch
from motion_planner.program_points import PausePoint, Piece, ProgramPoints


@dataclass
class Chunk:
    sequence: int
    moves: MoveBatch
    end_of_job: bool
    pause: PausePoint | None = None       # the chunk ends with this pause point's stop row
    feed_override: float | None = None    # the program's M220 factor from this chunk's first move on


def chunks(batches: Iterable[MoveBatch], size: int, points: ProgramPoints | None = None) -> Iterator[Chunk]:
    """Number the chunks and flag the last one. A job with no moves yields one empty last chunk."""
    previous = None
    sequence = 0
    pieces = points.pieces(batches) if points is not None else (Piece(b) for b in batches)
    for piece in _sized(pieces, size):
        if previous is not None:
            yield Chunk(sequence, previous.moves, False, previous.pause, previous.feed_override)
            sequence += 1
        previous = piece
    if previous is None:
        yield Chunk(sequence, MoveBatch.empty(), True)
    else:
        yield Chunk(sequence, previous.moves, True, previous.pause, previous.feed_override)


def _sized(pieces: Iterable[Piece], size: int) -> Iterator[Piece]:
    """Pieces regrouped into chunks of `size` moves, cut short before a new feed override and
    after a pause point."""
    pending, override = MoveBatch.empty(), None
    for piece in pieces:
        if piece.feed_override is not None:
            if len(pending):
                yield from _flush(pending, size, None, override)
            pending, override = MoveBatch.empty(), piece.feed_override
        pending = pending.concatenate(piece.moves) if len(pending) else piece.moves
        if piece.pause is not None:
            yield from _flush(pending, size, piece.pause, override)
            pending, override = MoveBatch.empty(), None
            continue
        while len(pending) >= size:
            yield Piece(pending.slice(0, size), None, override)
            pending, override = pending.slice(size), None
    if len(pending):
        yield from _flush(pending, size, None, override)


def _flush(moves: MoveBatch, size: int, pause: PausePoint | None, override: float | None) -> Iterator[Piece]:
    """All of moves in chunks of at most size; the first carries the override, the last the pause."""
    starts = range(0, len(moves), size)
    for k, begin in enumerate(starts):
        last = k == len(starts) - 1
        yield Piece(moves.slice(begin, begin + size), pause if last else None, override if k == 0 else None)
