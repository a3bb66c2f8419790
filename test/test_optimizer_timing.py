"""Solved path speeds to time samples: exact integration, exact geometry, streaming, rests."""
import math

import numpy as np
import pytest

from machine_models.config import load_machine
from motion_planner.ingest.moves import MoveBatch
from motion_planner.optimizer.path import BlendedPath, GridSettings
from motion_planner.optimizer.timing import PathSampler
from motion_planner.setpoint_schedule import SampleChunk
from motion_planner.trapezoid.limits import replace_limits

DT = 0.001


@pytest.fixture(scope="module")
def printer():
    return load_machine("corexy_printer")


def polyline(points, feed=0.1, dwell=None):
    points = np.asarray(points, float)
    if points.shape[1] == 3:
        points = np.hstack([points, np.zeros((len(points), 1))])
    n = len(points) - 1
    return MoveBatch.from_arrays(points[:-1], points[1:], np.full(n, feed), dwell=dwell,
                                 line=np.arange(1, n + 1))


def finished_path(machine, batch):
    path = BlendedPath(machine)
    path.add(batch)
    path.finish()
    return path


def feasible_speeds(horizon, accel, centripetal):
    """A speed profile the way a solver would give one: within the point speed limits, the
    centripetal limit v^2 |k| <= centripetal, and |path acceleration| <= accel per step."""
    grid, count = horizon.grid, horizon.grid.count
    ds = grid.ds[:count]
    curvature = np.linalg.norm(grid.curvature[:count, :3], axis=1)
    cap2 = np.minimum(grid.speed_limit[:count] ** 2,
                      np.divide(centripetal, curvature, out=np.full(count, np.inf), where=curvature > 0))
    v2 = cap2.copy()
    v2[0] = 0.0
    for i in range(count - 1):
        v2[i + 1] = min(v2[i + 1], v2[i] + 2 * accel * ds[i])
    v2[-1] = 0.0
    for i in range(count - 2, -1, -1):
        v2[i] = min(v2[i], v2[i + 1] + 2 * accel * ds[i])
    return horizon.s[:count], np.sqrt(v2)


def sample_all(sampler, chunk=100_000):
    chunks = []
    while (c := sampler.take(chunk)) is not None:
        chunks.append(c)
    return chunks


def joined(chunks, name):
    return np.concatenate([getattr(c, name) for c in chunks])


def test_constant_acceleration_on_a_line_is_sampled_exactly(printer):
    path = finished_path(printer, polyline([[0, 0, 0], [0.1, 0, 0]]))
    accel = 2.0
    s = np.linspace(0, 0.0025, 11)  # accelerate from rest over 2.5 mm, then stop there abruptly
    v = np.sqrt(2 * accel * s)
    sampler = PathSampler(printer, path, DT)
    sampler.add(s, v)
    t_end = math.sqrt(2 * 0.0025 / accel)
    chunk = sampler.take(1000)
    assert sampler.planned_time_s == pytest.approx(t_end, rel=1e-12)
    t = chunk.times
    np.testing.assert_allclose(chunk.axis_positions[:, 0], 0.5 * accel * t ** 2, atol=1e-15)
    rads = printer.rads_per_m[0]
    np.testing.assert_allclose(chunk.velocities[:, 0], rads * accel * t, rtol=1e-12)
    np.testing.assert_allclose(chunk.accelerations[:, 0], rads * accel, rtol=1e-12)
    assert len(chunk) == np.count_nonzero(np.arange(100) * DT < sampler.planned_time_s)


