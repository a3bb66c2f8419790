"""The planning loop of a planner node, without ROS: trajectory chunks in, setpoint chunks out,
each released when it falls within the lead time of its start.

Two contracts make it planner-agnostic (`Planner`, `Sampler` below): any planner registered in
motion_planner.planners plugs in, a streaming look-ahead like the trapezoid's or a receding-horizon
solver whose every cycle commits a stretch of motion. The node runs `plan()` (the planning cycle)
in a worker thread and `next_chunk()` on its timer; `lock` guards what both touch (the inbox, the
sampler, the progress), and is never held while the planner works, so a long solve does not
delay the release of chunks already planned.

Times here are job times (s since the job's first sample); the node maps them to ROS time.
"""
from __future__ import annotations

import math
import threading
from collections import deque
import dataclasses
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from motion_planner.ingest.moves import MoveBatch


MIN_FEED_OVERRIDE, MAX_FEED_OVERRIDE = 0.01, 2.0   # 0 % would never finish a move: 1 % is the floor


@dataclass
class SampleChunk:
    """Consecutive setpoint samples, the sampler's output and the content of one SetpointChunk."""
    start_time_s: float          # time of the first sample from the job start
    interval_s: float
    positions: np.ndarray        # (n, n_actuators) rad
    velocities: np.ndarray       # (n, n_actuators) rad/s
    accelerations: np.ndarray    # (n, n_actuators) rad/s^2
    axis_positions: np.ndarray   # (n, n_axes) m
    line: np.ndarray             # (n,) uint32 source line; 0 while at rest in a dwell or after the end
    end_of_job: bool             # the job's last chunk; its last sample is at rest

    ARRAYS = ("positions", "velocities", "accelerations", "axis_positions", "line")   # one row per sample

    @classmethod
    def concatenate(cls, parts: list["SampleChunk"], end_of_job: bool) -> "SampleChunk":
        """Consecutive chunks (each starting where the one before ends) as one."""
        arrays = {name: np.concatenate([getattr(p, name) for p in parts]) for name in cls.ARRAYS}
        return cls(parts[0].start_time_s, parts[0].interval_s, end_of_job=end_of_job, **arrays)

    def __len__(self) -> int:
        return len(self.line)

    @property
    def times(self) -> np.ndarray:
        return self.start_time_s + self.interval_s * np.arange(len(self))

    @property
    def end_time_s(self) -> float:
        """The chunk covers [start_time_s, end_time_s): one interval past its last sample."""
        return self.start_time_s + self.interval_s * len(self)


class PlanPieces(Protocol):
    """Final plan pieces from a planner to its sampler (the trapezoid's Blocks). The set that
    ends the job has end_of_job set; it may be empty."""
    end_of_job: bool

    def __len__(self) -> int: ...


@runtime_checkable
class Planner(Protocol):
    """Moves in, final plan pieces out, one cycle (`step`) at a time.

    step(need_until_s) is one cycle of work: a receding-horizon planner solves and commits motion
    so that its sampler can produce samples up to at least job time need_until_s (as far as the
    path it has allows); a streaming look-ahead (the trapezoid) just hands over what became final
    and ignores the argument. Every call from the schedule comes from one thread.

    The properties are also read by the node's status timer, from another thread, while a cycle
    runs: they must return values the planning thread stored, never compute on state that thread
    is changing."""

    @property
    def name(self) -> str: ...

    @property
    def model_version(self) -> int:
        """Version of the machine model (ModelParams.version) the plan is made with."""

    @property
    def cost(self) -> float:
        """The last cycle's cost (0 for planners without one)."""

    @property
    def constraint_violation(self) -> float | None:
        """Worst required/available current ratio above 1 in the last committed stretch, None
        when the planner does not compute it."""

    @property
    def fallbacks(self) -> int:
        """Windows of this job shipped as a conservative plan instead of the solver's (0 for
        planners that have no solver to distrust)."""

    @property
    def last_fallback(self) -> str:
        """Why the last fallback was taken ('' when none was)."""

    @property
    def pending(self) -> int:
        """Moves taken in whose plan may still change."""

    @property
    def free_slots(self) -> int:
        """Moves that can be added before the planner's buffer is full."""

    @property
    def buffer_size(self) -> int: ...

    @property
    def finished(self) -> bool:
        """finish() was called: the job's last move has been added."""

    def add(self, moves: MoveBatch) -> None: ...

    def finish(self) -> None: ...

    def flush(self) -> None:
        """Commit everything taken in, ending at rest: the path did not arrive in time."""

    def step(self, need_until_s: float) -> PlanPieces: ...

    @property
    def current_margin(self) -> float:
        """Fraction of the drivers' current the plan keeps within."""

    def adopt_model(self, plant, version: int, margin: float | None = None) -> str:
        """Plan with a new machine model (machine_models.inverse_model.Plant) and current margin
        (None: keep the planner's) from the next cycle on, for what is not final yet; returns
        what changed, for the log."""

    def warm_up(self) -> float:
        """Compile what must be compiled before the first job; returns the seconds it took."""


