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

import math
from typing import Callable, NamedTuple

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
        whole = SampleChunk.concatenate(parts, end_of_job=True)
        first = max(0, int(np.ceil((time_s - whole.start_time_s) / whole.interval_s - 1e-9)))
        if first >= len(whole):
            return None
        return SampleChunk(whole.start_time_s + first * whole.interval_s, whole.interval_s, end_of_job=True,
                           **{name: getattr(whole, name)[first:] for name in SampleChunk.ARRAYS})


def playback_rate(t: np.ndarray, stop_time_s: float, starting: bool = False):
    """(r, r', tau - tau0) at times t since the ramp began: stopping, r = (1 + cos(pi t / T)) / 2
    and its integral, the original plan's time played so far (r = 0 and tau = T / 2 after T);
    starting, the mirror image: r rises from 0 to 1 and again T / 2 of the plan is played."""
    phase = np.clip(np.asarray(t, float) / stop_time_s, 0.0, 1.0)
    wave = np.sin(np.pi * phase) / np.pi
    sign = -1.0 if starting else 1.0
    rate = 0.5 * (1.0 + sign * np.cos(np.pi * phase))
    slope = np.where(phase < 1.0, -sign * 0.5 * np.pi / stop_time_s * np.sin(np.pi * phase), 0.0)
    played = 0.5 * stop_time_s * (phase + sign * wave)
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


def ramp_samples(stop_time_s: float, interval_s: float) -> int:
    """Samples of a stop or start ramp: an even number of intervals, so that the plan time it
    plays (half the ramp) stays on the sample grid."""
    return 2 * int(np.ceil(stop_time_s / interval_s / 2.0))


def stop_on_path(released: SampleChunk, stop_time_s: float) -> SampleChunk:
    """The setpoints that replace `released` (from its first sample on) and bring the machine to
    rest on the same path within stop_time_s; the last sample is at rest. The chunk starts at the
    released chunk's first sample, so it continues the samples before it without a jump."""
    return _ramp(released, stop_time_s, starting=False)


def start_on_path(plan: SampleChunk, start_time_s: float) -> SampleChunk:
    """The mirror of a stop, for a resume: from rest at plan's first sample, the playback rate
    rises to 1 over start_time_s while half of it is played; the plan after that follows as it
    was, shifted by start_time_s / 2."""
    return _ramp(plan, start_time_s, starting=True)


def _ramp(released: SampleChunk, ramp_s: float, starting: bool) -> SampleChunk:
    if not ramp_s > 0.0:
        raise ValueError(f"stop_time_s must be > 0, got {ramp_s!r}")
    interval = released.interval_s
    covered = (len(released) - 1) * interval
    if not starting and np.any(released.velocities[-1] != 0.0):
        # The released plan runs out while moving (a short lead): stop within what it covers.
        ramp_s = min(ramp_s, 2.0 * covered) if covered > 0 else interval
    stop_time_s = ramp_samples(ramp_s, interval) * interval
    n = ramp_samples(ramp_s, interval) + (0 if starting else 1)
    t = np.arange(n) * interval
    rate, slope, played = playback_rate(t, stop_time_s, starting)
    position, velocity, acceleration, axis, line = _hermite(released, played)
    velocity_now = velocity * rate[:, None]
    acceleration_now = acceleration * (rate ** 2)[:, None] + velocity * slope[:, None]
    if not starting:
        velocity_now[-1] = 0.0
        acceleration_now[-1] = 0.0
    return SampleChunk(released.start_time_s, interval, position, velocity_now, acceleration_now,
                       axis, line.astype(np.uint32), end_of_job=not starting)


def hold(at: SampleChunk, start_time_s: float, n: int) -> SampleChunk:
    """n samples at rest at the last position of `at`, from start_time_s (a paused job keeps
    its stream alive with these, so the drivers hold where the stop left them)."""
    rest = np.repeat(at.positions[-1:], n, axis=0)
    zero = np.zeros_like(rest)
    return SampleChunk(start_time_s, at.interval_s, rest, zero, zero.copy(),
                       np.repeat(at.axis_positions[-1:], n, axis=0), np.zeros(n, np.uint32), False)


