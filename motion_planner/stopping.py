"""A controlled stop on the path, for any planner: the setpoints already released are replayed
more and more slowly until the machine rests on them.

A stop has to take effect within a fraction of a second although up to `lead_s` of setpoints
are already in the drivers' buffers, so it cannot wait for the planner to replan from the end of
what it sent. Instead it re-times what was sent: the new setpoints follow the very same
positions (so the tool never leaves the planned path), with a playback rate r(t) that falls from
1 to 0 as a half cosine over `stop_time_s`. With the released profile's velocity V and
acceleration A at playback time tau, the stop's are

    velocity      V(tau) r
    acceleration  A(tau) r^2 + V(tau) r'

so the planned acceleration only shrinks (r <= 1) and the braking term is V r', at most
V pi / (2 stop_time_s): 1.6 m/s^2 at 0.2 m/s over 0.2 s, far inside what the motors give at any
speed. r' is 0 at both ends, so the acceleration does not step. The machine comes to rest after
playing stop_time_s / 2 of the original plan, wherever the plan had reached by then (a corner, a
dwell, the end of the job are all on the path already).

Between samples the released positions are interpolated as cubic Hermite curves with their
analytic velocities, so positions, velocities and accelerations stay continuous.
"""
from __future__ import annotations

import numpy as np

from motion_planner.setpoint_schedule import SampleChunk


class ReleasedSamples:
    """The released setpoints that may not have been executed yet, newest last, so that a stop
    can be planned on them. Holds at most `keep_s` of job time before the newest sample."""

    def __init__(self, keep_s: float = 5.0):
        self.keep_s = keep_s
        self._chunks: list[SampleChunk] = []

    def add(self, chunk: SampleChunk) -> None:
        self._chunks.append(chunk)
        newest = chunk.end_time_s
        while len(self._chunks) > 1 and self._chunks[0].end_time_s < newest - self.keep_s:
            self._chunks.pop(0)

    def clear(self) -> None:
        self._chunks.clear()

    @property
    def end_time_s(self) -> float | None:
        """Job time just past the newest released sample (None: nothing released)."""
        return self._chunks[-1].end_time_s if self._chunks else None

    def since(self, time_s: float) -> SampleChunk | None:
        """The released samples at or after job time time_s, as one chunk (None if none)."""
        parts = [c for c in self._chunks if c.end_time_s > time_s + 1e-12]
        if not parts:
            return None
        interval = parts[0].interval_s
        first = max(0, int(np.ceil((time_s - parts[0].start_time_s) / interval - 1e-9)))
        joined = {name: np.concatenate([getattr(c, name) for c in parts])[first:]
                  for name in ("positions", "velocities", "accelerations", "axis_positions", "line")}
        if not len(joined["line"]):
            return None
        return SampleChunk(parts[0].start_time_s + first * interval, interval, end_of_job=True, **joined)


def playback_rate(t: np.ndarray, stop_time_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r, r', tau - tau0) at times t since the stop began: r = (1 + cos(pi t / T)) / 2 and its
    integral, the original plan's time played so far; r = 0 and tau = T / 2 after T."""
    phase = np.clip(np.asarray(t, float) / stop_time_s, 0.0, 1.0)
    rate = 0.5 * (1.0 + np.cos(np.pi * phase))
    slope = np.where(phase < 1.0, -0.5 * np.pi / stop_time_s * np.sin(np.pi * phase), 0.0)
    played = 0.5 * stop_time_s * (phase + np.sin(np.pi * phase) / np.pi)
    return rate, slope, played


def _hermite(chunk: SampleChunk, offset_s: np.ndarray):
    """Positions, velocities, accelerations and lines of the released plan at times offset_s
    after its first sample (clamped to its last), by cubic Hermite interpolation per interval."""
    interval = chunk.interval_s
    last = len(chunk) - 1
    if last == 0:
        hold = np.zeros((len(offset_s), chunk.positions.shape[1]))
        return (np.repeat(chunk.positions, len(offset_s), 0), hold, hold.copy(),
                np.repeat(chunk.axis_positions, len(offset_s), 0), np.repeat(chunk.line, len(offset_s)))
    index = np.clip(np.floor(offset_s / interval).astype(int), 0, last - 1)
    u = np.clip(offset_s / interval - index, 0.0, 1.0)[:, None]
    p0, p1 = chunk.positions[index], chunk.positions[index + 1]
    m0, m1 = chunk.velocities[index] * interval, chunk.velocities[index + 1] * interval
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    position = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
    velocity = ((6 * u**2 - 6 * u) * p0 + (3 * u**2 - 4 * u + 1) * m0 + (-6 * u**2 + 6 * u) * p1
                + (3 * u**2 - 2 * u) * m1) / interval
    a0, a1 = chunk.accelerations[index], chunk.accelerations[index + 1]
    acceleration = a0 + (a1 - a0) * u       # the plan's own, linear between samples
    axis = chunk.axis_positions[index] + (chunk.axis_positions[index + 1] - chunk.axis_positions[index]) * u
    return position, velocity, acceleration, axis, chunk.line[index]


def stop_on_path(released: SampleChunk, stop_time_s: float) -> SampleChunk:
    """The setpoints that replace `released` (from its first sample on) and bring the machine to
    rest on the same path within stop_time_s; the last sample is at rest. The chunk starts at the
    released chunk's first sample, so it continues the samples before it without a jump."""
    if not stop_time_s > 0.0:
        raise ValueError(f"stop_time_s must be > 0, got {stop_time_s!r}")
    interval = released.interval_s
    covered = (len(released) - 1) * interval
    if np.any(released.velocities[-1] != 0.0):
        # The released plan runs out while moving (a short lead): stop within what it covers.
        stop_time_s = min(stop_time_s, 2.0 * covered) if covered > 0 else interval
    n = int(np.ceil(stop_time_s / interval)) + 1
    t = np.arange(n) * interval
    rate, slope, played = playback_rate(t, stop_time_s)
    position, velocity, acceleration, axis, line = _hermite(released, played)
    velocity_now = velocity * rate[:, None]
    acceleration_now = acceleration * (rate ** 2)[:, None] + velocity * slope[:, None]
    velocity_now[-1] = 0.0
    acceleration_now[-1] = 0.0
    return SampleChunk(released.start_time_s, interval, position, velocity_now, acceleration_now,
                       axis, line.astype(np.uint32), end_of_job=True)
