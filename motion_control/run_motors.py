"""Figures of the motors in a run, from what was recorded: tracking error per axis, peak current
required against available per motor, link quality and faults.

Telemetry (MotorState) carries driver time. Each bridge reports on /diagnostics the mapping it
scheduled its last stream with (clock_offset_ns: ROS time of a sample = its driver time plus
that), so a telemetry sample and the setpoint due at the same time are compared exactly as the
driver was told to follow it. Works on deserialised messages (rclpy or rosbags: same fields).
"""
from __future__ import annotations

import math

import numpy as np

from machine_models import kinematics
from machine_models.config import MachineConfig
from machine_models.motor import dq_current_bounds
from motion_control.run_summary import SetpointSeries

GRID_FIELDS = ("obsv_position",)   # compared with the setpoint due at the same time (tracking_errors)
LINK_KEYS = ("crc_errors", "rejected_frames", "drops", "retransmissions", "duplicates", "deadline_misses",
             "heartbeats_missed", "telemetry_lost", "latency_mean_ms", "latency_max_ms", "connections", "faults")


def bridge_diagnostics(arrays) -> dict[str, list[dict]]:
    """{motor: [values of each driver bridge status, oldest first]} from DiagnosticArrays."""
    by_motor: dict[str, list[dict]] = {}
    for array in arrays:
        for status in array.status:
            values = {item.key: item.value for item in status.values}
            if "motor" in values and "crc_errors" in values:
                by_motor.setdefault(values.get("motor", status.name), []).append(dict(values, message=status.message))
    return by_motor


def clock_offsets(diagnostics: dict[str, list[dict]]) -> dict[str, int]:
    """{motor: ns} the last stream (the job) was scheduled with."""
    offsets = {}
    for motor, reports in diagnostics.items():
        known = [int(r["clock_offset_ns"]) for r in reports if "clock_offset_ns" in r]
        if known:
            offsets[motor] = known[-1]
    return offsets


