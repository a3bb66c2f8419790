"""The stop on the path: released setpoints re-timed to rest (motion_planner.stopping)."""
import numpy as np
import pytest

from motion_planner.stopping import (ReleasedSamples, StreamControl, hold, playback_rate, start_on_path,
                                     stop_on_path)
from motion_planner.setpoint_schedule import SampleChunk

INTERVAL = 0.001


def _circle_chunk(start_s: float, n: int, speed=0.2, radius=0.01) -> SampleChunk:
    """Samples of a constant-speed circle in x, y (actuators = axes): curvature and speed."""
    t = start_s + np.arange(n) * INTERVAL
    w = speed / radius
    pos = np.stack([radius * np.cos(w * t), radius * np.sin(w * t)], 1)
    vel = np.stack([-speed * np.sin(w * t), speed * np.cos(w * t)], 1)
    acc = -w * w * pos
    return SampleChunk(start_s, INTERVAL, pos, vel, acc, pos.copy(), np.full(n, 7, np.uint32), False)


def test_playback_rate_falls_smoothly_and_plays_half_the_stop_time():
    t = np.linspace(0.0, 0.3, 301)
    rate, slope, played = playback_rate(t, 0.2)
    assert rate[0] == 1.0 and rate[-1] == 0.0
    assert slope[0] == 0.0 and abs(slope[200]) < 1e-12
    assert played[-1] == pytest.approx(0.1)
    assert np.all(np.diff(played) >= 0.0)
    np.testing.assert_allclose(np.gradient(played, t)[1:199], rate[1:199], atol=2e-3)


def test_stop_stays_on_the_path_and_rests():
    released = _circle_chunk(1.0, 500)
    stop = stop_on_path(released, 0.2)
    assert stop.start_time_s == released.start_time_s
    np.testing.assert_allclose(stop.positions[0], released.positions[0])
    # every stop position lies on the circle of the plan, and progress never reverses
    np.testing.assert_allclose(np.linalg.norm(stop.positions, axis=1), 0.01, rtol=1e-6)
    angle = np.unwrap(np.arctan2(stop.positions[:, 1], stop.positions[:, 0]))
    assert np.all(np.diff(angle) >= -1e-12)
    assert np.all(stop.velocities[-1] == 0.0) and stop.end_of_job
    assert len(stop) * INTERVAL <= 0.2 + 2 * INTERVAL
    # stopped after playing a tenth of a second of the plan at 0.2 m/s: 20 mm of arc
    assert (angle[-1] - angle[0]) * 0.01 == pytest.approx(0.02, rel=2e-3)


def test_stop_velocities_and_accelerations_match_its_positions():
    stop = stop_on_path(_circle_chunk(0.0, 400), 0.2)
    velocity = np.gradient(stop.positions, INTERVAL, axis=0)
    np.testing.assert_allclose(velocity[1:-1], stop.velocities[1:-1], atol=2e-3)
    acceleration = np.diff(stop.positions, 2, axis=0) / INTERVAL ** 2
    np.testing.assert_allclose(acceleration[1:-1], stop.accelerations[2:-2], atol=0.05)
    # braking at most V pi / (2 T) along the path, on top of the shrinking centripetal part
    tangential = np.einsum("ij,ij->i", stop.accelerations, stop.velocities) / np.maximum(
        np.linalg.norm(stop.velocities, axis=1), 1e-12)
    assert tangential.min() >= -0.2 * np.pi / (2 * 0.2) * 1.01


def test_short_release_stops_within_what_was_sent():
    released = _circle_chunk(0.0, 21)   # 20 ms of plan still moving at its end
    stop = stop_on_path(released, 0.2)
    assert len(stop) <= 42
    angle = np.unwrap(np.arctan2(stop.positions[:, 1], stop.positions[:, 0]))
    assert angle[-1] <= np.arctan2(released.positions[-1, 1], released.positions[-1, 0]) + 1e-9


def test_released_samples_since_a_time():
    released = ReleasedSamples(keep_s=1.0)
    for k in range(40):
        released.add(_circle_chunk(k * 0.05, 50))
    assert released.end_time_s == pytest.approx(2.0)
    tail = released.since(1.5004)
    assert tail.start_time_s == pytest.approx(1.501)
    assert len(tail) == 499
    assert released.since(5.0) is None
    with pytest.raises(ValueError):
        stop_on_path(tail, 0.0)


