"""What a recording says about a stop (issue 9 section 4): from the bag alone, given the
moment a fault was injected, the time to detection, the time to rest, the largest deviation
from the planned path during the stop, Z moving without a command, and stale setpoints.

Pure: works on deserialised messages (rosbags or rclpy objects, same field names) and on the
bag through recording.reader; no rclpy. Times are ROS time in ns (the system clock: the graph
runs on wall time), so a fault injected by another process at time.time_ns() lines up.

- Detection: the first sign after the fault that the graph reacts: a fault on /motors/faults,
  a /job/status that leaves RUNNING, or a setpoint chunk that replaces what was sent (the halt).
- Rest: the first time after detection from which every measured axis stays below 1 mm/s
  (xyz speed and the extruder's) until the telemetry ends (or the job resumes).
- Path deviation: distance of the measured tool point (forward kinematics of the drivers'
  observer positions) to the planned polyline (/job/trajectory), from detection to rest.
- Z without a command: the largest |z measured - z commanded| after detection, the commanded
  z being the last setpoint stream (halts replace what they supersede), held after its end.
- Stale setpoints: samples of chunks published after the job was FAILED or CANCELLED (in flight
  when the planner learnt it), and of those the ones a driver executed: its interpolated
  setpoint (MotorState.maxl_position) met the stale sample at its due time while it moved
  away from where the driver came to rest.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from machine_models.config import MachineConfig
from motion_control.telemetry_messages import sample_times_ns
from motion_planner import job_states

REST_SPEED_M_S = 1e-3
ENDED_EARLY_NS = 500_000_000    # telemetry that ends this long before the rest is a silent bridge's
# Speed from the observer's positions over this window: its velocity estimate is noisy by
# 1-2 mm/s at rest (the 14-bit encoder's steps), its position by about 1 um.
SPEED_WINDOW_S = 0.01
STOP_STATES = {job_states.FAILED, job_states.PAUSED, job_states.STOPPING, job_states.CANCELLED}
ENDED_BADLY = {job_states.FAILED, job_states.CANCELLED}   # their setpoints are stale afterwards


@dataclass
class StopEvidence:
    detection_ms: float        # fault -> first reaction; nan when none was recorded
    detected_by: str
    rest_ms: float             # detection -> at rest; nan when the telemetry does not show it
    deviation_mm: float        # largest distance from the planned path from detection to rest
    z_drift_mm: float          # after detection, the farthest z went outside what it was commanded
    stale_samples: int         # of chunks published after the job was FAILED or CANCELLED
    stale_executed: int        # of those, samples a driver followed (its setpoint met them, moving)
    measured_axes: tuple[str, ...]
    final_state: int           # the job's last recorded JobStatus.state (-1: none)
    job_fault: str             # JobStatus.fault of the last status

    def as_dict(self) -> dict:
        data = asdict(self)
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in data.items()}


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass
class Telemetry:
    """Each actuator's observer samples on ROS time: name -> (t_ns, position rad, velocity rad/s)."""
    series: dict

    @classmethod
    def from_messages(cls, messages) -> Telemetry:
        parts: dict[str, list] = {}
        for message in messages:
            if not len(message.timestamp_us):
                continue
            # The batch's stamp is when its last sample was received: the fallback without a clock offset.
            t_ns = sample_times_ns(message, stamp_ns(message.header.stamp))
            maxl = getattr(message, "maxl_position", message.obsv_position)
            parts.setdefault(message.actuator_name, []).append(
                (t_ns, np.asarray(message.obsv_position, float), np.asarray(message.obsv_velocity, float),
                 np.asarray(maxl, float)))
        series = {}
        for name, chunks in parts.items():
            t = np.concatenate([c[0] for c in chunks])
            order = np.argsort(t, kind="stable")
            series[name] = tuple([t[order]] + [np.concatenate([c[i] for c in chunks])[order] for i in (1, 2, 3)])
        return cls(series)

    def axes(self, machine: MachineConfig, step_ns: int = 1_000_000):
        """(t_ns grid, axis positions (n, axes), axis velocities (n, axes), measured-axis mask):
        on the span every actuator with telemetry covers; an axis is measured when every
        actuator it depends on was recorded."""
        names = list(machine.actuator_names)
        recorded = [name in self.series and len(self.series[name][0]) > 1 for name in names]
        if not any(recorded):
            present = recorded
        else:   # an actuator whose telemetry ended long before the others' (its bridge died) is left out
            last = max(self.series[n][0][-1] for n, r in zip(names, recorded) if r)
            present = [r and self.series[n][0][-1] >= last - ENDED_EARLY_NS for n, r in zip(names, recorded)]
        if not any(present):
            return np.zeros(0, np.int64), np.zeros((0, len(machine.axis_names))), None, np.zeros(0, bool)
        start = max(self.series[n][0][0] for n, p in zip(names, present) if p)
        end = min(self.series[n][0][-1] for n, p in zip(names, present) if p)
        grid = np.arange(start, end, step_ns, dtype=np.int64)
        q = np.zeros((len(grid), len(names)))
        qd = np.zeros_like(q)
        for i, (name, here) in enumerate(zip(names, present)):
            if here:
                t, pos, vel, _ = self.series[name]
                q[:, i] = np.interp(grid, t, pos)
                qd[:, i] = np.interp(grid, t, vel)
        inverse = np.linalg.pinv(np.asarray(machine.kinematic_params.matrix))   # axes x actuators
        measured = np.all((np.abs(inverse) < 1e-12) | np.asarray(present)[None, :], axis=1)
        return grid, q @ inverse.T, qd @ inverse.T, measured


