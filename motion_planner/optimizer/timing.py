"""From solved path speeds to time-sampled actuator setpoints, streamed.

The solver gives speeds v at grid points s; between points the path acceleration is constant
(v[i+1]^2 = v[i]^2 + 2 a[i] ds[i]), so each step is integrated exactly: it takes
dt = 2 ds / (v[i] + v[i+1]) and s(t) = s[i] + v[i] t + a[i] t^2 / 2. Samples (every interval_s
from the job start) take their positions from the blended path's exact geometry at s(t), so
between grid points they lie on the lines and arcs, not on the polyline of points; axis
velocities are tangent * v and accelerations tangent * a + curvature * v^2, all mapped to
actuators through the kinematics. At a dwell the path rests at its stop point for the dwell's
seconds; the job ends at rest. Output is the trapezoid's SampleChunk, with the same
available()/take(n)/next_time_s behaviour as its SetpointSampler, so the node, the schedule and
the summary are shared.

Stretches (committed parts of successive horizons) are appended with add(); each must start
where the previous one ended (same s, same speed), so position and speed are continuous across
them. A stretch's first point is the previous one's last: a dwell there is taken once.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from machine_models.config import MachineConfig
from motion_planner.optimizer.path import MIN_PIECE_M, BlendedPath
from motion_planner.sample_clock import SampledPlan
from motion_planner.trapezoid.records import Records

# A stretch must start at the speed the previous one ended with, to this (m/s).
SPEED_MATCH_M_S = 1e-9


@dataclass
class Segments(Records):
    """Timed pieces of motion: a step at constant path acceleration, or a dwell at rest."""
    t_begin: np.ndarray   # s from the job start
    duration: np.ndarray  # s
    s_begin: np.ndarray   # m
    s_end: np.ndarray     # m
    v_begin: np.ndarray   # m/s
    accel: np.ndarray     # m/s^2
    dwell: np.ndarray     # bool: at rest for the whole segment (source line 0)


class PathPoint(NamedTuple):
    time_s: float  # job time
    s: float       # path parameter, m
    speed: float   # m/s
    accel: float   # m/s^2


class PathSampler(SampledPlan):
    def __init__(self, machine: MachineConfig, path: BlendedPath, interval_s: float = 0.001):
        super().__init__(machine, interval_s)
        self.path = path
        self._segments = _no_segments()
        self._s_end = 0.0
        self._v_end = 0.0

    @property
    def planned_s(self) -> float:
        """Path parameter at the end of the stretches received so far."""
        return self._s_end

    @property
    def next_sample_s(self) -> float:
        """Path parameter of the next sample to take: the path before it may be dropped."""
        return self.point_at(self._next * self.interval_s).s

    def add(self, s, v, end_of_job: bool = False) -> None:
        """A committed stretch: path parameters s (k + 1 points, the first where the previous
        stretch ended, or 0) and path speeds v there. end_of_job: it ends the job, at rest."""
        if self._last is not None:
            raise RuntimeError("add() after the end of the job")
        s, v = np.asarray(s, float), np.asarray(v, float)
        self._check(s, v, end_of_job)
        first = not self._started
        self._started = True
        segments = self._timed(s, v, dwell_first=first)
        if len(segments):
            self._segments = Segments.concatenate([self._segments, segments])
            self._time_end = float(segments.t_begin[-1] + segments.duration[-1])
        self._s_end, self._v_end = float(s[-1]), float(v[-1])
        if end_of_job:
            self.finish()

    def finish(self) -> None:
        """The job ends where the last stretch ended (at rest)."""
        if self._v_end > SPEED_MATCH_M_S:
            raise ValueError(f"the job must end at rest, the last stretch ends at {float(self._v_end):.9g} m/s")
        self._end_job()

    def point_at(self, time_s: float) -> PathPoint:
        """Path parameter, speed and acceleration planned for job time time_s (what a stop
        needs: where the path will be and how fast). Past the planned end: the end, as it is
        there (at rest at the job end)."""
        s, v, a, _ = self._path_values(np.array([float(time_s)]))
        return PathPoint(float(time_s), float(s[0]), float(v[0]), float(a[0]))

    # ---- internals ------------------------------------------------------------------------

    def _check(self, s: np.ndarray, v: np.ndarray, end_of_job: bool) -> None:
        if s.ndim != 1 or s.shape != v.shape or len(s) < 1:
            raise ValueError(f"s and v must be 1-D arrays of one length >= 1, got {s.shape} and {v.shape}")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(v))):
            raise ValueError("s and v must be finite")
        if np.any(v < 0.0):
            raise ValueError(f"path speeds must be >= 0, got {float(v.min()):.9g} at point {int(np.argmin(v))}")
        if np.any(np.diff(s) < 0.0):
            raise ValueError(f"s must not decrease, it does at point {int(np.argmax(np.diff(s) < 0.0)) + 1}")
        if abs(s[0] - self._s_end) > MIN_PIECE_M or abs(v[0] - self._v_end) > SPEED_MATCH_M_S:
            raise ValueError(f"a stretch must start where the last ended (s {float(self._s_end):.9g}, "
                             f"v {float(self._v_end):.9g}), got s {float(s[0]):.9g}, v {float(v[0]):.9g}")
        if s[-1] > self.path.final_s + MIN_PIECE_M:
            raise ValueError(f"the stretch reaches s {float(s[-1]):.9g}, past the final path ({float(self.path.final_s):.9g})")
        if end_of_job and v[-1] > SPEED_MATCH_M_S:
            raise ValueError(f"the job must end at rest, the stretch ends at {float(v[-1]):.9g} m/s")
        rests = self.path.rest_points()
        rests = rests[(rests > s[0] + MIN_PIECE_M) & (rests <= s[-1] + MIN_PIECE_M)]
        nearest = np.clip(np.searchsorted(s, rests), 1, len(s) - 1)
        nearest = np.where(np.abs(s[nearest - 1] - rests) < np.abs(s[nearest] - rests), nearest - 1, nearest)
        missed = np.abs(s[nearest] - rests) > MIN_PIECE_M
        if missed.any():
            raise ValueError(f"the path rests at s {float(rests[np.argmax(missed)]):.9g}, which is no point of the stretch")
        moving = v[nearest] > SPEED_MATCH_M_S
        if moving.any():
            i = int(nearest[np.argmax(moving)])
            raise ValueError(f"point {i} (s {float(s[i]):.9g}) is a rest of the path but has speed {float(v[i]):.9g}")

    def _timed(self, s: np.ndarray, v: np.ndarray, dwell_first: bool) -> Segments:
        """Steps and dwells of a stretch, timed from the end of the previous one."""
        ds = np.diff(s)
        moving = ds > MIN_PIECE_M
        v0, v1 = v[:-1], v[1:]
        stuck = moving & ~(v0 + v1 > 0.0)
        if stuck.any():
            i = int(np.argmax(stuck))
            raise ValueError(f"step {i} (s {float(s[i]):.9g} to {float(s[i + 1]):.9g}) has speed 0 at both ends")
        jumped = ~moving & (np.abs(v1 - v0) > SPEED_MATCH_M_S)
        if jumped.any():
            i = int(np.argmax(jumped))
            raise ValueError(f"points {i} and {i + 1} coincide (s {float(s[i]):.9g}) with different speeds")
        duration = np.divide(2.0 * ds, v0 + v1, out=np.zeros_like(ds), where=moving)
        accel = np.divide(v1 ** 2 - v0 ** 2, 2.0 * ds, out=np.zeros_like(ds), where=moving)
        dwell = self.path.dwell_at(s)
        if not dwell_first:
            dwell[0] = 0.0  # taken at the end of the previous stretch
        waits = dwell > 0.0
        if np.any(v[waits] > SPEED_MATCH_M_S):
            i = int(np.argmax(waits & (v > SPEED_MATCH_M_S)))
            raise ValueError(f"point {i} (s {float(s[i]):.9g}) has a dwell but speed {float(v[i]):.9g}: a dwell is at rest")
        # Per point i: the dwell at i (if any), then step i (if it moves); dwells first at 0.
        n = len(s)
        kinds = np.zeros((n, 2), bool)  # [dwell at point i, step i -> i + 1]
        kinds[:, 0] = waits
        kinds[:-1, 1] = moving
        flat = kinds.ravel()
        seg_duration = np.stack([dwell, np.append(duration, 0.0)], axis=1).ravel()[flat]
        seg_s_begin = np.repeat(s, 2)[flat]
        seg_s_end = np.stack([s, np.append(s[1:], s[-1])], axis=1).ravel()[flat]
        seg_v = np.stack([np.zeros(n), v], axis=1).ravel()[flat]
        seg_accel = np.stack([np.zeros(n), np.append(accel, 0.0)], axis=1).ravel()[flat]
        seg_dwell = np.tile([True, False], n)[flat]
        t_begin = np.cumsum(np.concatenate([[self._time_end], seg_duration]))[:-1]
        return Segments(t_begin, seg_duration, seg_s_begin, seg_s_end, seg_v, seg_accel, seg_dwell)

    def _path_values(self, times: np.ndarray):
        """(s, v, a, segment index or -1 where at rest past the planned end) at job times."""
        segments = self._segments
        if not len(segments):
            rest = np.full(len(times), self._s_end)
            return rest, np.zeros(len(times)), np.zeros(len(times)), np.full(len(times), -1)
        if times.min() < segments.t_begin[0] - 1e-12:
            raise ValueError(f"time {float(times.min()):.9g} lies before the held plan ({float(segments.t_begin[0]):.9g})")
        index = np.clip(np.searchsorted(segments.t_begin, times, side="right") - 1, 0, len(segments) - 1)
        tau = np.clip(times - segments.t_begin[index], 0.0, segments.duration[index])
        v0, a = segments.v_begin[index], segments.accel[index]
        s = np.clip(segments.s_begin[index] + v0 * tau + 0.5 * a * tau ** 2,
                    segments.s_begin[index], segments.s_end[index])
        v = np.maximum(v0 + a * tau, 0.0)
        past = times >= self._time_end
        s = np.where(past, self._s_end, s)
        v = np.where(past, self._v_end, v)
        a = np.where(past, 0.0, a)
        return s, v, a, np.where(past, -1, index)

    def _evaluate(self, times: np.ndarray):
        s, v, a, index = self._path_values(times)
        segments = self._segments
        held = np.maximum(index, 0)
        moving = index >= 0
        if len(segments):  # each sample on the piece of its own step (rest corners)
            lo = np.where(moving, segments.s_begin[held], s)
            hi = np.where(moving, segments.s_end[held], s)
            resting = ~moving | segments.dwell[held]
        else:
            lo = hi = s
            resting = ~moving
        state = self.path.evaluate(s, lo, hi)
        velocity = state.tangent * v[:, None]
        accel = state.tangent * a[:, None] + state.curvature * (v ** 2)[:, None]
        line = np.where(resting, 0, state.line).astype(np.uint32)
        if index.max() > 0:  # segments behind every future sample go
            self._segments = segments.slice(int(index.max()))
        return state.position, velocity, accel, line

def _no_segments() -> Segments:
    zero = np.zeros(0)
    return Segments(zero, zero.copy(), zero.copy(), zero.copy(), zero.copy(), zero.copy(),
                    np.zeros(0, bool))
