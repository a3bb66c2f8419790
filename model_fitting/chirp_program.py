"""The chirp test on one axis (seed 5.5.2): a position setpoint stream that moves the axis from
where it stands to the middle of its travel, sweeps a sine of rising frequency around it, and
comes to rest there.

    x(t) = centre + A w(t) sin(phi(t))

phi is a linear or logarithmic sweep from start_hz to end_hz; w(t) rises from 0 to 1 and falls
back with quintic smoothstep tapers, whose first and second derivatives vanish at the ends, so
the stream starts and ends at rest (position, velocity and acceleration). Velocities and
accelerations are the exact derivatives (product and chain rule), sampled at the setpoint interval, and
go to actuator space through machine_models.kinematics. Before anything is streamed the whole
path is checked against the workspace and, through machine_models.inverse_model.current_excess,
against what the nominal motors can deliver within the machine's model margin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from machine_models import kinematics
from machine_models.config import MachineConfig
from machine_models.inverse_model import current_excess, plant_from_machine
from model_fitting.characterisation import finite_positive, refuse_if

SWEEPS = ("linear", "log")
MIN_SAMPLES_PER_CYCLE = 10
QUINTIC_PEAK_SPEED = 1.875        # x 'distance / time' for a rest-to-rest quintic
QUINTIC_PEAK_ACCEL = 5.7735       # x 'distance / time^2'
APPROACH_MARGIN = 1.25
WORKSPACE_SLACK_M = 1e-9


@dataclass(frozen=True)
class ChirpTest:
    axis: str
    amplitude_m: float
    start_hz: float
    end_hz: float
    duration_s: float
    sweep: str
    taper_s: float
    sample_interval_s: float
    centre_m: np.ndarray              # (n_axes,)
    chirp_start_s: float              # the approach before it, the chirp proper from here
    times_s: np.ndarray               # (n,) from the first sample
    axis_positions: np.ndarray        # (n, n_axes) m
    axis_velocities: np.ndarray
    axis_accelerations: np.ndarray
    actuator_positions: np.ndarray    # (n, n_actuators) rad
    actuator_velocities: np.ndarray
    actuator_accelerations: np.ndarray

    def as_dict(self) -> dict:
        """The parameters (not the samples), for the recording and the report."""
        return {"axis": self.axis, "amplitude_m": self.amplitude_m, "start_hz": self.start_hz,
                "end_hz": self.end_hz, "duration_s": self.duration_s, "sweep": self.sweep,
                "taper_s": self.taper_s, "sample_interval_s": self.sample_interval_s,
                "centre_m": self.centre_m.tolist(), "chirp_start_s": self.chirp_start_s,
                "samples": len(self.times_s)}


def smoothstep(u, order: int = 0) -> np.ndarray:
    """6u^5 - 15u^4 + 10u^3 on [0, 1] (order 0) or its first or second derivative, clamped:
    0 and 1 with zero slope and curvature at the ends."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    if order == 0:
        return u * u * u * (u * (6.0 * u - 15.0) + 10.0)
    if order == 1:
        return 30.0 * u * u * (u - 1.0) ** 2
    return 60.0 * u * (2.0 * u - 1.0) * (u - 1.0)


def sweep_phase(t, start_hz: float, end_hz: float, duration_s: float, sweep: str):
    """(phi, phi', phi'') at t: instantaneous frequency from start_hz at 0 to end_hz at duration_s."""
    t = np.asarray(t, dtype=float)
    if sweep == "linear":
        rate = (end_hz - start_hz) / duration_s
        frequency = start_hz + rate * t
        phase = 2.0 * np.pi * (start_hz * t + 0.5 * rate * t * t)
        return phase, 2.0 * np.pi * frequency, np.full_like(t, 2.0 * np.pi * rate)
    growth = np.log(end_hz / start_hz) / duration_s
    frequency = start_hz * np.exp(growth * t)
    phase = 2.0 * np.pi * (frequency - start_hz) / growth
    return phase, 2.0 * np.pi * frequency, 2.0 * np.pi * growth * frequency


def window(t, duration_s: float, taper_s: float):
    """(w, w', w''): the product of a rising and a falling smoothstep taper."""
    rise = [smoothstep(np.asarray(t) / taper_s, k) / taper_s ** k for k in range(3)]
    fall = [smoothstep((duration_s - np.asarray(t)) / taper_s, k) * (-1.0 / taper_s) ** k for k in range(3)]
    return (rise[0] * fall[0], rise[1] * fall[0] + rise[0] * fall[1],
            rise[2] * fall[0] + 2.0 * rise[1] * fall[1] + rise[0] * fall[2])