def commanded(chunks, machine: MachineConfig):
    """(t_ns, axis positions) of what the drivers were last told: chunks in sequence order, each
    replace_from_start chunk superseding the samples from its start on."""
    times, positions = np.zeros(0, np.int64), np.zeros((0, len(machine.axis_names)))
    inverse = np.linalg.pinv(np.asarray(machine.kinematic_params.matrix))
    for message in sorted(chunks, key=lambda m: m.sequence):
        k = len(message.actuator_names)
        q = np.asarray(message.positions, float).reshape(-1, k)
        start = stamp_ns(message.start_time)
        t = start + np.round(np.arange(len(q)) * message.sample_interval_s * 1e9).astype(np.int64)
        if message.replace_from_start:
            keep = times < start
            times, positions = times[keep], positions[keep]
        times = np.concatenate([times, t])
        positions = np.vstack([positions, q @ inverse.T])
    return times, positions


def uncommanded_travel(z: np.ndarray, z_cmd: np.ndarray) -> float:
    """How far z went outside every position commanded to it so far (m): a bed that falls
    leaves that range, a driver that holds (its later commands never executed, because it
    faulted) stays inside it, and so does one that follows its commands."""
    highest, lowest = np.maximum.accumulate(z_cmd), np.minimum.accumulate(z_cmd)
    return float(np.max(np.maximum(z - highest, lowest - z).clip(min=0.0)))


def planned_segments(trajectories) -> np.ndarray:
    """(n, 2, 3) xyz segments of the planned path."""
    segments = []
    for message in trajectories:
        if not len(message.feed_limit):
            continue
        vertices = np.asarray(message.points, float).reshape(-1, len(message.axis_names))[:, :3]
        segments.append(np.stack([vertices[:-1], vertices[1:]], axis=1))
    return np.concatenate(segments) if segments else np.zeros((0, 2, 3))


def distance_to_path(points: np.ndarray, segments: np.ndarray, block: int = 256) -> np.ndarray:
    """Each point's distance to the nearest segment."""
    if not len(segments) or not len(points):
        return np.full(len(points), np.nan)
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=1), 1e-30)
    out = np.empty(len(points))
    for i in range(0, len(points), block):
        p = points[i:i + block, None, :]
        s = np.clip(np.sum((p - a) * ab, axis=2) / length2, 0.0, 1.0)
        nearest = a + s[..., None] * ab
        out[i:i + block] = np.min(np.linalg.norm(p - nearest, axis=2), axis=1)
    return out


