"""The sample clock every planner's sampler shares: sample k is due at k * interval_s from the
job start; samples up to the end of what was planned can be taken, the one at that end only once
the next piece or the job end is known; the last sample of a job is the first at or after its
end. A sampler subclasses SampledPlan and gives _evaluate(times) -> axis positions, velocities,
accelerations and source lines; the mapping to actuators and the chunking are here, once.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from machine_models.config import MachineConfig
from motion_planner.setpoint_schedule import SampleChunk
from motion_planner.trapezoid.limits import to_actuators


REST_SPEED = 1e-9   # rad/s (m/s on axes): a plan's end slower than this is at rest


class SampledPlan(ABC):
    def __init__(self, machine: MachineConfig, interval_s: float):
        if not interval_s > 0.0:
            raise ValueError(f"interval_s must be > 0, got {interval_s}")
        self.machine = machine
        self.interval_s = float(interval_s)
        self._time_end = 0.0                 # job time at the end of what was planned
        self._next = 0                       # index of the next sample
        self._last: int | None = None        # index of the final sample, once the job end is known
        self._started = False                # anything (a plan piece or the job end) received

    @property
    def planned_time_s(self) -> float:
        """Job time covered by what was received so far."""
        return self._time_end

    @property
    def next_time_s(self) -> float | None:
        """Time of the next sample to take; None until the first piece (or the job end) arrives."""
        return self._next * self.interval_s if self._started else None

    @property
    def done(self) -> bool:
        """The job end was received and every sample has been taken."""
        return self._last is not None and self._next > self._last

    def _end_job(self) -> None:
        """The job ends where the plan ends: its last sample is the first at or after that."""
        self._started = True
        if self._last is None:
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
        chunk = self._chunk(times, end_of_job=self._last == self._next + n - 1)
        self._next += n
        return chunk

    def rest_sample(self) -> SampleChunk | None:
        """Where the plan rests, when every sample before its end has been taken and it ends at
        rest with more to come (a pause point, whose path the ingest holds back; a flush to
        rest): one sample at rest at the plan's end, due with the next sample. None otherwise.
        A stream held there holds the plan's own rest point: the last sample before the end
        lies short of it by up to a dt^2 / 2 (11 um at a pause point)."""
        if self._last is not None or not self._started or self.available() > 0:
            return None
        chunk = self._chunk(np.array([self._time_end]), end_of_job=False)
        if np.any(np.abs(chunk.velocities) > REST_SPEED):
            return None
        return SampleChunk(self._next * self.interval_s, self.interval_s, chunk.positions,
                           np.zeros_like(chunk.velocities), np.zeros_like(chunk.accelerations),
                           chunk.axis_positions, np.zeros(1, np.uint32), False)

    def _chunk(self, times: np.ndarray, end_of_job: bool) -> SampleChunk:
        axis_pos, axis_vel, axis_acc, line = self._evaluate(times)
        actuator = to_actuators(self.machine, np.concatenate([axis_pos, axis_vel, axis_acc]))
        positions, velocities, accelerations = np.split(actuator, 3)
        return SampleChunk(float(times[0]), self.interval_s, positions, velocities, accelerations,
                           axis_pos, line, end_of_job=end_of_job)

    @abstractmethod
    def _evaluate(self, times: np.ndarray):
        """(axis positions, velocities, accelerations (n, n_axes), source lines (n,)) at times."""

    def _last_before_end(self) -> int:
        """Index of the last sample strictly before the end of what was planned: a sample at the
        end itself belongs to the next piece, still unknown."""
        k = math.ceil(self._time_end / self.interval_s) - 1
        while k >= 0 and k * self.interval_s >= self._time_end:
            k -= 1
        while (k + 1) * self.interval_s < self._time_end:
            k += 1
        return k