def test_a_start_mirrors_a_stop_and_joins_the_plan():
    plan = _circle_chunk(0.0, 400)
    start = start_on_path(plan, 0.2)
    assert len(start) == 200 and not start.end_of_job
    assert np.all(start.velocities[0] == 0.0)
    # after the ramp the plan goes on at its own speed from 0.1 s of plan time
    np.testing.assert_allclose(start.velocities[-1], plan.velocities[100], atol=0.05 * 0.2 * 20)
    step = np.diff(np.concatenate([start.positions, plan.positions[100:102]]), axis=0)
    np.testing.assert_allclose(np.linalg.norm(step[-2:], axis=1), 0.2 * INTERVAL, rtol=0.02)


def test_hold_rests_where_the_stop_ended():
    stop = stop_on_path(_circle_chunk(0.0, 400), 0.2)
    rest = hold(stop, stop.end_time_s, 50)
    assert np.all(rest.positions == stop.positions[-1]) and np.all(rest.velocities == 0.0)
    assert rest.start_time_s == stop.end_time_s and not rest.end_of_job


def _stream(control: StreamControl, until_s: float, chunk_s=0.05):
    """Release constant-speed circle chunks of a plan up to plan time until_s."""
    out, t = [], (control.released.end_time_s or 0.0)
    while t < until_s - 1e-9:
        out.append(control.release(_circle_chunk(t, round(chunk_s / INTERVAL))))
        t = out[-1].chunk.end_time_s
    return out


def _executed(outs):
    """What the drivers execute: later chunks replace earlier samples from their start on."""
    samples = {}
    for out in outs:
        k0 = round(out.start_s / INTERVAL)
        if out.replace:
            samples = {k: v for k, v in samples.items() if k < k0}
        for i in range(len(out.chunk)):
            samples[k0 + i] = (out.chunk.positions[i], out.chunk.velocities[i])
    keys = sorted(samples)
    assert keys == list(range(keys[0], keys[-1] + 1)), "the executed stream has a gap"
    return np.array([samples[k][0] for k in keys]), np.array([samples[k][1] for k in keys])


def test_halt_replaces_from_just_after_now_and_ends_at_rest():
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.03)
    outs = _stream(control, 1.0)
    stop = control.halt(0.5, end_job=True)
    assert len(stop) == 1 and stop[0].replace and stop[0].chunk.end_of_job
    assert stop[0].start_s == pytest.approx(0.53)
    assert not control.finished(0.6) and control.finished(0.53 + 0.151)
    positions, velocities = _executed(outs + stop)
    assert np.all(velocities[-1] == 0.0)
    assert len(positions) * INTERVAL == pytest.approx(0.53 + 0.151)


def test_pause_holds_then_resume_goes_on_along_the_plan():
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.03)
    outs = _stream(control, 1.0)
    outs += control.halt(0.5, end_job=False)
    outs += control.hold_more(0.6, lead_s=0.3, chunk_samples=50)
    outs += control.hold_more(0.61, lead_s=0.3, chunk_samples=50)   # a few chunks per release cycle
    assert control.sent_until_s >= 0.9
    for now in np.arange(0.6, 2.0, 0.01):   # the node's release timer keeps the hold going
        outs += control.hold_more(now, lead_s=0.3, chunk_samples=50)
    outs += control.resume(2.0)   # held for a while; the pause shifts the plan
    assert control.mode == "running"
    assert control.shift_s == pytest.approx(2.03 + 0.15 - (control.rest_plan_s + 0.075), abs=1e-9)
    outs += _stream(control, 1.5)
    positions, velocities = _executed(outs)
    speed = np.linalg.norm(velocities, axis=1)
    assert speed.max() <= 0.2 + 1e-9
    # continuous: no sample moves further than the plan's speed allows, even across the pause
    step = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    assert step.max() <= 0.2 * INTERVAL * 1.01
    # the machine was at rest between the stop and the resume
    rest = slice(round(0.7 / INTERVAL), round(2.0 / INTERVAL))
    assert np.all(speed[rest] == 0.0)
    # after the ramp it runs at the plan's speed again
    assert speed[round(2.2 / INTERVAL)] == pytest.approx(0.2, rel=1e-3)


