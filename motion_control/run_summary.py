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
    """The setpoints the drivers executed: the chunks in sequence order, where a chunk that
    replaces (a stop on the path, a resume) drops every earlier sample due at or after its
    start; a chunk recorded twice (in two bags of a restarted recorder) counts once."""
    chunks = sorted({c.sequence: c for c in map(chunk_arrays, messages)}.values(), key=lambda c: c.sequence)
    if not chunks:
        raise ValueError("no setpoints were recorded")
    start_ns = chunks[0].start_ns
    times, positions, velocities, accelerations = [], [], [], []
    for chunk in chunks:
        start = (chunk.start_ns - start_ns) * 1e-9
        if chunk.replace_from_start:
            _drop_from(start - 0.5 * chunk.interval_s, times, positions, velocities, accelerations)
        times.append(start + chunk.interval_s * np.arange(len(chunk.positions)))
        positions.append(chunk.positions)
        velocities.append(chunk.velocities)
        accelerations.append(chunk.accelerations)
    sequences = [c.sequence for c in chunks]
    gaps = int(sequences[-1] - sequences[0] + 1 - len(set(sequences)))
    return SetpointSeries(np.concatenate(times), chunks[0].actuator_names, np.vstack(positions),
                          np.vstack(velocities), np.vstack(accelerations), len(chunks), gaps, start_ns)


def _drop_from(time_s: float, times: list, *columns: list) -> None:
    """Cut the series collected so far (lists of per-chunk arrays) before time_s."""
    for index, chunk_times in enumerate(times):
        keep = chunk_times < time_s
        if not keep.all():
            times[index] = chunk_times[keep]
            for column in columns:
                column[index] = column[index][keep]


def before(series: SetpointSeries, end_ns: int) -> SetpointSeries:
    """The samples due before end_ns (ROS time): after a job FAILED, its setpoints are stale,
    whatever a planner still sent, and nothing is computed from them."""
    keep = series.start_ns + np.round(series.time_s * 1e9).astype(np.int64) < end_ns
    if not np.any(keep):
        raise ValueError("no setpoint was due before the job failed")
    return SetpointSeries(series.time_s[keep], series.actuator_names, series.positions[keep],
                          series.velocities[keep], series.accelerations[keep], series.chunks,
                          series.sequence_gaps, series.start_ns)


def path_length(trajectory_messages) -> float:
    """Length (xyz) of the recorded target path: the polylines of every TargetTrajectory chunk,
    each once (the ingest sends again what the planner did not acknowledge in time)."""
    total = 0.0
    seen = set()
    for message in trajectory_messages:
        names = list(message.axis_names)
        if not len(message.feed_limit) or (message.job_id, message.sequence) in seen:
            continue
        seen.add((message.job_id, message.sequence))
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


def planner_summary(statuses, job_id: str) -> dict:
    """What the planner said of the job in its last recorded PlannerStatus: the model version and
    current margin it planned with, and how many of its windows went out as the conservative
    fallback instead of the solver's plan (and why the last did). Empty when none was recorded."""
    own = [status for status in statuses if status.job_id == job_id]
    if not own:
        return {}
    last = own[-1]
    return {"model_version": int(last.model_version), "current_margin": round(float(last.current_margin), 4),
            "planner_fallbacks": int(last.fallbacks), "planner_last_fallback": str(last.last_fallback)}


def format_planner(summary: dict) -> list[str]:
    if "planner_fallbacks" not in summary:
        return []
    line = (f"planner         {summary.get('planner', '')}, model version {summary['model_version']}, "
            f"current margin {summary['current_margin']:.3f}, {summary['planner_fallbacks']} windows on the fallback")
    if summary["planner_last_fallback"]:
        line += f" (last: {summary['planner_last_fallback']})"
    return [line]


def format_summary(summary: dict) -> str:
    baseline = summary.get("trapezoid_job_time_s")
    versus = (f" (the trapezoid plans {baseline:.3f} s for this job: "
              f"{summary['job_time_s'] / baseline:.2f} x)") if baseline else ""
    lines = [
        f"job time        {summary['job_time_s']:.3f} s{versus}",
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
    if summary.get("startup_s") is not None:
        parts = [f"{what} after {summary[key]:.1f} s" for key, what in
                 (("startup_ready_s", "nodes ready"), ("startup_loaded_s", "job loaded"))
                 if summary.get(key) is not None]
        lines.append(f"start-up        {summary['startup_s']:.1f} s (run start to the first setpoint executed"
                     + "".join(f"; {part}" for part in parts) + ")")
    if summary.get("stale_setpoint_samples"):
        lines.append(f"after failure   {summary['stale_setpoint_samples']} setpoint samples due after the "
                     f"failure left out of every figure")
    lines += format_planner(summary)
    if "bag" in summary:
        lines.append(f"bag             {', '.join(summary['bags']) if len(summary.get('bags', [])) > 1 else summary['bag']}")
    return "\n".join(lines)
