"""SetpointChunk -> arrays: the one decoder of the setpoint data contract.

A chunk holds samples x actuators, row-major, sample i due at start_time + i * sample_interval_s.
The driver bridges, the run summary and the fitting all decode chunks here (rclpy and rosbags
messages have the same field names). No rclpy import.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ChunkArrays:
    job_id: str
    sequence: int
    start_ns: int                   # ROS time sample 0 is due
    interval_s: float
    actuator_names: tuple[str, ...]
    positions: np.ndarray           # (samples, actuators) rad
    velocities: np.ndarray          # rad/s
    accelerations: np.ndarray       # rad/s^2
    end_of_job: bool
    replace_from_start: bool = False  # replaces every sample sent for start_ns and later (a stop)

    @property
    def start_s(self) -> float:
        return self.start_ns * 1e-9

    def column(self, name: str):
        """(positions, velocities, accelerations) of one actuator; KeyError when it has none."""
        if name not in self.actuator_names:
            raise KeyError(f"chunk {self.sequence} has no column for motor {name}")
        k = self.actuator_names.index(name)
        return self.positions[:, k], self.velocities[:, k], self.accelerations[:, k]

    def times_s(self) -> np.ndarray:
        """ROS time (s) each sample is due."""
        return self.start_s + self.interval_s * np.arange(len(self.positions))


def chunk_arrays(message) -> ChunkArrays:
    names = tuple(message.actuator_names)
    count = len(names)

    def table(values) -> np.ndarray:
        values = np.asarray(values, dtype=np.float64)
        if count == 0 or values.size % count:
            raise ValueError(f"chunk {message.sequence}: {values.size} values do not fill rows of {count} actuators")
        return values.reshape(-1, count)

    positions, velocities, accelerations = table(message.positions), table(message.velocities), table(message.accelerations)
    if not positions.shape == velocities.shape == accelerations.shape:
        raise ValueError(f"chunk {message.sequence}: positions, velocities and accelerations differ in length")
    start = message.start_time
    return ChunkArrays(message.job_id, int(message.sequence), int(start.sec) * 10**9 + int(start.nanosec),
                       float(message.sample_interval_s), names, positions, velocities, accelerations,
                       bool(message.end_of_job), bool(getattr(message, "replace_from_start", False)))