def test_cancel_while_paused_ends_where_it_rests():
    control = StreamControl(INTERVAL)
    _stream(control, 1.0)
    control.halt(0.5, end_job=False)
    control.hold_more(0.6, lead_s=0.3, chunk_samples=50)
    end = control.halt(0.8, end_job=True)   # one rest sample ends the stream where it rests
    assert len(end) == 1 and end[0].replace and end[0].chunk.end_of_job and len(end[0].chunk) == 1
    assert end[0].start_s == pytest.approx(0.83) and np.all(end[0].chunk.velocities == 0.0)
    assert control.mode == "stopped" and not control.finished(0.8) and control.finished(control.sent_until_s)


def _braking_chunk(start_s: float, n: int, speed=0.02, decel=40.0) -> SampleChunk:
    """Samples along x braking from speed at decel; the plan comes to rest between samples."""
    t = np.arange(n) * INTERVAL
    v = np.maximum(speed - decel * t, 0.0)
    stop_t = speed / decel
    x = np.where(t < stop_t, speed * t - 0.5 * decel * t * t, 0.5 * speed * stop_t)
    pos = np.stack([x, np.zeros(n)], 1)
    vel = np.stack([v, np.zeros(n)], 1)
    acc = np.stack([np.where(t < stop_t, -decel, 0.0), np.zeros(n)], 1)
    return SampleChunk(start_s, INTERVAL, pos, vel, acc, pos.copy(), np.full(n, 3, np.uint32), False)


def test_a_plan_run_out_at_rest_is_held_at_its_own_rest_point_not_the_last_sample():
    """The released plan brakes to rest 0.5 ms after its last sample (a pause point): with the
    schedule's rest sample the drivers hold the plan's rest point, on an underrun and on a
    pause alike; the last sample itself lies short of it (the 11 um at a pause point)."""
    chunk = _braking_chunk(0.0, 1)                       # one sample at 20 mm/s, braking at 40 m/s^2
    end_x = 0.5 * 0.02 * 0.02 / 40.0                     # where it rests: 5 um on
    rest = SampleChunk(INTERVAL, INTERVAL, np.array([[end_x, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)),
                       np.array([[end_x, 0.0]]), np.zeros(1, np.uint32), False)
    for how in ("underrun", "pause"):
        control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.03, start_latency_s=0.05)
        outs = [control.release(chunk)]
        if how == "underrun":
            outs += control.underrun(0.0, 0.3, 50, rest_of=lambda: rest)
        else:
            outs += control.halt(0.0, end_job=False, rest_of=lambda: rest)
            outs += control.hold_more(0.0, 0.3, 50)
        positions, velocities = _executed(outs)
        assert positions[0, 0] == 0.0 and np.all(positions[1:, 0] == end_x), how
        assert np.all(velocities[1:] == 0.0)
    # paused while it still approaches: the stop on the path ends at the rest point too
    approach = _braking_chunk(0.0, 60, speed=0.02, decel=0.3)       # 0.3 m/s^2: rests after 66.7 ms
    end_x = 0.5 * 0.02 * 0.02 / 0.3
    late = SampleChunk(0.06, INTERVAL, np.array([[end_x, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)),
                       np.array([[end_x, 0.0]]), np.zeros(1, np.uint32), False)
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.03, start_latency_s=0.05)
    outs = [control.release(approach)] + control.halt(0.0, end_job=False, rest_of=lambda: late)
    outs += control.hold_more(0.1, 0.3, 50)
    positions, _ = _executed(outs)
    assert positions[-1, 0] == pytest.approx(end_x, abs=1e-12) and np.all(np.diff(positions[:, 0]) >= 0.0)
    unknown = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.03, start_latency_s=0.05)
    outs = [unknown.release(chunk)] + unknown.underrun(0.0, 0.3, 50)
    assert np.all(_executed(outs)[0][:, 0] == 0.0)          # without it: the last sample, short of the rest