def chirp_offset(t, amplitude_m, start_hz, end_hz, duration_s, sweep, taper_s):
    """(x, x', x'') of A w(t) sin(phi(t)), m: the chirp's displacement from its centre."""
    w, w1, w2 = window(t, duration_s, taper_s)
    phase, p1, p2 = sweep_phase(t, start_hz, end_hz, duration_s, sweep)
    sine, cosine = np.sin(phase), np.cos(phase)
    s1 = cosine * p1
    s2 = cosine * p2 - sine * p1 * p1
    return (amplitude_m * w * sine, amplitude_m * (w1 * sine + w * s1),
            amplitude_m * (w2 * sine + 2.0 * w1 * s1 + w * s2))


def approach_time(machine: MachineConfig, distance_m: np.ndarray) -> float:
    """The time of a quintic move over distance_m (per axis) within the axis limits and the
    actuator speed limits, with margin."""
    distance = np.abs(distance_m)
    if not np.any(distance > 0):
        return 0.0
    by_speed = QUINTIC_PEAK_SPEED * distance / machine.limits.max_velocity_m_s
    by_accel = np.sqrt(QUINTIC_PEAK_ACCEL * distance / machine.limits.max_accel_m_s2)
    turns = np.abs(np.asarray(kinematics.inverse_kinematics(machine.kinematic_params, distance_m)))
    limits = machine.limits.actuator_max_velocity_rad_s
    by_actuator = [QUINTIC_PEAK_SPEED * turn / limit for turn, limit in zip(turns, limits) if limit > 0]
    return APPROACH_MARGIN * float(max(by_speed.max(), by_accel.max(), *by_actuator))


def default_centre(machine: MachineConfig, axis_index: int, start_m: np.ndarray) -> np.ndarray:
    """The start position with the chirped axis moved to the middle of its travel (xyz only)."""
    centre = np.array(start_m, dtype=float)
    if axis_index < 3:
        centre[axis_index] = 0.5 * (machine.workspace_min_m[axis_index] + machine.workspace_max_m[axis_index])
    return centre


def _parameter_reasons(machine, axis, amplitude_m, start_hz, end_hz, duration_s, sweep, taper_s,
                       sample_interval_s) -> list[str]:
    reasons = []
    if axis not in machine.axis_names:
        reasons.append(f"no axis {axis!r} in {machine.name} (axes: {', '.join(machine.axis_names)})")
    for name, value in (("amplitude_m", amplitude_m), ("start_hz", start_hz), ("end_hz", end_hz),
                        ("duration_s", duration_s), ("taper_s", taper_s), ("sample_interval_s", sample_interval_s)):
        reasons += finite_positive(name, value)
    if sweep not in SWEEPS:
        reasons.append(f"sweep must be one of {', '.join(SWEEPS)}, got {sweep!r}")
    if reasons:
        return reasons
    if end_hz <= start_hz:
        reasons.append(f"end_hz {end_hz:g} must exceed start_hz {start_hz:g}")
    if end_hz * MIN_SAMPLES_PER_CYCLE * sample_interval_s > 1.0:
        reasons.append(f"end_hz {end_hz:g} needs at least {MIN_SAMPLES_PER_CYCLE} samples per cycle: "
                       f"at most {1.0 / (MIN_SAMPLES_PER_CYCLE * sample_interval_s):g} Hz at this sample interval")
    if duration_s * start_hz < 1.0:
        reasons.append(f"duration_s {duration_s:g} holds less than one cycle of start_hz {start_hz:g}")
    if 2.0 * taper_s > duration_s:
        reasons.append(f"taper_s {taper_s:g} must be at most half of duration_s {duration_s:g}")
    return reasons


def _workspace_reasons(machine: MachineConfig, positions: np.ndarray) -> list[str]:
    reasons = []
    for k, name in enumerate(machine.axis_names[:3]):
        low, high = positions[:, k].min(), positions[:, k].max()
        if low < machine.workspace_min_m[k] - WORKSPACE_SLACK_M or high > machine.workspace_max_m[k] + WORKSPACE_SLACK_M:
            reasons.append(f"axis {name} would span {low:.4g}..{high:.4g} m, outside the workspace "
                           f"{machine.workspace_min_m[k]:g}..{machine.workspace_max_m[k]:g} m")
    return reasons


