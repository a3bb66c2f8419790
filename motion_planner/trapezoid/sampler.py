"""Streaming sampler: final blocks in, chunks of time-sampled actuator setpoints out.

Sample k is due at k * interval_s from the job start; the last sample is the first at or after
the end of the job, at rest. Positions come from the closed-form profile; velocities and
accelerations are the analytic profile values at the sample instant (not differences of
positions), all mapped to actuators through machine_models.kinematics.inverse_kinematics.
At a corner the path turns instantly, so differences of sampled positions show an
acceleration spike there that the analytic values do not (junction deviation's premise).
"""
from __future__ import annotations

import math

import numpy as np

from machine_models.config import MachineConfig
from motion_planner.setpoint_schedule import SampleChunk
from motion_planner.trapezoid.limits import to_actuators
from motion_planner.trapezoid.profile import REST, Blocks


class SetpointSampler:
    def __init__(self, machine: MachineConfig, interval_s: float = 0.001):
        if not interval_s > 0.0:
            raise ValueError(f"interval_s must be > 0, got {interval_s}")
        self.machine = machine
        self.interval_s = float(interval_s)
        self._blocks = Blocks.empty(machine.n_axes)
        self._begin = np.zeros(0)            # start time of each held block
        self._time_end = 0.0                 # end of the last block received
        self._next = 0                       # index of the next sample
        self._last: int | None = None        # index of the final sample, once the job end is known
        self._rest = np.asarray(machine.start_position_m, float)[:machine.n_axes]
        self._started = False                # anything (blocks or the job end) received

    @property
    def planned_time_s(self) -> float:
        """Job time covered by the blocks received so far."""
        return self._time_end

    @property
    def next_time_s(self) -> float | None:
        """Time of the next sample to take; None until the first blocks (or the job end) arrive."""
        return self._next * self.interval_s if self._started else None

    @property
    def done(self) -> bool:
        """The job end was received and every sample has been taken."""
        return self._last is not None and self._next > self._last

    def add(self, blocks: Blocks) -> None:
        if self._last is not None and len(blocks):
            raise RuntimeError("add() after the end of the job")
        self._started = self._started or bool(len(blocks)) or blocks.end_of_job
        if len(blocks):
            duration = blocks.duration
            begin = self._time_end + np.concatenate([[0.0], np.cumsum(duration[:-1])])
            self._time_end = float(begin[-1] + duration[-1])
            self._blocks = Blocks.concatenate([self._blocks, blocks])
            self._begin = np.concatenate([self._begin, begin])
        if blocks.end_of_job:
            self._last = max(0, math.ceil(self._time_end / self.interval_s - 1e-9))

    def available(self) -> int:
        """Samples that can be taken now."""
        last = self._last if self._last is not None else self._last_before_end()
        return max(0, last - self._next + 1)

    def take(self, max_samples: int) -> SampleChunk | None:
        """Up to max_samples next samples, or None when none can be computed yet."""
        n = min(int(max_samples), self.available())
        if n <= 0:
            return None
        times = (self._next + np.arange(n)) * self.interval_s
        axis_pos, axis_vel, axis_acc, line = self._evaluate(times)
        actuator = to_actuators(self.machine, np.concatenate([axis_pos, axis_vel, axis_acc]))
        positions, velocities, accelerations = np.split(actuator, 3)
        chunk = SampleChunk(float(times[0]), self.interval_s, positions, velocities, accelerations,
                            axis_pos, line, end_of_job=self._last == self._next + n - 1)
        self._next += n
        return chunk

    def _last_before_end(self) -> int:
        """Index of the last sample strictly before the end of the received blocks: a sample at
        the end itself belongs to the next block, still unknown."""
        k = math.ceil(self._time_end / self.interval_s) - 1
        while k >= 0 and k * self.interval_s >= self._time_end:
            k -= 1
        while (k + 1) * self.interval_s < self._time_end:
            k += 1
        return k

    def _evaluate(self, times: np.ndarray):
        if not len(self._blocks):  # a job without moves rests where it starts
            rest = np.broadcast_to(self._rest, (len(times), len(self._rest))).copy()
            zero = np.zeros_like(rest)
            return rest, zero, zero.copy(), np.zeros(len(times), np.uint32)
        blocks = self._blocks
        index = np.maximum(np.searchsorted(self._begin, times, side="right") - 1, 0)
        s, v, a, phase = blocks.evaluate(index, times - self._begin[index])
        unit = blocks.unit[index]
        axis_pos = blocks.start[index] + unit * s[:, None]
        line = np.where(phase != REST, blocks.line[index], 0).astype(np.uint32)
        self._drop_before(int(index[-1]))
        return axis_pos, unit * v[:, None], unit * a[:, None], line

    def _drop_before(self, index: int) -> None:
        """Blocks before `index` are behind every future sample."""
        if index > 0:
            self._blocks = self._blocks.slice(index)
            self._begin = self._begin[index:]


def sample_blocks(machine: MachineConfig, blocks: Blocks, interval_s: float = 0.001,
                  chunk_samples: int = 100_000):
    """Chunks of samples of a whole planned job (blocks.end_of_job set), in order."""
    sampler = SetpointSampler(machine, interval_s)
    sampler.add(blocks)
    while (chunk := sampler.take(chunk_samples)) is not None:
        yield chunk