def first_reaction(fault_ns: int, faults, statuses, chunks) -> tuple[int | None, str]:
    """(ROS time, what) of the first reaction recorded after the fault.
    faults: (receive ns, DiagnosticStatus); statuses: JobStatus messages; chunks: SetpointChunks."""
    candidates = []
    for received, status in faults:
        if received >= fault_ns and status.level == 2:
            candidates.append((received, f"/motors/faults {status.name}: {status.message}"))
    for status in statuses:
        t = stamp_ns(status.header.stamp)
        if t >= fault_ns and status.state in STOP_STATES:
            candidates.append((t, f"/job/status state {status.state}: {status.reason}"))
    for chunk in chunks:
        t = stamp_ns(chunk.header.stamp)
        if t >= fault_ns and chunk.replace_from_start:
            candidates.append((t, "halt on the path (replace_from_start)"))
    return min(candidates) if candidates else (None, "nothing recorded")


def speeds_from_positions(grid: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Axis velocities (n, axes) as central differences over SPEED_WINDOW_S."""
    if len(grid) < 3:
        return np.zeros_like(positions)
    half = max(1, int(round(SPEED_WINDOW_S * 1e9 / 2 / (grid[1] - grid[0]))))
    padded = np.concatenate([np.repeat(positions[:1], half, 0), positions, np.repeat(positions[-1:], half, 0)])
    return (padded[2 * half:] - padded[:-2 * half]) / (2 * half * (grid[1] - grid[0]) * 1e-9)


def rest_time(grid: np.ndarray, positions: np.ndarray, measured: np.ndarray, machine: MachineConfig,
              from_ns: int, until_ns: int | None = None) -> int | None:
    """The first time >= from_ns after which every measured axis stays below REST_SPEED_M_S
    (until until_ns or the end of the telemetry)."""
    if not len(grid) or not np.any(measured):
        return None
    velocities = speeds_from_positions(grid, positions)
    names = list(machine.axis_names)
    xyz = [i for i in range(3) if measured[i]]
    others = [i for i in range(3, len(names)) if measured[i]]
    speed = np.zeros(len(grid))
    if xyz:
        speed = np.linalg.norm(velocities[:, xyz], axis=1)
    if others:
        speed = np.maximum(speed, np.max(np.abs(velocities[:, others]), axis=1))
    window = (grid >= from_ns) & (grid <= (until_ns if until_ns is not None else grid[-1]))
    if not np.any(window):
        return None
    moving = np.flatnonzero(window & (speed >= REST_SPEED_M_S))
    if not len(moving):
        return int(grid[window][0])
    last = moving[-1]
    if last + 1 >= len(grid) or (until_ns is not None and grid[last + 1] > until_ns):
        return None   # still moving when the telemetry (or the window) ends
    return int(grid[last + 1])


def evidence(machine: MachineConfig, fault_ns: int, messages: dict, resume_ns: int | None = None) -> StopEvidence:
    """messages: topic group -> list: 'telemetry' (MotorState), 'setpoints' (SetpointChunk),
    'trajectory' (TargetTrajectory), 'status' (JobStatus), 'faults' ((receive ns, DiagnosticStatus))."""
    statuses = messages["status"]
    chunks = messages["setpoints"]
    detected_ns, detected_by = first_reaction(fault_ns, messages["faults"], statuses, chunks)
    telemetry = Telemetry.from_messages(messages["telemetry"])
    grid, positions, velocities, measured = telemetry.axes(machine)
    rest_ns = None if detected_ns is None else rest_time(grid, positions, measured, machine, detected_ns, resume_ns)
    deviation = z_drift = math.nan
    if detected_ns is not None and len(grid):
        xyz_measured = bool(np.all(measured[:3]))
        stop = (grid >= detected_ns) & (grid <= (rest_ns if rest_ns is not None else grid[-1]))
        if xyz_measured and np.any(stop):
            deviation = float(np.max(distance_to_path(positions[stop, :3],
                                                      planned_segments(messages["trajectory"])))) * 1e3
        after = grid >= detected_ns
        if measured[2] and np.any(after) and chunks:
            t_cmd, cmd = commanded(chunks, machine)
            z_cmd = np.interp(grid[after], t_cmd, cmd[:, 2])   # held at its ends
            z_drift = uncommanded_travel(positions[after, 2], z_cmd) * 1e3
    end_ns = next((stamp_ns(s.header.stamp) for s in statuses if s.state in ENDED_BADLY), None)
    stale_chunks = [] if end_ns is None else [c for c in chunks if stamp_ns(c.header.stamp) > end_ns]
    stale = sum(len(c.positions) // max(1, len(c.actuator_names)) for c in stale_chunks)
    last = statuses[-1] if statuses else None
    return StopEvidence(
        detection_ms=math.nan if detected_ns is None else (detected_ns - fault_ns) * 1e-6,
        detected_by=detected_by,
        rest_ms=math.nan if rest_ns is None or detected_ns is None else (rest_ns - detected_ns) * 1e-6,
        deviation_mm=deviation, z_drift_mm=z_drift, stale_samples=stale,
        stale_executed=executed_samples(stale_chunks, telemetry),
        measured_axes=tuple(n for n, m in zip(machine.axis_names, measured) if m),
        final_state=-1 if last is None else int(last.state), job_fault="" if last is None else last.fault)


FOLLOWED_RAD = 1e-4     # the driver's setpoint met the sample
MOVED_RAD = 1e-3        # and the sample is away from where the driver ended


def executed_samples(stale_chunks, telemetry: Telemetry) -> int:
    """Stale samples some driver followed: at the sample's due time its interpolated setpoint
    equals the sample, and the sample is not simply the position it rests at."""
    executed = 0
    for message in stale_chunks:
        names = list(message.actuator_names)
        q = np.asarray(message.positions, float).reshape(-1, len(names))
        t = stamp_ns(message.start_time) + np.round(np.arange(len(q)) * message.sample_interval_s * 1e9)
        followed = np.zeros(len(q), bool)
        for i, name in enumerate(names):
            if name not in telemetry.series:
                continue
            t_m, _, _, maxl = telemetry.series[name]
            inside = (t >= t_m[0]) & (t <= t_m[-1])
            setpoint = np.interp(t, t_m, maxl)
            followed |= inside & (np.abs(setpoint - q[:, i]) < FOLLOWED_RAD) & (np.abs(q[:, i] - maxl[-1]) > MOVED_RAD)
        executed += int(np.sum(followed))
    return executed


def read_bag_groups(paths) -> dict:
    """The message groups evidence() needs, from one or more bags (a restarted recorder's;
    a message recorded in two bags counts once)."""
    from recording.reader import BagReader
    groups = {"telemetry": [], "setpoints": [], "trajectory": [], "status": [], "faults": []}
    seen = set()
    for path in paths:
        with BagReader(path) as reader:
            for item in reader.messages():
                topic, message = item.topic, item.message
                if topic.startswith("/motors/") and topic.endswith("/state"):
                    key = (topic, message.sequence)
                    group, value = "telemetry", message
                elif topic == "/planner/setpoints":
                    key, group, value = (topic, message.job_id, message.sequence), "setpoints", message
                elif topic == "/job/trajectory":
                    key, group, value = (topic, message.job_id, message.sequence), "trajectory", message
                elif topic == "/job/status":
                    key, group, value = (topic, item.timestamp_ns), "status", message
                elif topic == "/motors/faults":
                    key, group, value = (topic, item.timestamp_ns), "faults", (item.timestamp_ns, message)
                else:
                    continue
                if key not in seen:
                    seen.add(key)
                    groups[group].append(value)
    groups["status"].sort(key=lambda s: stamp_ns(s.header.stamp))
    return groups