def _last_sample(chunk: SampleChunk) -> SampleChunk:
    return SampleChunk(chunk.start_time_s + (len(chunk) - 1) * chunk.interval_s, chunk.interval_s,
                       chunk.positions[-1:], chunk.velocities[-1:] * 0.0, chunk.accelerations[-1:] * 0.0,
                       chunk.axis_positions[-1:], chunk.line[-1:], chunk.end_of_job)


class Outgoing(NamedTuple):
    """A chunk to publish: samples, the execution time of its first one (job time on the
    drivers' clock), and whether it replaces what was sent from that time on."""
    chunk: SampleChunk
    start_s: float
    replace: bool


RUNNING, PAUSED, STOPPED = "running", "paused", "stopped"
HOLD_CHUNKS_PER_CALL = 4


class StreamControl:
    """Between a planner's schedule and the setpoint topic: the execution clock, the released
    samples, and the chunks of a halt (stop on the path, then the job ends), a pause (stop on the
    path, then hold) and a resume (start on the path, then the plan goes on).

    Plan time is the schedule's job time; execution time = plan time + shift_s, and a pause
    grows the shift by however long the machine was held. Every time stays on the sample grid,
    so a replacement starts exactly on a sample the drivers know.

    Resting: the released plan has run out at rest (an underrun: the path did not arrive in
    time; a program pause point, whose path the ingest holds back; a resume from a rest at the
    end of what was released). The drivers get samples at rest, never a gap, and the plan's
    next chunk, which starts at that rest, goes out as soon as it comes, replacing rest samples
    sent beyond the earliest time the drivers can take it."""

    def __init__(self, interval_s: float, stop_time_s: float = 0.15, latency_s: float = 0.03,
                 start_latency_s: float | None = None):
        """latency_s: a stop (a fault, a cancel, a pause) replaces the samples from this long
        after the request; start_latency_s (default latency_s): a resume and a start after a
        rest, which have no deadline, from this long on, and an underrun is caught when less
        than this is left: more time for the replacement to reach the drivers on a loaded
        machine, where a start that arrives late would lose its first samples (a speed step)."""
        start_latency_s = latency_s if start_latency_s is None else start_latency_s
        if not (stop_time_s > 0 and latency_s >= 0 and start_latency_s >= 0 and interval_s > 0):
            raise ValueError("stop_time_s and interval_s must be > 0, latency_s and start_latency_s >= 0")
        self.interval_s, self.stop_time_s, self.latency_s = interval_s, stop_time_s, latency_s
        self.start_latency_s = start_latency_s
        self.shift_s = 0.0
        self.released = ReleasedSamples()
        self.mode = RUNNING
        self.rest_plan_s = 0.0          # plan time where the last stop came to rest
        self.sent_until_s: float | None = None  # execution time past the newest sample sent
        self.end_s: float | None = None         # execution time past a halt's last sample
        self.rest: SampleChunk | None = None    # the sample a stop rests at
        self.job_end_released = False   # the schedule's last chunk went out
        self.resting = False            # RUNNING, held at the end of the released plan (see above)
        self.starved = False            # PAUSED by an underrun while moving: resumes by itself

    def plan_time(self, execution_s: float) -> float:
        if self.resting:   # the plan stands still once it reaches the end of what was released
            return min(execution_s - self.shift_s, self.released.end_time_s)
        return execution_s - self.shift_s

    def _grid(self, time_s: float) -> float:
        return math.ceil(time_s / self.interval_s - 1e-9) * self.interval_s

    def release(self, chunk: SampleChunk, execution_now_s: float | None = None) -> Outgoing:
        """A chunk of the schedule's, going out as planned. After a rest it starts as early as
        the drivers can take it (execution_now_s + latency_s), replacing the rest samples from
        there."""
        replace = False
        if self.resting:   # on from the rest, or as planned if the machine has not reached it yet
            start = chunk.start_time_s + self.shift_s
            if execution_now_s is not None:
                start = max(start, self._grid(execution_now_s + self.start_latency_s))
            start = min(start, self.sent_until_s)
            replace = start < self.sent_until_s - 1e-9
            self.shift_s = round((start - chunk.start_time_s) / self.interval_s) * self.interval_s
            self.resting = False
        self.released.add(chunk)
        self.job_end_released = chunk.end_of_job
        self.end_s = chunk.end_time_s + self.shift_s if chunk.end_of_job else None
        return self._sent(Outgoing(chunk, chunk.start_time_s + self.shift_s, replace))

    def _sent(self, out: Outgoing) -> Outgoing:
        self.sent_until_s = out.start_s + out.chunk.interval_s * len(out.chunk)
        return out

    def halt(self, execution_now_s: float, end_job: bool,
             rest_of: Callable[[], SampleChunk | None] | None = None) -> list[Outgoing]:
        """Stop on the path as soon as the drivers can take it (latency_s on): the job ends
        there (end_job) or holds there until resume(). Nothing to send when nothing moves after
        now; rest_of() (the schedule's rest_sample, asked only when it matters): where the
        released plan rests, if it has run out at rest, which the hold then holds instead of the
        last sample sent. A pause, too, is as prompt as a halt: a feed hold is what an operator
        reaches for when something is about to go wrong, and a replacement that reaches a bridge
        late loses only its first samples there (bridge._on_time_part), it does not fault the job."""
        if self.mode != RUNNING:
            self.starved = False   # a pause or a cancel owns the rest now: no resume by itself
            if end_job and self.mode == PAUSED:  # a paused job is cancelled: it rests already
                self.mode = STOPPED
                return self._end_at_rest(execution_now_s)
            return []
        if self.resting and end_job:
            self.mode, self.resting = STOPPED, False
            return self._end_at_rest(execution_now_s)
        start = self._grid(self.plan_time(execution_now_s + self.latency_s))
        self.mode = STOPPED if end_job else PAUSED
        self.resting = False
        tail = self.released.since(start)
        rest_at = rest_of() if rest_of is not None else None
        if tail is None:   # nothing released beyond: it rests at the end of what was sent
            end = self.released.end_time_s
            self.rest_plan_s = end or 0.0
            self.rest = rest_at if rest_at is not None else (
                None if end is None else _last_sample(self.released.since(end - self.interval_s)))
            self.end_s = self.sent_until_s
            return []
        if rest_at is not None:   # the plan rests just past what was released: the stop ends there too
            tail = SampleChunk.concatenate([tail, rest_at], end_of_job=rest_at.end_of_job)
        stop = stop_on_path(tail, self.stop_time_s)
        stop.end_of_job = end_job
        self.rest_plan_s = tail.start_time_s + 0.5 * (len(stop) - 1) * self.interval_s
        self.rest = _last_sample(stop)
        out = self._sent(Outgoing(stop, stop.start_time_s + self.shift_s, True))
        self.end_s = self.sent_until_s
        return [out]

    def _end_at_rest(self, execution_now_s: float) -> list[Outgoing]:
        """The stream of a job that rests ends there: one rest sample, flagged the job's end,
        replaces the rest samples queued from latency_s on, so the drivers end the stream
        where they hold instead of running out of samples."""
        self.end_s = self.sent_until_s
        if self.rest is None or self.sent_until_s is None:
            return []
        start = min(self._grid(execution_now_s + self.latency_s), self.sent_until_s)
        last = hold(self.rest, start - self.shift_s, 1)
        last.end_of_job = True
        out = self._sent(Outgoing(last, start, True))
        self.end_s = self.sent_until_s
        return [out]

    def underrun(self, execution_now_s: float, lead_s: float, chunk_samples: int,
                 rest_of: Callable[[], SampleChunk | None] | None = None) -> list[Outgoing]:
        """RUNNING with nothing to release: once the samples sent run short (less than
        start_latency_s left), the drivers must not meet a gap. A plan that ends at rest
        (the planners flush to rest when the path is late; a pause point is a stop row) is held
        there (resting), at rest_of() when the schedule knows where it rests (its rest_sample);
        one still moving (a planner that fell behind) stops on the path within what was sent
        and resumes by itself once the schedule has samples again (starved)."""
        if self.mode != RUNNING or self.sent_until_s is None or self.job_end_released:
            return []
        if not self.resting:
            if self.sent_until_s - execution_now_s > self.start_latency_s:
                return []
            last = self.released.since(self.released.end_time_s - self.interval_s)
            rest_at = rest_of() if rest_of is not None else None
            if rest_at is not None or _ends_at_rest(last, self.interval_s):
                self.resting = True
                self.rest = rest_at if rest_at is not None else _last_sample(last)
                self.rest_plan_s = last.start_time_s
            else:
                out = self.halt(execution_now_s, end_job=False)
                self.starved = True
                return out + self.hold_more(execution_now_s, lead_s, chunk_samples)
        return self.hold_more(execution_now_s, lead_s, chunk_samples)

    def hold_more(self, execution_now_s: float, lead_s: float, chunk_samples: int) -> list[Outgoing]:
        """While paused or resting: samples at rest, so the stream stays alive and the drivers hold."""
        if not (self.mode == PAUSED or self.resting) or self.sent_until_s is None or self.rest is None:
            return []
        out = []
        # a few chunks per call: the release cycle (10 ms) catches up on lead_s within a few
        # cycles, without a burst of a second of samples onto the topic at once
        while self.sent_until_s < execution_now_s + lead_s and len(out) < HOLD_CHUNKS_PER_CALL:
            chunk = hold(self.rest, self.sent_until_s - self.shift_s, chunk_samples)
            out.append(self._sent(Outgoing(chunk, self.sent_until_s, False)))
        return out

    def resume(self, execution_now_s: float) -> list[Outgoing]:
        """Start on the path from where the pause rests; the plan then goes on as it was. A pause
        that rests at the end of what was released rests on (the plan's next chunk starts it)."""
        if self.mode != PAUSED:
            return []
        self.mode, self.starved = RUNNING, False
        start = self._grid(execution_now_s + self.start_latency_s)
        plan = self.released.since(self.rest_plan_s - self.interval_s / 2)
        if plan is None or len(plan) < 2:
            self.resting = True
            return []
        ramp = start_on_path(plan, self.stop_time_s)
        ramp_s = len(ramp) * self.interval_s
        out = [Outgoing(ramp, start, True)]
        self.shift_s = round((start + ramp_s - (plan.start_time_s + ramp_s / 2)) / self.interval_s) * self.interval_s
        rest = self.released.since(plan.start_time_s + ramp_s / 2 - self.interval_s / 2)
        self._sent(out[0])
        if rest is not None:
            # Bug fixed here: this was marked the stream's end whenever a pause had happened
            # (end_s is set by every halt), so the bridges refused every later chunk.
            rest.end_of_job = self.job_end_released
            out.append(self._sent(Outgoing(rest, rest.start_time_s + self.shift_s, False)))
        else:
            ramp.end_of_job = self.job_end_released
        if self.job_end_released:
            self.end_s = self.sent_until_s
        return out

    def finished(self, execution_now_s: float) -> bool:
        """A halt's last sample is past due: the stop is executed."""
        return self.mode == STOPPED and self.end_s is not None and execution_now_s >= self.end_s


def _ends_at_rest(last: SampleChunk, interval_s: float) -> bool:
    """The released plan's last sample is at rest, or comes to rest within the next interval
    (a plan decelerating to a stop there: its speed is about its deceleration times one interval)."""
    velocity, acceleration = np.abs(last.velocities[-1]), np.abs(last.accelerations[-1])
    return bool(np.all(velocity <= 2.0 * acceleration * interval_s + 1e-9))
