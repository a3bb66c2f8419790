"""What an ordinary job's recording offers the refit: every motor's measured current beside the
motion that current drove, on the setpoint stream's time grid.

The current is the driver's measured q current over each position tick (cur_q_avg, protocol
1.3; cur_q, one reading per period, from an older driver), paired with the motion it drove by
telemetry.torque_current. cur_cmd would be the position loop's request, not what flowed. The
current also holds the position loop's ringing (around 150 Hz after every acceleration step)
and sensor noise, which no smoothed derivative of position can follow. So the current is seen
through exactly the kernel the acceleration estimate applies: the second difference of
position over ACCEL_SPAN samples is the true acceleration filtered by a triangle kernel
(motor_fit.position_acceleration), and the model is linear in the acceleration, so filtering
the measured current by that triangle keeps the two paired (a Savitzky-Golay smoothing of the
current beside a Savitzky-Golay second derivative does not: their passbands differ, and the
fit read the difference as a kt 14% low); the fit filters the model's friction alike
(job_fit.filtered_currents), so the speed here is each sample's own, unfiltered.

The motion (speed and acceleration of each actuator) comes from one of three sources, because
which one fits better is a measured question (docs/refitting.md gives the figures):
- setpoint: the stream the planner sent (SetpointChunk velocities, and accelerations smoothed
  alike), exactly what the planner's own model is evaluated on, but blind to tracking error;
- encoder: the encoder's readings (encoder_raw, telemetry.encoder_angle) differentiated (the
  motion that happened): speed by a central difference, acceleration by the second difference over
  ACCEL_SPAN samples. Not obsv_position: the driver's Kalman estimate amplifies the transients
  by a few percent (telemetry.encoder_angle), which read as kt that much high;
- observer: the driver's Kalman estimates (obsv_velocity, and obsv_accel smoothed alike; they
  lag a little).

Time: a motor's samples are placed on ROS time by the clock mapping its bridge scheduled the
stream with (MotorState.clock_offset_ns); a recording made before that field falls back to
laying each driver's maxl_position over the commanded stream (fit_recording.aligned_times).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motion_control.setpoint_messages import ChunkArrays
from model_fitting.motor_fit import position_acceleration
from model_fitting.telemetry import (MotorSeries, central_speed, encoder_angle, segments, stream_due_time,
                                    torque_current)

MOTION_SOURCES = ("setpoint", "encoder", "observer")
# samples: the second difference's half span (a 39-tap triangle, 20 ms either side). The fit
# filters the model's friction by the same kernel (job_fit.filtered_currents), so a long span
# costs the friction nothing and keeps the belts' resonance and the position loop's ringing,
# which the rigid model lacks, out of the fit (docs/refitting.md: the span table).
ACCEL_SPAN = 20


@dataclass(frozen=True)
class SetpointStream:
    """Every setpoint sample of a job, in order: the grid the refit works on."""
    job_id: str
    start_s: float                  # ROS time sample 0 was due
    interval_s: float
    actuator_names: tuple[str, ...]
    positions: np.ndarray           # (n, k) rad
    velocities: np.ndarray          # rad/s
    accelerations: np.ndarray       # rad/s^2

    @property
    def times_s(self) -> np.ndarray:
        return self.start_s + self.interval_s * np.arange(len(self.positions))


def stream_of(chunks: list[ChunkArrays], job_id: str | None = None) -> SetpointStream:
    """One job's stream (the last job's when job_id is None) from its chunks, in any order.
    A missing chunk leaves a gap the samples keep (their times come from each chunk's start)."""
    if not chunks:
        raise ValueError("no setpoints: a refit needs the setpoint stream the motors followed")
    job = chunks[-1].job_id if job_id is None else job_id
    mine = sorted((c for c in chunks if c.job_id == job), key=lambda c: c.sequence)
    if not mine:
        raise ValueError(f"no setpoints of job {job!r}")
    first = mine[0]
    for chunk in mine:
        if chunk.actuator_names != first.actuator_names or chunk.interval_s != first.interval_s:
            raise ValueError(f"job {job}: chunk {chunk.sequence} changes the actuators or the sample interval")
    indices = np.concatenate([np.rint((c.start_ns - first.start_ns) * 1e-9 / first.interval_s).astype(int)
                              + np.arange(len(c.positions)) for c in mine])
    count = int(indices.max()) + 1
    tables = []
    for name in ("positions", "velocities", "accelerations"):
        table = np.full((count, len(first.actuator_names)), np.nan)
        table[indices] = np.concatenate([getattr(c, name) for c in mine])
        tables.append(table)
    return SetpointStream(job, first.start_s, first.interval_s, first.actuator_names, *tables)


@dataclass(frozen=True)
class PlanSamples:
    """What the planner sent and what the drivers' position loops asked for, raw, on the stream's
    grid (n, k): the current a plan's prediction misses as the drivers run it
    (job_fit.plan_errors), which is what the planners' current margin must hold in reserve. Not
    filtered: the loop's corrections on top of the plan are exactly what the fit's kernel removes."""
    speed: np.ndarray               # rad/s, the setpoints' velocities
    acceleration: np.ndarray        # rad/s^2, the setpoints' accelerations
    commanded: np.ndarray           # A, the position loop's current request (cur_cmd)


@dataclass(frozen=True)
class JobSamples:
    """Samples on the stream grid (n, k) in the machine's actuator order; NaN where unknown."""
    actuator_names: tuple[str, ...]
    time_s: np.ndarray              # (n,) s from the stream's sample 0
    speed: np.ndarray               # (n, k) rad/s
    acceleration: np.ndarray        # (n, k) rad/s^2
    current: np.ndarray             # (n, k) A, measured (telemetry.torque_current), kernel-filtered
    source: str
    clock: str                      # "scheduled" (MotorState.clock_offset_ns) or "stream alignment"
    kernel: np.ndarray = field(default_factory=lambda: np.ones(1))   # what acceleration and current were
    #                                 filtered by; the fit filters the model's friction by it too
    current_source: str = "cur_q"   # cur_q_avg (protocol 1.3) or cur_q, for every motor
    plan: PlanSamples | None = None  # the plan and the loops' requests, where recorded

    def __len__(self) -> int:
        return len(self.time_s)


def motor_stream_times(series: MotorSeries, stream: SetpointStream) -> tuple[np.ndarray, str]:
    """The motor's sample times in s from the stream's sample 0."""
    if series.clock_scheduled:
        return series.host_time_s - stream.start_s, "scheduled"
    column = stream.positions[:, stream.actuator_names.index(series.name)]
    known = np.isfinite(column)
    guess = stream.start_s - float(series.host_time_s[0] - series.time_s[0])
    if np.ptp(column[known]) == 0.0:
        return series.time_s - guess, "stream alignment"
    due = stream_due_time(series, stream.interval_s, np.interp(np.arange(len(column)), np.nonzero(known)[0],
                                                             column[known]), guess)
    return series.time_s - due, "stream alignment"


def kernel_smoothed(timestamp_us, values, kernel: np.ndarray) -> np.ndarray:
    """values filtered by kernel (centred), run by run; NaN where the kernel runs off a run."""
    values = np.asarray(values, dtype=float)
    out = np.full(len(values), np.nan)
    half = len(kernel) // 2
    for run in segments(timestamp_us):
        if run.stop - run.start > len(kernel):
            filtered = np.convolve(values[run], kernel, mode="same")
            filtered[:half], filtered[len(filtered) - half:] = np.nan, np.nan
            out[run] = filtered
    return out


def grid_smoothed(values: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """kernel_smoothed over the finite runs of a grid column (a lost chunk leaves NaN)."""
    values = np.asarray(values, dtype=float)
    out = np.full(len(values), np.nan)
    index = np.nonzero(np.isfinite(values))[0]
    if len(index):
        out[index] = kernel_smoothed(index, values[index], kernel)   # sample numbers: a missing one is a gap
    return out


def job_samples(actuator_names, series: dict[str, MotorSeries], stream: SetpointStream,
                source: str = "encoder") -> JobSamples:
    """The refit's samples of every actuator, on the stream's grid where every motor recorded."""
    if source not in MOTION_SOURCES:
        raise ValueError(f"motion source must be one of {', '.join(MOTION_SOURCES)}, got {source!r}")
    missing = [name for name in actuator_names if name not in series or len(series[name]) < 2]
    if missing:
        raise ValueError(f"no telemetry of motor(s) {', '.join(missing)}")
    absent = [name for name in actuator_names if name not in stream.actuator_names]
    if absent:
        raise ValueError(f"the setpoint stream has no column for motor(s) {', '.join(absent)}")
    grid = stream.times_s - stream.start_s
    columns = {"speed": [], "acceleration": [], "current": [], "commanded": []}
    clocks, currents = set(), set()
    for name in actuator_names:
        data = series[name]
        times, clock = motor_stream_times(data, stream)
        clocks.add(clock)
        inside = (grid >= times[0]) & (grid <= times[-1])
        angle = encoder_angle(data)
        encoder_accel, kernel = position_acceleration(angle, data.timestamp_us, ACCEL_SPAN)
        paired, which = torque_current(data)
        currents.add(which)
        current = kernel_smoothed(data.timestamp_us, paired, kernel)
        current = np.where(inside, np.interp(grid, times, current), np.nan)
        columns["commanded"].append(np.where(inside, np.interp(grid, times, data.cur_cmd), np.nan))
        # speed as it is (the fit filters the friction it drives), acceleration through the kernel
        if source == "setpoint":
            k = stream.actuator_names.index(name)
            speed, acceleration = stream.velocities[:, k], grid_smoothed(stream.accelerations[:, k], kernel)
        else:
            if source == "encoder":
                measured = (central_speed(data.timestamp_us, angle), encoder_accel)
            else:
                measured = (data.obsv_velocity, kernel_smoothed(data.timestamp_us, data.obsv_accel, kernel))
            speed, acceleration = (np.where(inside, np.interp(grid, times, values), np.nan) for values in measured)
        for key, value in (("speed", speed), ("acceleration", acceleration), ("current", current)):
            columns[key].append(np.asarray(value, dtype=float))
    stacked = {key: np.stack(values, axis=1) for key, values in columns.items()}
    order = [stream.actuator_names.index(name) for name in actuator_names]
    plan = PlanSamples(stream.velocities[:, order], stream.accelerations[:, order], stacked["commanded"])
    return JobSamples(tuple(actuator_names), grid, stacked["speed"], stacked["acceleration"], stacked["current"],
                      source, " and ".join(sorted(clocks)), kernel, " and ".join(sorted(currents)), plan)
