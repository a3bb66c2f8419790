"""Motor telemetry as arrays: MotorState batches from a recording, put on one time base, and
the motion and current estimates the fits take from them.

Timing conventions, both the simulator's and the protocol's (a sample's values come from one
control cycle): a sample's current is measured at the start of its control period, so it is
the current that drove the period before; motion at sample k (a centred derivative) spans the
periods before and after k, which are driven by the currents of samples k and k+1. So the
current that goes with sample k's motion is the mean of samples k and k+1 (aligned_current).
Fitting samples k with k directly puts half a period of lead between current and motion, which
reads as viscous friction on a chirp.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.signal import savgol_filter

from motion_control.telemetry_messages import FIELDS, clock_offset_ns, telemetry_records
from motor_driver_bridge.protocol import ENCODER_COUNTS, TELEMETRY_DTYPE

STATE_TOPIC = re.compile(r"^/motors/([^/]+)/state$")
MOTION_SOURCES = ("observer", "position")
SMOOTHING_SAMPLES = 21     # Savitzky-Golay window for derivatives of position (21 ms at 1 kHz)
SMOOTHING_ORDER = 3
ALIGN_SEARCH_S = 0.05      # how far the stream alignment looks around the host-time estimate


@dataclass
class MotorSeries:
    """One motor's samples, oldest first: every MotorState array plus a host time per sample."""
    name: str
    host_time_s: np.ndarray
    timestamp_us: np.ndarray
    encoder_raw: np.ndarray
    maxl_position: np.ndarray
    maxl_velocity: np.ndarray
    maxl_accel: np.ndarray
    maxl_jerk: np.ndarray
    obsv_position: np.ndarray
    obsv_velocity: np.ndarray
    obsv_accel: np.ndarray
    vcc_rails: np.ndarray
    vcc_d: np.ndarray
    vcc_q: np.ndarray
    cur_cmd: np.ndarray
    cur_d: np.ndarray
    cur_q: np.ndarray
    cur_q_avg: np.ndarray            # NaN from a protocol 1.2 driver or a recording made before it
    clock_scheduled: bool = False    # host_time_s is the bridge's stream mapping (ROS time of the setpoints)

    @property
    def time_s(self) -> np.ndarray:
        """Driver time in s (the driver's own clock)."""
        return self.timestamp_us.astype(np.float64) * 1e-6

    def __len__(self) -> int:
        return len(self.timestamp_us)


def series_from_batches(name: str, batches: list[tuple[int, object]]) -> MotorSeries:
    """One motor's series from (host stamp ns, MotorState) batches, in any order.

    Samples are sorted by driver time and repeated ones dropped. Each sample's host time is
    its driver time plus the driver clock's offset: the one the bridge scheduled its stream
    with (MotorState.clock_offset_ns, the last batch that carries it), which puts every motor
    on the setpoints' ROS time exactly. Without it (a recording from before the field, or no
    stream yet) the offset is the least over batches of (host stamp - driver time of the
    batch's last sample): a batch can only arrive late (a bridge publishes every
    state_period_s, so the median would be off by half that, differently for each bridge),
    and the least is the transport latency, alike for every bridge."""
    records = [telemetry_records(m) for _, m in batches]
    table = np.concatenate(records) if records else np.zeros(0, dtype=TELEMETRY_DTYPE)
    scheduled = [offset for offset in (clock_offset_ns(m) for _, m in sorted(batches, key=lambda b: b[0]))
                 if offset is not None]
    stamps = [stamp * 1e-9 - float(r["timestamp_us"][-1]) * 1e-6 for (stamp, _), r in zip(batches, records) if len(r)]
    offset = scheduled[-1] * 1e-9 if scheduled else (float(np.min(stamps)) if stamps else 0.0)
    order = np.argsort(table["timestamp_us"], kind="stable")
    times = table["timestamp_us"][order]
    unique = np.concatenate([[True], np.diff(times) > 0]) if len(times) else np.zeros(0, dtype=bool)
    picked = table[order[unique]]
    values = {field: picked[field] for field in FIELDS}
    host = values["timestamp_us"].astype(np.float64) * 1e-6 + offset
    return MotorSeries(name=name, host_time_s=host, clock_scheduled=bool(scheduled), **values)