@runtime_checkable
class Sampler(Protocol):
    """Final plan pieces in, time-sampled actuator setpoints out (sample k at k * interval)."""

    @property
    def next_time_s(self) -> float | None:
        """Job time of the next sample to take; None until the first pieces arrive."""

    @property
    def done(self) -> bool:
        """The job's end arrived and every sample has been taken."""

    def add(self, pieces: PlanPieces) -> None: ...

    def available(self) -> int:
        """Samples that can be taken now."""

    def take(self, max_samples: int) -> SampleChunk | None: ...

    def rest_sample(self) -> SampleChunk | None:
        """One sample at rest at the plan's end once everything before it was taken and the plan
        ends at rest with more to come; None otherwise (sample_clock.SampledPlan)."""


@dataclass
class Progress:
    last_sequence: int = -1      # newest trajectory chunk taken in
    published_chunks: int = 0
    planned_time_s: float = 0.0  # job time covered by released setpoints
    end_time_s: float | None = None  # job time of the last sample, once released
    underruns: int = 0


class SetpointSchedule:
    def __init__(self, planner: Planner, sampler: Sampler, chunk_samples: int):
        self.planner = planner
        self.sampler = sampler
        self.chunk_samples = chunk_samples
        self.lock = threading.Lock()
        self.feed_override = 1.0   # JobStatus.feed_override: scales the feeds of moves planned from now on
        self.inbox: deque[tuple[int, MoveBatch, bool]] = deque()
        self.progress = Progress()
        self._expected_sequence = 0
        self._released: deque = deque()  # (start_time_s, interval_s, lines) of released chunks

    def offer(self, sequence: int, moves: MoveBatch, end_of_job: bool) -> bool:
        """A trajectory chunk arrived. Chunks must come in order; a gap is an error, not a skip.
        One that arrived before is dropped (the ingest sends again what the planner has not
        acknowledged in time). Whether it was taken."""
        with self.lock:
            if sequence < self._expected_sequence:
                return False
            if sequence != self._expected_sequence:
                raise ValueError(f"trajectory chunk {sequence} arrived, expected {self._expected_sequence}")
            self._expected_sequence += 1
            self.inbox.append((sequence, moves, end_of_job))
            return True

    def plan(self, job_time_s: float | None = None, lead_s: float = math.inf, cycle_s: float = 0.0) -> None:
        """One planning cycle: what arrived goes into the planner, the planner commits motion up
        to job time job_time_s + lead_s + cycle_s (what the releases need until the next cycle
        ends) and its final pieces go to the sampler.

        job_time_s is None while the job clock is not running (before the start, or offline).
        When it runs and the path has not arrived while the next sample is due within half the
        lead, the planner releases its buffer to rest (an underrun: the machine stops, then
        goes on)."""
        with self.lock:
            arrived = list(self.inbox)
            self.inbox.clear()
        for sequence, moves, end_of_job in arrived:
            self.planner.add(self._overridden(moves))
            if end_of_job:
                self.planner.finish()
        if arrived:
            self.progress.last_sequence = arrived[-1][0]
        need_until_s = (job_time_s or 0.0) + lead_s + cycle_s
        self._hand_over(self.planner.step(need_until_s))
        if job_time_s is not None and self._starving(job_time_s, lead_s):
            self.planner.flush()
            self._hand_over(self.planner.step(need_until_s))
            self.progress.underruns += 1

    def _overridden(self, moves: MoveBatch) -> MoveBatch:
        """Feeds times the operator's override (rapids keep the machine's rapid rate); the
        planners keep every limit, so a feed beyond reach is simply not reached."""
        factor = max(MIN_FEED_OVERRIDE, min(MAX_FEED_OVERRIDE, self.feed_override))
        if factor == 1.0:
            return moves
        return dataclasses.replace(moves, feed=np.where(moves.rapid, moves.feed, moves.feed * factor))

    def _hand_over(self, pieces: PlanPieces) -> None:
        if len(pieces) or pieces.end_of_job:
            with self.lock:
                self.sampler.add(pieces)

    def _starving(self, job_time_s: float, lead_s: float) -> bool:
        with self.lock:
            next_time = self.sampler.next_time_s
            if next_time is None or self.sampler.available() > 0 or self.inbox:
                return False
        return next_time - job_time_s < lead_s / 2 and not self.planner.finished and self.planner.pending > 0

    def next_chunk(self, job_time_s: float, lead_s: float) -> SampleChunk | None:
        """The next setpoint chunk if it is due for release (starts within lead_s of job_time_s)."""
        with self.lock:
            next_time = self.sampler.next_time_s
            if next_time is None or next_time - job_time_s > lead_s:
                return None
            chunk = self.sampler.take(self.chunk_samples)
            if chunk is None:
                return None
            self.progress.published_chunks += 1
            self._released.append((chunk.start_time_s, chunk.interval_s, chunk.line))
            self.progress.planned_time_s = chunk.end_time_s
            if chunk.end_of_job:
                self.progress.end_time_s = chunk.end_time_s
            return chunk

    def rest_sample(self) -> SampleChunk | None:
        """Where the released plan rests, if it has run out at rest (Sampler.rest_sample)."""
        with self.lock:
            return self.sampler.rest_sample()

    def line_at(self, job_time_s: float) -> int:
        """Source line of the released sample due at job_time_s (0 before the first)."""
        with self.lock:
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
        with self.lock:
            return self.sampler.available() > 0