def test_constant_speed_on_a_line_is_sampled_exactly(printer):
    path = finished_path(printer, polyline([[0, 0, 0], [0.1, 0, 0]]))
    speed = 0.05
    first = 0.5 * speed ** 2 / 1.0  # reach the speed at 1 m/s^2 over the first step
    s = np.concatenate([[0.0], first + np.linspace(0, 0.02, 41)])
    v = np.concatenate([[0.0], np.full(41, speed)])
    sampler = PathSampler(printer, path, DT)
    sampler.add(s, v)
    chunk = sampler.take(10_000)
    t = chunk.times
    cruising = t > speed / 1.0
    np.testing.assert_allclose(chunk.axis_positions[cruising, 0],
                               first + speed * (t[cruising] - speed / 1.0), atol=1e-15)
    np.testing.assert_allclose(chunk.accelerations[cruising], 0.0, atol=1e-12)


def test_finite_differences_of_samples_match_the_analytic_values_through_blends(printer):
    square = [[0, 0, 0], [0.02, 0, 0], [0.02, 0.02, 0], [0, 0.02, 0], [0, 0, 0]]
    wide = replace_limits(printer, blend_tolerance_m=0.0005)
    path = finished_path(wide, polyline(square, feed=0.2))
    horizon = path.horizon(0.0, 2000, GridSettings(horizon_m=1.0))
    s, v = feasible_speeds(horizon, accel=3.0, centripetal=3.0)
    sampler = PathSampler(wide, path, DT)
    sampler.add(s, v, end_of_job=True)
    chunks = sample_all(sampler, 137)
    x = joined(chunks, "axis_positions")[:, :3]
    q = joined(chunks, "positions")
    qd, qdd = joined(chunks, "velocities"), joined(chunks, "accelerations")
    fd_velocity = (q[2:] - q[:-2]) / (2 * DT)
    fd_accel = (q[2:] - 2 * q[1:-1] + q[:-2]) / DT ** 2
    peak_accel = np.abs(qdd).max()
    # velocities: central differences err by at most dt * |jump in acceleration| / 4 per sample
    assert np.abs(fd_velocity - qd[1:-1]).max() <= 0.5 * DT * 2 * peak_accel
    # accelerations: the differences never exceed the analytic peak (blends: no corner spike)
    assert np.abs(fd_accel).max() <= 1.01 * peak_accel
    assert np.median(np.abs(fd_accel - qdd[1:-1])) <= 1e-6 * peak_accel
    # and the path turned the corners on the arcs, never closer to a corner than the tolerance
    closest = np.linalg.norm(x - np.array([0.02, 0.0, 0.0]), axis=1).min()
    assert 0.0005 * (1 - 1e-9) <= closest <= 0.0005 + v.max() * DT


def test_positions_between_grid_points_lie_on_the_arc(printer):
    wide = replace_limits(printer, blend_tolerance_m=0.001)
    path = finished_path(wide, polyline([[0, 0, 0], [0.02, 0, 0], [0.02, 0.02, 0]]))
    horizon = path.horizon(0.0, 2000, GridSettings(max_ds_m=0.005, max_turn_deg=30.0, horizon_m=1.0))
    s, v = feasible_speeds(horizon, accel=3.0, centripetal=3.0)
    sampler = PathSampler(wide, path, DT)
    sampler.add(s, v, end_of_job=True)
    x = joined(sample_all(sampler), "axis_positions")[:, :2]
    arc = path.pieces.slice(1, 2)
    centre = arc.start[0, :2] - arc.radius[0] * arc.radial[0, :2]
    trim = 0.02 - arc.start[0, 0]
    on_arc = (x[:, 0] > 0.02 - trim + 1e-9) & (x[:, 1] < trim - 1e-9)
    assert on_arc.sum() > 5
    np.testing.assert_allclose(np.linalg.norm(x[on_arc] - centre, axis=1), arc.radius[0], rtol=1e-9)


