"""Streaming sampler: final blocks in, chunks of time-sampled actuator setpoints out.

Sample k is due at k * interval_s from the job start; the last sample is the first at or after
the end of the job, at rest. Positions come from the closed-form profile; velocities and
accelerations are the analytic profile values at the sample instant (not differences of
positions), all mapped to actuators through machine_models.kinematics.inverse_kinematics.
At a corner the path turns instantly, so differences of sampled positions show an
acceleration spike there that the analytic values do not (junction deviation's premise).
"""
from __future__ import annotations

import numpy as np

from machine_models.config import MachineConfig
from motion_planner.sample_clock import SampledPlan
from motion_planner.trapezoid.profile import REST, Blocks


class SetpointSampler(SampledPlan):
    def __init__(self, machine: MachineConfig, interval_s: float = 0.001):
        super().__init__(machine, interval_s)
        self._blocks = Blocks.empty(machine.n_axes)
        self._begin = np.zeros(0)            # start time of each held block
        self._rest = np.asarray(machine.start_position_m, float)[:machine.n_axes]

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
            self._end_job()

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
