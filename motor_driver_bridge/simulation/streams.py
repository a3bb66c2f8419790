"""Setpoint streams to exercise the simulator with: smooth point-to-point moves, sampled the
way a host streams them (position, velocity, acceleration per actuator at a fixed interval).

Moves follow the minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5 (u = t / T): rest to rest,
continuous acceleration, peak speed 1.875 L / T and peak acceleration 5.77 L / T^2.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from machine_models import kinematics
from machine_models.config import MachineConfig

PEAK_SPEED = 1.875              # peak of ds/du
PEAK_ACCEL = 10.0 / np.sqrt(3)  # peak of d2s/du2


class Stream(NamedTuple):
    """Samples (n_samples, n): positions, velocities, accelerations (axis or actuator units)."""
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


def minimum_jerk(u):
    """(s, ds/du, d2s/du2) of the minimum-jerk profile at u in [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return (u ** 3 * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) ** 2, 60 * u * (1 - u) * (1 - 2 * u))


def move_duration(length_m: float, speed_m_s: float, accel_m_s2: float) -> float:
    """Shortest minimum-jerk move time over length within a peak speed and acceleration."""
    return max(PEAK_SPEED * length_m / speed_m_s, np.sqrt(PEAK_ACCEL * length_m / accel_m_s2), 1e-9)


def axis_moves(points, speed_m_s: float, accel_m_s2: float, interval_s: float, dwell_s: float = 0.0) -> Stream:
    """Rest-to-rest moves through points (n_points, n_axes), sampled every interval_s, with
    dwell_s at rest after each move. The first sample is points[0]."""
    points = np.asarray(points, dtype=float)
    pieces = [Stream(points[:1], np.zeros_like(points[:1]), np.zeros_like(points[:1]))]
    for start, end in zip(points[:-1], points[1:]):
        delta = end - start
        duration = move_duration(float(np.linalg.norm(delta)), speed_m_s, accel_m_s2)
        t = np.arange(1, int(np.ceil((duration + dwell_s) / interval_s)) + 1) * interval_s
        s, ds, dds = minimum_jerk(t / duration)
        pieces.append(Stream(start + s[:, None] * delta, ds[:, None] * delta / duration,
                             dds[:, None] * delta / duration ** 2))
    return Stream(*(np.concatenate(column) for column in zip(*pieces)))


def actuator_stream(machine: MachineConfig, axes: Stream) -> Stream:
    """The same samples in actuator space (theta = M x maps all three, the machine is linear)."""
    return Stream(*(np.asarray(kinematics.inverse_kinematics(machine.kinematic_params, column))
                    for column in axes))