def test_streaming_in_stretches_equals_all_at_once(printer):
    square = [[0, 0, 0], [0.02, 0, 0], [0.02, 0.02, 0.001], [0, 0.02, 0.001]]
    path = finished_path(printer, polyline(square, feed=0.15))
    horizon = path.horizon(0.0, 2000, GridSettings(horizon_m=1.0))
    s, v = feasible_speeds(horizon, accel=2.0, centripetal=2.0)
    whole = PathSampler(printer, path, DT)
    whole.add(s, v, end_of_job=True)
    reference = sample_all(whole)
    pieces = PathSampler(printer, path, DT)
    cuts = [0, 17, 18, 60, 61, len(s) - 1]
    taken = []
    for begin, end in zip(cuts[:-1], cuts[1:]):
        pieces.add(s[begin:end + 1], v[begin:end + 1], end_of_job=end == len(s) - 1)
        taken += sample_all(pieces, 23)
    for name in SampleChunk.ARRAYS:
        np.testing.assert_allclose(joined(taken, name), joined(reference, name), rtol=1e-12, atol=1e-12)
    assert taken[-1].end_of_job and not any(c.end_of_job for c in taken[:-1])
    assert np.allclose(np.diff(joined(taken, "times")), DT)


def test_samples_wait_until_the_next_stretch_decides_them(printer):
    path = finished_path(printer, polyline([[0, 0, 0], [0.05, 0, 0]]))
    horizon = path.horizon(0.0, 400, GridSettings(horizon_m=1.0))
    s, v = feasible_speeds(horizon, accel=2.0, centripetal=2.0)
    sampler = PathSampler(printer, path, DT)
    assert sampler.next_time_s is None and sampler.take(10) is None
    sampler.add(s[:31], v[:31])
    end = sampler.planned_time_s
    n = sampler.available()
    assert (n - 1) * DT < end <= n * DT
    point = sampler.point_at(0.5 * end)
    chunk = sampler.take(10_000)
    assert len(chunk) == n and sampler.take(1) is None
    index = int(round(0.5 * end / DT))
    assert chunk.axis_positions[index, 0] == pytest.approx(sampler_point_position(path, index * DT, s, v),
                                                           abs=1e-12)
    assert point.s == pytest.approx(sampler_point_position(path, 0.5 * end, s, v), abs=1e-12)
    assert point.speed > 0 and sampler.point_at(end).speed == pytest.approx(v[30])
    assert sampler.next_sample_s <= s[30]


def sampler_point_position(path, time_s, s, v):
    """s at time_s by integrating the steps directly (the reference for point_at)."""
    ds = np.diff(s)
    dt = 2 * ds / (v[:-1] + v[1:])
    begin = np.concatenate([[0.0], np.cumsum(dt)])
    i = int(np.searchsorted(begin, time_s, side="right") - 1)
    accel = (v[i + 1] ** 2 - v[i] ** 2) / (2 * ds[i])
    tau = time_s - begin[i]
    return s[i] + v[i] * tau + 0.5 * accel * tau ** 2


def test_dwell_rests_at_the_stop_point_for_its_seconds(printer):
    points = [[0, 0, 0, 0], [0.01, 0, 0, 0], [0.01, 0, 0, 0], [0.02, 0, 0, 0]]
    batch = polyline(points, dwell=[0, 0.25, 0])
    path = finished_path(printer, batch)
    horizon = path.horizon(0.0, 400, GridSettings(horizon_m=1.0))
    s, v = feasible_speeds(horizon, accel=2.0, centripetal=2.0)
    sampler = PathSampler(printer, path, DT)
    sampler.add(s, v, end_of_job=True)
    chunks = sample_all(sampler)
    x, line = joined(chunks, "axis_positions")[:, 0], joined(chunks, "line")
    at_stop = np.isclose(x, 0.01, atol=1e-12)
    assert at_stop.sum() * DT == pytest.approx(0.25, abs=2 * DT)
    assert np.all(line[at_stop][1:-1] == 0)
    np.testing.assert_allclose(joined(chunks, "velocities")[at_stop], 0.0, atol=1e-12)
    motion = 2 * (0.01 / 0.1 + 0.1 / 2.0)  # two 10 mm trapezoids: cruise at 0.1 m/s, ramps at 2 m/s^2
    assert sampler.planned_time_s == pytest.approx(motion + 0.25, rel=1e-9)