def read_motor_states(reader, motors=None) -> dict[str, MotorSeries]:
    """Every /motors/<name>/state topic of an open recording.BagReader (or only motors)."""
    topics = {}
    for topic in reader.topics():
        match = STATE_TOPIC.match(topic)
        if match and (motors is None or match.group(1) in motors):
            topics[topic] = match.group(1)
    batches: dict[str, list] = {name: [] for name in topics.values()}
    for message in reader.messages(list(topics)) if topics else ():
        stamp = message.message.header.stamp
        batches[topics[message.topic]].append((stamp.sec * 10**9 + stamp.nanosec, message.message))
    return {name: series_from_batches(name, found) for name, found in batches.items()}


def segments(timestamp_us) -> list[slice]:
    """Runs of samples without a gap (a step over 1.5 x the median interval): lost telemetry
    batches (best-effort QoS) must not be differentiated across."""
    times = np.asarray(timestamp_us, dtype=np.float64)
    if len(times) < 2:
        return [slice(0, len(times))]
    steps = np.diff(times)
    breaks = np.nonzero(steps > 1.5 * np.median(steps))[0] + 1
    edges = [0, *breaks.tolist(), len(times)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def neighbour_mean(values, timestamp_us=None, after: bool = True) -> np.ndarray:
    """Mean of each sample and its next one (after) or its previous one, within runs without
    gaps; a run's end sample without that neighbour keeps its own value."""
    values = np.asarray(values, dtype=float)
    out = values.copy()
    for run in segments(np.arange(len(values)) if timestamp_us is None else timestamp_us):
        part = values[run]
        if len(part) > 1:
            other = np.concatenate([part[1:], part[-1:]]) if after else np.concatenate([part[:1], part[:-1]])
            out[run] = 0.5 * (part + other)
    return out


def aligned_current(current, timestamp_us=None) -> np.ndarray:
    """The current that drives the motion estimated at each sample: mean of samples k, k+1
    (within a run without gaps; a run's last sample keeps its own)."""
    return neighbour_mean(current, timestamp_us, after=True)


def torque_current(series: MotorSeries) -> tuple[np.ndarray, str]:
    """(current, which) paired with sample k's centred motion, as aligned_current does for cur_q:
    from cur_q_avg where the driver reports it (protocol 1.3), the mean of samples k-1 and k (the
    tick averages either side of k); else aligned_current of cur_q.

    Why cur_q_avg: cur_q is one reading at the start of a period, when the position loop has
    just moved the current target, so the mean of two readings is not the current the period
    ran at; on the simulated machine the job refit read that as kt 2-4% high on a and b and 10%
    on e (the q current settles within the first current ticks: the period's mean lies nearer
    its end's reading than its start's). The tick average is what made the torque."""
    averaged = np.asarray(series.cur_q_avg, dtype=float)
    if not (len(averaged) and np.all(np.isfinite(averaged))):
        return aligned_current(series.cur_q, series.timestamp_us), "cur_q"
    return neighbour_mean(averaged, series.timestamp_us, after=False), "cur_q_avg"


def encoder_angle(series: MotorSeries) -> np.ndarray:
    """The rotor angle as the encoder read it (rad, unwrapped): encoder_raw x q is known modulo
    one revolution, so each reading is placed on the revolution obsv_position is in (the
    observer follows the encoder within a fraction of a revolution) once the constant offset
    between the two frames (a circular median) is taken out. No unwrapping across samples:
    a gap in the telemetry (lost best-effort batches) cannot make it skip a revolution.

    Why not obsv_position itself: it is the driver's Kalman estimate, a filter whose position
    response rises above 1 towards its natural frequency (+1% at 100 Hz, +4% at 150 Hz, +8% at
    200 Hz for the simulated driver's 250 Hz); differentiated twice, it reads the acceleration
    transients (and the position loop's ringing, which the current carries too) that much too
    large, and a fit reads that as a kt several percent high."""
    turn = 2.0 * np.pi
    read = np.asarray(series.encoder_raw, dtype=np.float64) * (turn / ENCODER_COUNTS)
    observed = np.asarray(series.obsv_position, dtype=np.float64)
    difference = np.mod(read - observed + np.pi, turn) - np.pi
    offset = float(np.angle(np.median(np.cos(difference)) + 1j * np.median(np.sin(difference))))
    return observed + np.mod(difference - offset + np.pi, turn) - np.pi + offset


def motion_states(series: MotorSeries, source: str = "observer") -> tuple[np.ndarray, np.ndarray]:
    """(speed rad/s, acceleration rad/s^2) per sample.

    observer: the driver's Kalman estimates (obsv_velocity, obsv_accel), the seed's choice.
    position: zero-phase Savitzky-Golay derivatives of obsv_position. The observer's estimates
    lag a little, which a chirp's fit reads as damping (a lag tau looks like m tau w^2 of
    viscous friction); centred smoothing has no lag."""
    if source == "observer":
        return np.asarray(series.obsv_velocity, dtype=float), np.asarray(series.obsv_accel, dtype=float)
    if source != "position":
        raise ValueError(f"motion source must be one of {', '.join(MOTION_SOURCES)}, got {source!r}")
    return smoothed_derivatives(series.timestamp_us, series.obsv_position)


def central_speed(timestamp_us, position) -> np.ndarray:
    """(x[k+1] - x[k-1]) / 2 Ts, run by run (NaN at a run's ends): the speed at each sample with
    no smoothing of its own. The job refit filters the friction this speed drives by its kernel;
    a Savitzky-Golay speed, smoothed once more by that kernel, fitted kt 2-3% low."""
    position = np.asarray(position, dtype=float)
    speed = np.full(len(position), np.nan)
    times = np.asarray(timestamp_us, dtype=np.float64) * 1e-6
    for run in segments(timestamp_us):
        if run.stop - run.start >= 3:
            part, stamps = position[run], times[run]
            inner = np.full(len(part), np.nan)
            inner[1:-1] = (part[2:] - part[:-2]) / (stamps[2:] - stamps[:-2])
            speed[run] = inner
    return speed


def smoothed_derivatives(timestamp_us, position) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivative of position by Savitzky-Golay, run by run (NaN in runs
    shorter than the window)."""
    position = np.asarray(position, dtype=float)
    velocity, acceleration = np.full(len(position), np.nan), np.full(len(position), np.nan)
    step = float(np.median(np.diff(np.asarray(timestamp_us, dtype=np.float64)))) * 1e-6 if len(position) > 1 else 1.0
    for run in segments(timestamp_us):
        if run.stop - run.start >= SMOOTHING_SAMPLES:
            for out, order in ((velocity, 1), (acceleration, 2)):
                out[run] = savgol_filter(position[run], SMOOTHING_SAMPLES, SMOOTHING_ORDER, deriv=order, delta=step)
    return velocity, acceleration


def common_time_base(times: dict[str, np.ndarray], names) -> np.ndarray:
    """The first motor's sample times that every motor's record covers (times per motor, s)."""
    first = times[names[0]]
    start = max(times[n][0] for n in names)
    end = min(times[n][-1] for n in names)
    return first[(first >= start) & (first <= end)]


def on_time_base(values: np.ndarray, times_s: np.ndarray, base: np.ndarray) -> np.ndarray:
    return np.interp(base, times_s, np.asarray(values, dtype=float))


def stream_misfit(series: MotorSeries, due_s: float, interval_s: float, commanded: np.ndarray) -> float:
    """Mean square (rad^2) between the driver's interpolated setpoint (maxl_position) and the
    commanded stream if sample 0 was due at driver time due_s (held before and after)."""
    stream_times = due_s + np.arange(len(commanded)) * interval_s
    gap = np.asarray(series.maxl_position, dtype=float) - np.interp(series.time_s, stream_times, commanded)
    return float(np.mean(gap * gap))


def stream_due_time(series: MotorSeries, interval_s: float, commanded: np.ndarray, guess_s: float) -> float:
    """The driver time (s) at which this motor's stream sample 0 was due: the shift that lays
    the commanded positions over maxl_position, searched within ALIGN_SEARCH_S of guess_s.

    Every bridge maps the same chunk start time to its own driver's clock, so the motors move
    together in stream time; aligning on it is as good as the bridges' clock mapping, where
    host receive stamps are off by each bridge's publishing phase."""
    step = 0.1 * interval_s
    grid = guess_s + np.arange(-ALIGN_SEARCH_S, ALIGN_SEARCH_S + step, step)
    coarse = grid[int(np.argmin([stream_misfit(series, t, interval_s, commanded) for t in grid]))]
    result = minimize_scalar(lambda t: stream_misfit(series, t, interval_s, commanded),
                             bounds=(coarse - step, coarse + step), method="bounded")
    return float(result.x)