def _telemetry_times(series: SetpointSeries, states: list, offset_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(time order of one motor's samples, their times in s from the stream's sample 0)."""
    stamps = np.concatenate([np.asarray(m.timestamp_us, dtype=np.int64) for m in states])
    order = np.argsort(stamps, kind="stable")
    return order, (stamps[order] * 1000 + offset_ns - series.start_ns) * 1e-9


def _interval(series: SetpointSeries) -> float:
    return float(np.median(np.diff(series.time_s))) if len(series.time_s) > 1 else 1e-3


def on_grid(series: SetpointSeries, states: list, offset_ns: int) -> dict[str, np.ndarray]:
    """One motor's telemetry at the setpoint samples' times (nan where none is within a period)."""
    order, times = _telemetry_times(series, states, offset_ns)
    near = np.clip(np.searchsorted(times, series.time_s), 1, max(len(times) - 1, 1))
    gap = np.minimum(np.abs(times[near - 1] - series.time_s), np.abs(times[near] - series.time_s))
    covered = gap <= _interval(series)
    grid = {}
    for field in GRID_FIELDS:
        values = np.concatenate([np.asarray(getattr(m, field), dtype=np.float64) for m in states])[order]
        grid[field] = np.where(covered, np.interp(series.time_s, times, values), np.nan)
    return grid


def motor_grids(series: SetpointSeries, states_by_motor: dict[str, list], offsets: dict[str, int]):
    """(n, k) arrays of GRID_FIELDS over the setpoint samples, columns in series.actuator_names."""
    shape = (len(series.time_s), len(series.actuator_names))
    grids = {field: np.full(shape, np.nan) for field in GRID_FIELDS}
    for k, motor in enumerate(series.actuator_names):
        states = [m for m in states_by_motor.get(motor, []) if len(m.timestamp_us)]
        if not states or motor not in offsets:
            continue
        for field, values in on_grid(series, states, offsets[motor]).items():
            grids[field][:, k] = values
    return grids


def tracking_errors(series: SetpointSeries, grids, machine: MachineConfig) -> tuple[dict, dict]:
    """(RMS, max) per axis, m: forward kinematics of observed minus commanded actuator positions,
    over the samples every motor reported."""
    error = grids["obsv_position"] - series.positions
    complete = np.all(np.isfinite(error), axis=1)
    if not complete.any():
        return {}, {}
    axis_error = np.asarray(kinematics.forward_kinematics(machine.kinematic_params, error[complete]))
    rms = {name: float(np.sqrt(np.mean(axis_error[:, i] ** 2))) for i, name in enumerate(machine.axis_names)}
    worst = {name: float(np.max(np.abs(axis_error[:, i]))) for i, name in enumerate(machine.axis_names)}
    return rms, worst


AT_LIMIT_FRACTION = 0.99   # a sample whose command is within 1% of what is available sits at the limit


def job_telemetry(series: SetpointSeries, states: list, offset_ns: int, fields) -> dict[str, np.ndarray]:
    """One motor's telemetry samples themselves (not interpolated) that fall within the job's
    setpoint stream, half a period either side, in time order."""
    order, times = _telemetry_times(series, states, offset_ns)
    half = 0.5 * _interval(series)
    inside = (times >= series.time_s[0] - half) & (times <= series.time_s[-1] + half)
    return {field: np.concatenate([np.asarray(getattr(m, field), dtype=np.float64) for m in states])[order][inside]
            for field in fields}


def current_peaks(series: SetpointSeries, states_by_motor: dict[str, list], offsets: dict[str, int],
                  machine: MachineConfig) -> dict[str, dict]:
    """Per motor: the peak current the position loop asked for (cur_cmd), what the nominal motor
    can deliver in that direction at the measured speed, the worst ratio, and how many samples
    sat at the limit. Available current is the exact steady dq winding bound the drivers obey
    (dq_current_bounds, with the measured d current), not the seed's (V - ke w)/Z, which is
    optimistic when braking at speed. Counted on the telemetry samples themselves: on the setpoint
    grid, a saturated sample interpolated with its neighbour reads below the limit, as often as the
    phase of the driver's clock has it (make run's two passes: 13 and 25 there, 41 and 35 here)."""
    peaks = {}
    for k, motor in enumerate(series.actuator_names):
        states = [m for m in states_by_motor.get(motor, []) if len(m.timestamp_us)]
        if not states or motor not in offsets:
            continue
        samples = job_telemetry(series, states, offsets[motor], ("obsv_velocity", "cur_cmd", "cur_d"))
        required = samples["cur_cmd"]
        valid = np.isfinite(required)
        if not valid.any():
            continue
        speed = np.zeros((len(required), len(series.actuator_names)))
        current_d = np.zeros_like(speed)
        speed[:, k], current_d[:, k] = np.nan_to_num(samples["obsv_velocity"]), np.nan_to_num(samples["cur_d"])
        lower, upper = (np.asarray(b)[:, k] for b in dq_current_bounds(machine.motors, speed, current_d))
        available = np.where(required >= 0, upper, -lower)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(available > 0, np.abs(required) / available, np.inf)
        rows = np.flatnonzero(valid)
        peak = rows[np.argmax(np.abs(required[rows]))]
        peaks[motor] = {"required_a": float(abs(required[peak])), "available_a": float(available[peak]),
                        "ratio_max": _finite_or_none(float(np.max(ratio[rows]))),
                        "samples_at_limit": int(np.count_nonzero(ratio[rows] >= AT_LIMIT_FRACTION)),
                        "samples": int(rows.size)}
    return peaks


def link_statistics(diagnostics: dict[str, list[dict]]) -> dict[str, dict]:
    """Per motor: the bridge's last link figures (counted over the whole run), the fullest
    driver buffer seen."""
    figures = {}
    for motor, reports in diagnostics.items():
        last = reports[-1]
        entry = {key: _number(last[key]) for key in LINK_KEYS if key in last}
        fills = [_number(r["buffer_fill"]) for r in reports if "buffer_fill" in r]
        entry["buffer_fill_max"] = max(fills) if fills else 0
        entry["state"] = last.get("state", last.get("message", ""))
        figures[motor] = entry
    return figures


def fault_reports(statuses) -> list[dict]:
    """The /motors/faults reports: faults (ERROR) and recoveries (OK), in order."""
    reports = []
    for status in statuses:
        values = {item.key: item.value for item in status.values}
        reports.append({"motor": status.name, "kind": values.get("kind", ""), "job_id": values.get("job_id", ""),
                        "reason": status.message})
    return reports


def motor_summary(series: SetpointSeries, machine: MachineConfig, states_by_motor: dict[str, list],
                  diagnostic_arrays, fault_statuses) -> dict:
    diagnostics = bridge_diagnostics(diagnostic_arrays)
    offsets = clock_offsets(diagnostics)
    grids = motor_grids(series, states_by_motor, offsets)
    rms, worst = tracking_errors(series, grids, machine)
    return {
        "tracking_error_rms_m": rms,
        "tracking_error_max_m": worst,
        "motor_current_peak": current_peaks(series, states_by_motor, offsets, machine),
        "motor_state_samples": {m: int(sum(len(s.timestamp_us) for s in states)) for m, states in states_by_motor.items()},
        "link_stats": link_statistics(diagnostics),
        "faults": fault_reports(fault_statuses),
    }


def format_motor_summary(summary: dict) -> list[str]:
    lines = []
    if summary.get("tracking_error_rms_m"):
        lines.append("tracking error  " + "  ".join(
            f"{axis}: {summary['tracking_error_rms_m'][axis] * 1e3:.3f} rms, {summary['tracking_error_max_m'][axis] * 1e3:.3f} max mm"
            for axis in summary["tracking_error_rms_m"]))
    if summary.get("motor_current_peak"):
        lines.append("current peak    " + "  ".join(
            f"{m}: {p['required_a']:.2f} of {p['available_a']:.2f} A"
            + (f", {p['samples_at_limit']} samples at the limit" if p.get("samples_at_limit") else "")
            for m, p in summary["motor_current_peak"].items()))
    if summary.get("link_stats"):
        lines.append("link            " + "  ".join(
            f"{m}: {s.get('crc_errors', 0):.0f} crc, {s.get('drops', 0):.0f} drops, "
            f"{s.get('retransmissions', 0):.0f} retx, {s.get('latency_mean_ms', math.nan):.2f} ms"
            for m, s in summary["link_stats"].items()))
    if "faults" in summary:
        faults = [f for f in summary["faults"] if f["kind"] != "recovered"]
        lines.append("faults          " + ("none" if not faults else
                                           "; ".join(f"{f['motor']}: {f['reason']}" for f in faults)))
    return lines


def _finite_or_none(value: float) -> float | None:
    """JSON has no infinity: None where nothing was available (beyond the no-load speed)."""
    return value if math.isfinite(value) else None


def _number(text):
    try:
        value = float(text)
    except (TypeError, ValueError):
        return text
    return int(value) if value.is_integer() else value