def test_extruder_only_move_moves_e_alone(printer):
    points = [[0, 0, 0, 0], [0.01, 0, 0, 0], [0.01, 0, 0, -0.001], [0.02, 0, 0, -0.001]]
    path = finished_path(printer, polyline(points, feed=0.03))
    horizon = path.horizon(0.0, 400, GridSettings(horizon_m=1.0))
    s, v = feasible_speeds(horizon, accel=2.0, centripetal=2.0)
    assert 0.011 in np.round(s, 12)
    sampler = PathSampler(printer, path, DT)
    sampler.add(s, v, end_of_job=True)
    chunks = sample_all(sampler)
    x = joined(chunks, "axis_positions")
    retracting = (x[:, 3] < -1e-12) & (x[:, 3] > -0.001 + 1e-12)
    assert retracting.any()
    np.testing.assert_allclose(x[retracting, 0], 0.01, atol=1e-15)
    e_motor = joined(chunks, "velocities")[:, 3]
    assert e_motor[retracting].max() < 0  # e turns backwards; a and b stand still
    np.testing.assert_allclose(joined(chunks, "velocities")[retracting, :2], 0.0, atol=1e-12)


def test_job_end_is_at_rest_on_the_last_chunk(printer):
    path = finished_path(printer, polyline([[0, 0, 0], [0.01, 0.01, 0]]))
    horizon = path.horizon(0.0, 400, GridSettings(horizon_m=1.0))
    s, v = feasible_speeds(horizon, accel=2.0, centripetal=2.0)
    sampler = PathSampler(printer, path, DT)
    sampler.add(s, v, end_of_job=True)
    chunks = sample_all(sampler, 50)
    last = chunks[-1]
    assert last.end_of_job and sampler.done and sampler.available() == 0
    np.testing.assert_allclose(last.axis_positions[-1, :3], [0.01, 0.01, 0], atol=1e-15)
    assert np.all(last.velocities[-1] == 0) and last.line[-1] == 0
    assert last.times[-1] >= sampler.planned_time_s > last.times[-1] - DT


def test_a_job_without_moves_gives_one_sample_at_the_start(printer):
    path = BlendedPath(printer)
    path.finish()
    sampler = PathSampler(printer, path, DT)
    sampler.finish()
    (chunk,) = sample_all(sampler)
    assert len(chunk) == 1 and chunk.end_of_job
    np.testing.assert_array_equal(chunk.axis_positions[0], printer.start_position_m)


def test_bad_stretches_are_refused(printer):
    path = finished_path(printer, polyline([[0, 0, 0], [0.05, 0, 0]]))
    sampler = PathSampler(printer, path, DT)
    with pytest.raises(ValueError, match="must start where the last ended"):
        sampler.add([0.001, 0.002], [0.0, 0.05])
    with pytest.raises(ValueError, match="speed 0 at both ends"):
        sampler.add([0.0, 0.001], [0.0, 0.0])
    with pytest.raises(ValueError, match="speeds must be >= 0"):
        sampler.add([0.0, 0.001], [0.0, -1.0])
    with pytest.raises(ValueError, match="past the final path"):
        sampler.add([0.0, 0.06], [0.0, 0.05])
    with pytest.raises(ValueError, match="must end at rest"):
        sampler.add([0.0, 0.001], [0.0, 0.05], end_of_job=True)
    stop = finished_path(printer, polyline([[0, 0, 0], [0.01, 0, 0], [0.01, 0, 0], [0.02, 0, 0]],
                                           dwell=[0, 0.1, 0]))
    with pytest.raises(ValueError, match="rests at s 0.01, which is no point"):
        PathSampler(printer, stop, DT).add([0.0, 0.005, 0.015], [0.0, 0.05, 0.05])
    with pytest.raises(ValueError, match="is a rest of the path but has speed"):
        PathSampler(printer, stop, DT).add([0.0, 0.005, 0.01, 0.015], [0.0, 0.05, 0.05, 0.05])
    open_path = BlendedPath(printer)
    open_path.add(polyline([[0, 0, 0], [0.05, 0, 0]]))
    with pytest.raises(ValueError, match="past the final path"):
        PathSampler(printer, open_path, DT).add([0.0, 0.03], [0.0, 0.05])


