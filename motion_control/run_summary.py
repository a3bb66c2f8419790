"""Figures of a finished run, computed from what was recorded (not from what was intended).

Works on deserialised SetpointChunk and TargetTrajectory messages (rclpy or rosbags objects:
same field names), so it summarises a live run's bag or any replayed one alike.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from machine_models import kinematics
from machine_models.config import MachineConfig
from motion_control.setpoint_messages import chunk_arrays


@dataclass
class SetpointSeries:
    time_s: np.ndarray          # (n,) s since the job's first sample
    actuator_names: tuple[str, ...]
    positions: np.ndarray       # (n, k) rad
    velocities: np.ndarray      # (n, k) rad/s
    accelerations: np.ndarray   # (n, k) rad/s^2
    chunks: int
    sequence_gaps: int          # missing chunk numbers: must be 0
    start_ns: int = 0           # ROS time of time_s 0, ns


def series_from_chunks(messages) -> SetpointSeries:
    chunks = sorted((chunk_arrays(m) for m in messages), key=lambda c: c.sequence)
    if not chunks:
        raise ValueError("no setpoints were recorded")
    start_ns = chunks[0].start_ns
    times = [(c.start_ns - start_ns) * 1e-9 + c.interval_s * np.arange(len(c.positions)) for c in chunks]
    sequences = [c.sequence for c in chunks]
    gaps = int(sequences[-1] - sequences[0] + 1 - len(set(sequences)))
    return SetpointSeries(np.concatenate(times), chunks[0].actuator_names, np.vstack([c.positions for c in chunks]),
                          np.vstack([c.velocities for c in chunks]), np.vstack([c.accelerations for c in chunks]),
                          len(chunks), gaps, start_ns)


def path_length(trajectory_messages) -> float:
    """Length (xyz) of the recorded target path: the polylines of every TargetTrajectory chunk."""
    total = 0.0
    for message in trajectory_messages:
        names = list(message.axis_names)
        if not len(message.feed_limit):
            continue
        vertices = np.asarray(message.points, float).reshape(-1, len(names))[:, :3]
        total += float(np.sum(np.linalg.norm(np.diff(vertices, axis=0), axis=1)))
    return total


def axis_states(series: SetpointSeries, machine: MachineConfig):
    """Axis positions, velocities, accelerations (n, n_axes) by the forward kinematics."""
    params = machine.kinematic_params
    return tuple(np.asarray(kinematics.forward_kinematics(params, values))
                 for values in (series.positions, series.velocities, series.accelerations))


def summarize(series: SetpointSeries, machine: MachineConfig, trajectory_messages) -> dict:
    _, axis_velocity, axis_accel = axis_states(series, machine)
    speed = np.linalg.norm(axis_velocity[:, :3], axis=1)
    per_axis = lambda values: {name: float(np.max(np.abs(values[:, i])))
                               for i, name in enumerate(machine.axis_names)}
    per_actuator = lambda values: {name: float(np.max(np.abs(values[:, i])))
                                   for i, name in enumerate(series.actuator_names)}
    return {
        "job_time_s": float(series.time_s[-1] - series.time_s[0]),
        "path_length_m": path_length(trajectory_messages),
        "peak_speed_m_s": float(np.max(speed)),
        "peak_axis_velocity_m_s": per_axis(axis_velocity),
        "peak_axis_accel_m_s2": per_axis(axis_accel),
        "peak_actuator_velocity_rad_s": per_actuator(series.velocities),
        "peak_actuator_accel_rad_s2": per_actuator(series.accelerations),
        "setpoint_samples": int(len(series.time_s)),
        "setpoint_chunks": series.chunks,
        "setpoint_sequence_gaps": series.sequence_gaps,
    }


def format_summary(summary: dict) -> str:
    lines = [
        f"job time        {summary['job_time_s']:.3f} s",
        f"path length     {summary['path_length_m'] * 1e3:.1f} mm",
        f"peak speed      {summary['peak_speed_m_s'] * 1e3:.1f} mm/s",
        "peak per axis   " + "  ".join(
            f"{n}: {summary['peak_axis_velocity_m_s'][n] * 1e3:.1f} mm/s, "
            f"{summary['peak_axis_accel_m_s2'][n]:.2f} m/s^2" for n in summary["peak_axis_velocity_m_s"]),
        "peak per motor  " + "  ".join(
            f"{n}: {summary['peak_actuator_velocity_rad_s'][n]:.1f} rad/s, "
            f"{summary['peak_actuator_accel_rad_s2'][n]:.0f} rad/s^2"
            for n in summary["peak_actuator_velocity_rad_s"]),
        f"setpoints       {summary['setpoint_samples']} samples in {summary['setpoint_chunks']} chunks",
    ]
    if "bag" in summary:
        lines.append(f"bag             {summary['bag']}")
    return "\n".join(lines)
