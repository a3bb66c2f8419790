"""The stop on the path: released setpoints re-timed to rest (motion_planner.stopping)."""
import numpy as np
import pytest

from motion_planner.stopping import ReleasedSamples, playback_rate, stop_on_path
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
