"""The planning loop of a planner node, without ROS: trajectory chunks in, setpoint chunks out,
each released when it falls within the lead time of its start. Planner-agnostic: anything with
the TrapezoidPlanner/SetpointSampler interface plugs in.

Times here are job times (s since the job's first sample); the node maps them to ROS time.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from motion_planner.ingest.moves import MoveBatch


@dataclass
class Progress:
    last_sequence: int = -1      # newest trajectory chunk taken in
    published_chunks: int = 0
    planned_time_s: float = 0.0  # job time covered by released setpoints
    end_time_s: float | None = None  # job time of the last sample, once released
    underruns: int = 0


class SetpointSchedule:
    def __init__(self, planner, sampler, chunk_samples: int):
        self.planner = planner
        self.sampler = sampler
        self.chunk_samples = chunk_samples
        self.inbox: deque[tuple[int, MoveBatch, bool]] = deque()
        self.progress = Progress()
        self._expected_sequence = 0
        self._released: deque = deque()  # (start_time_s, interval_s, lines) of released chunks

    def offer(self, sequence: int, moves: MoveBatch, end_of_job: bool) -> None:
        """A trajectory chunk arrived. Chunks must come in order; a gap is an error, not a skip."""
        if sequence != self._expected_sequence:
            raise ValueError(f"trajectory chunk {sequence} arrived, expected {self._expected_sequence}")
        self._expected_sequence += 1
        self.inbox.append((sequence, moves, end_of_job))

    def plan(self) -> None:
        """Move what arrived into the planner and the planner's final blocks into the sampler."""
        while self.inbox:
            sequence, moves, end_of_job = self.inbox.popleft()
            self.planner.add(moves)
            if end_of_job:
                self.planner.finish()
            self.progress.last_sequence = sequence
        blocks = self.planner.pop_final()
        if len(blocks) or blocks.end_of_job:
            self.sampler.add(blocks)

    def next_chunk(self, job_time_s: float, lead_s: float):
        """The next setpoint chunk if it is due for release (starts within lead_s of job_time_s).

        When the path has not arrived and the next sample is due within half the lead, the
        planner releases its buffer to rest (an underrun: the machine stops, then goes on)."""
        due_in = self.sampler.next_time_s - job_time_s
        if due_in > lead_s:
            return None
        chunk = self.sampler.take(self.chunk_samples)
        if chunk is None and due_in < lead_s / 2 and not self.planner.finished and self.planner.pending:
            self.planner.flush()
            self.sampler.add(self.planner.pop_final())
            self.progress.underruns += 1
            chunk = self.sampler.take(self.chunk_samples)
        if chunk is None:
            return None
        self.progress.published_chunks += 1
        self._released.append((chunk.start_time_s, chunk.interval_s, chunk.line))
        self.progress.planned_time_s = chunk.end_time_s
        if chunk.end_of_job:
            self.progress.end_time_s = chunk.end_time_s
        return chunk

    def line_at(self, job_time_s: float) -> int:
        """Source line of the released sample due at job_time_s (0 before the first)."""
        while len(self._released) > 1 and self._released[1][0] <= job_time_s:
            self._released.popleft()
        if not self._released:
            return 0
        start, interval, lines = self._released[0]
        index = int((job_time_s - start) / interval)
        return int(lines[min(max(index, 0), len(lines) - 1)]) if index >= 0 else 0

    @property
    def ready(self) -> bool:
        """Setpoints can be taken: the job clock may start."""
        return self.sampler.available() > 0