def _current_reasons(machine: MachineConfig, velocities, accelerations, times) -> list[str]:
    excess = np.asarray(current_excess(plant_from_machine(machine), velocities, accelerations,
                                       machine.limits.model_margin))
    reasons = []
    for k, name in enumerate(machine.actuator_names):
        worst = int(np.argmax(excess[:, k]))
        if excess[worst, k] > 0:
            reasons.append(f"motor {name} would need {excess[worst, k]:.3g} A more than "
                           f"{machine.limits.model_margin:g} x what it can deliver at t = {times[worst]:.3f} s "
                           "(lower amplitude_m or end_hz)")
    return reasons


def _actuator_speed_reasons(machine: MachineConfig, actuator_velocities: np.ndarray) -> list[str]:
    """The configured per-actuator speed limits (0 = none)."""
    peaks = np.abs(actuator_velocities).max(axis=0)
    limits = machine.limits.actuator_max_velocity_rad_s
    return [f"motor {name} would reach {peak:.4g} rad/s, above its limit {limit:g} rad/s"
            for name, peak, limit in zip(machine.actuator_names, peaks, limits) if 0 < limit < peak]


def chirp_test(machine: MachineConfig, axis: str, amplitude_m: float, start_hz: float, end_hz: float,
               duration_s: float, sweep: str = "linear", start_m=None, centre_m=None, taper_s: float | None = None,
               sample_interval_s: float = 0.001) -> ChirpTest:
    """The setpoint stream of a chirp on one axis, from start_m (default: the machine's start).

    Refused (RoutineError, every reason): an unknown axis or sweep, non-positive values, too few
    samples per cycle at end_hz, less than one cycle at start_hz, tapers longer than half the
    chirp, a path leaving the workspace, currents beyond the model margin, or motor speeds
    beyond the configured actuator limits."""
    start = np.array(machine.start_position_m if start_m is None else start_m, dtype=float)
    taper = min(0.2 * duration_s, 1.0 / start_hz) if taper_s is None and _positive(duration_s, start_hz) else taper_s
    reasons = _parameter_reasons(machine, axis, amplitude_m, start_hz, end_hz, duration_s, sweep, taper,
                                 sample_interval_s)
    if len(start) != machine.n_axes:
        reasons.append(f"start_m must hold {machine.n_axes} values, got {len(start)}")
    refuse_if("chirp test", reasons)
    index = machine.axis_names.index(axis)
    centre = default_centre(machine, index, start) if centre_m is None else np.array(centre_m, dtype=float)
    approach = approach_time(machine, centre - start)
    times = np.arange(int(math.ceil((approach + duration_s) / sample_interval_s)) + 1) * sample_interval_s
    states = _axis_states(times, start, centre, index, approach,
                          (amplitude_m, start_hz, end_hz, duration_s, sweep, taper))
    reasons = _workspace_reasons(machine, np.vstack([states[0], start[None, :]]))
    reasons += _current_reasons(machine, states[1], states[2], times)
    params = machine.kinematic_params
    actuators = [np.asarray(kinematics.inverse_kinematics(params, s)) for s in states]
    reasons += _actuator_speed_reasons(machine, actuators[1])
    refuse_if("chirp test", reasons)
    return ChirpTest(axis, float(amplitude_m), float(start_hz), float(end_hz), float(duration_s), sweep,
                     float(taper), float(sample_interval_s), centre, approach, times, *states, *actuators)


def _positive(*values) -> bool:
    return all(not finite_positive("value", v) for v in values)


def _axis_states(times, start, centre, index, approach_s, chirp):
    """(positions, velocities, accelerations), each (n, n_axes): the approach then the chirp."""
    if approach_s > 0:
        progress = [smoothstep(times / approach_s, k) / approach_s ** k for k in range(3)]
    else:
        progress = [np.ones_like(times), np.zeros_like(times), np.zeros_like(times)]
    chirping = times >= approach_s
    offset = [np.where(chirping, part, 0.0) for part in chirp_offset(np.maximum(times - approach_s, 0.0), *chirp)]
    travel = centre - start
    axis_unit = np.eye(len(start))[index]
    states = []
    for order in range(3):
        base = start if order == 0 else np.zeros_like(start)
        states.append(base[None, :] + progress[order][:, None] * travel[None, :]
                      + offset[order][:, None] * axis_unit[None, :])
    return tuple(states)