def test_a_streamed_path_sampled_as_it_grows_equals_one_shot(printer):
    """Moves arrive in batches; stretches are committed up to final_s as it advances and the
    consumed head of the path is dropped behind the sampler: the samples are those of the
    whole job planned at once."""
    rng = np.random.default_rng(11)
    points = np.cumsum(rng.uniform(-0.004, 0.004, (60, 4)), axis=0)
    points[:, 2:] = np.abs(points[:, 2:])
    moves = polyline(points, feed=0.12)
    whole = finished_path(printer, moves)
    horizon = whole.horizon(0.0, 20_000, GridSettings(horizon_m=10.0))
    s, v = feasible_speeds(horizon, accel=2.0, centripetal=2.0)
    reference = PathSampler(printer, whole, DT)
    reference.add(s, v, end_of_job=True)
    expected = sample_all(reference)

    path = BlendedPath(printer)
    sampler = PathSampler(printer, path, DT)
    committed, taken, held = 0, [], []
    for begin in range(0, len(moves), 9):
        path.add(moves.slice(begin, begin + 9))
        if begin + 9 >= len(moves):
            path.finish()
        reach = int(np.searchsorted(s, path.final_s + 1e-12, side="right")) - 1
        if reach > committed:
            sampler.add(s[committed:reach + 1], v[committed:reach + 1], end_of_job=reach == len(s) - 1)
            committed = reach
        taken += sample_all(sampler, 64)
        path.drop_before(sampler.next_sample_s)
        held.append(len(path.pieces))
    assert sampler.done
    for name in ("positions", "velocities", "accelerations", "line"):
        np.testing.assert_allclose(joined(taken, name), joined(expected, name), rtol=1e-12, atol=1e-12)
    assert max(held) < len(whole.pieces) / 2


def test_a_plan_that_runs_out_at_rest_says_where_it_rests(printer):
    """A stretch that ends at rest with more to come (a pause point): once every sample before
    its end is taken, rest_sample() is one sample at rest at the plan's end point itself, due
    with the next sample; the last sample before the end lies short of it. Still moving, or
    with samples left to take, there is none."""
    path = BlendedPath(printer)
    path.add(polyline([[0, 0, 0], [0.05, 0, 0], [0.05, 0, 0]]))       # a stop row at the end: the job goes on
    horizon = path.horizon(0.0, 400, GridSettings(horizon_m=1.0))
    s, v = feasible_speeds(horizon, accel=20.0, centripetal=2.0)
    sampler = PathSampler(printer, path, DT)
    sampler.add(s[:11], v[:11])                                          # ends moving
    sample_all(sampler)
    assert sampler.rest_sample() is None
    sampler.add(s[10:], v[10:])                                          # ends at rest at 0.05 m
    assert sampler.rest_sample() is None                                 # samples left to take
    chunks = sample_all(sampler)
    rest = sampler.rest_sample()
    assert rest is not None and len(rest) == 1
    assert rest.axis_positions[0, 0] == pytest.approx(0.05, abs=1e-12)
    assert joined(chunks, "axis_positions")[-1, 0] < 0.05 - 1e-7        # the last sample before the end
    assert np.all(rest.velocities == 0.0) and np.all(rest.accelerations == 0.0)
    assert rest.start_time_s == pytest.approx(sampler.next_time_s)
