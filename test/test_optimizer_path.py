"""The optimizing planner's blended path: corner arcs, rests, speed limits, grids, streaming."""
import math
import threading
from typing import NamedTuple

import numpy as np
import pytest

from machine_models.config import ConfigError, load_machine, machine_from_parameters, machine_path, read_parameters_file
from motion_planner.ingest.moves import MoveBatch
from motion_planner.optimizer.path import BlendedPath, GridSettings, REST_STEPS, REVERSAL_RAD, STRAIGHT_RAD
from motion_planner.trapezoid.limits import junction_velocity_steps, replace_limits

FEED = 0.1


@pytest.fixture(scope="module")
def printer():
    return load_machine("corexy_printer")


@pytest.fixture(scope="module")
def mill():
    return load_machine("cartesian_mill")


def polyline(points, feed=FEED, **columns):
    points = np.asarray(points, float)
    if points.shape[1] == 3:
        points = np.hstack([points, np.zeros((len(points), 1))])
    n = len(points) - 1
    return MoveBatch.from_arrays(points[:-1], points[1:], np.full(n, feed),
                                 line=np.arange(1, n + 1), **columns)


def built(machine, *batches, finish=True):
    path = BlendedPath(machine)
    for batch in batches:
        path.add(batch)
    if finish:
        path.finish()
    return path


def turn_points(turn_deg, length=0.01):
    turn = math.radians(turn_deg)
    return [[0, 0, 0], [length, 0, 0], [length * (1 + math.cos(turn)), length * math.sin(turn), 0]]


class Arc(NamedTuple):
    s_begin: float
    s_end: float
    radius: float
    length: float


def arcs_of(path) -> list[Arc]:
    """The blend arcs, each as one (the path keeps it as two halves, one per move)."""
    pieces = path.pieces
    rows = np.flatnonzero(pieces.radius > 0)
    assert len(rows) % 2 == 0 and np.all(np.diff(rows)[0::2] == 1)
    return [Arc(pieces.s_begin[a], pieces.s_end[b], pieces.radius[a], pieces.length[a] + pieces.length[b])
            for a, b in zip(rows[0::2], rows[1::2])]


def dense(path, begin, end, n=2001):
    return np.linspace(begin, end, n)


def test_corner_arc_leaves_the_corner_by_the_tolerance_at_most(printer):
    tolerance = printer.limits.blend_tolerance_m
    for turn_deg in (10.0, 45.0, 90.0, 135.0, 170.0):
        path = built(printer, polyline(turn_points(turn_deg)))
        (arc,) = arcs_of(path)
        s = dense(path, arc.s_begin, arc.s_end)
        corner = np.array([0.01, 0.0, 0.0])
        distance = np.linalg.norm(path.evaluate(s).position[:, :3] - corner, axis=1)
        assert distance.min() <= tolerance * (1 + 1e-9)
        # the largest arc the tolerance allows (the moves are long): its midpoint is at the tolerance
        assert distance.min() == pytest.approx(tolerance, rel=1e-6)
        # it replaces the corner symmetrically, tangent to both moves at its ends
        half = math.radians(turn_deg) / 2
        radius = arc.radius
        assert radius == pytest.approx(tolerance * math.cos(half) / (1 - math.cos(half)), rel=1e-9)
        assert arc.length == pytest.approx(radius * math.radians(turn_deg), rel=1e-12)


def test_path_is_tangent_continuous_with_curvature_one_over_r_on_arcs(printer):
    square = [[0, 0, 0], [0.01, 0, 0], [0.01, 0.01, 0.002], [0, 0.01, 0.002], [0, 0, 0]]
    path = built(printer, polyline(square))
    pieces = path.pieces
    boundaries = pieces.s_end[:-1]
    eps = 1e-12   # across an arc's interior (the corner between its halves) the tangent turns by 2 eps / r
    before = path.evaluate(boundaries - eps).tangent[:, :3]
    after = path.evaluate(boundaries + eps).tangent[:, :3]
    np.testing.assert_allclose(before, after, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(after, axis=1), 1.0, atol=1e-12)
    for arc in arcs_of(path):
        s = dense(path, arc.s_begin, arc.s_end, 101)
        state = path.evaluate(s, s[0], s[-1])
        np.testing.assert_allclose(np.linalg.norm(state.curvature[:, :3], axis=1), 1 / arc.radius, rtol=1e-9)
        # curvature is perpendicular to the tangent and the tangent stays a unit vector
        np.testing.assert_allclose(np.sum(state.curvature[:, :3] * state.tangent[:, :3], axis=1), 0,
                                   atol=1e-6 / arc.radius)
        np.testing.assert_allclose(np.linalg.norm(state.tangent[:, :3], axis=1), 1.0, atol=1e-12)


def test_blend_takes_at_most_half_of_each_short_move(printer):
    wide = replace_limits(printer, blend_tolerance_m=0.01)  # much larger than the moves
    points = [[0, 0, 0], [0.002, 0, 0], [0.002, 0.0005, 0], [0.004, 0.0005, 0]]
    path = built(wide, polyline(points))
    pieces = path.pieces
    lines = pieces.radius == 0
    # the 0.5 mm move is consumed by its two blends exactly: no line of it is left
    assert lines.sum() == 2
    np.testing.assert_allclose(pieces.length[lines], [0.00175, 0.00175], rtol=1e-9)


def test_tessellated_circle_becomes_near_constant_curvature(printer):
    radius, n = 0.01, 360
    angle = np.linspace(0, 2 * math.pi, n + 1)
    points = np.stack([radius * np.cos(angle), radius * np.sin(angle), np.zeros(n + 1)], axis=1)
    path = built(printer, polyline(points))
    pieces = path.pieces
    # every facet is eaten by the blends on both of its sides: a chain of arcs
    assert np.count_nonzero(pieces.radius == 0) == 2  # the first and last half-facet
    inner = slice(1, -1)
    np.testing.assert_allclose(pieces.radius[inner], radius * math.cos(math.pi / n), rtol=1e-9)
    s = dense(path, pieces.s_end[0], pieces.s_begin[-1], 5000)
    curvature = np.linalg.norm(path.evaluate(s, s[0], s[-1]).curvature[:, :3], axis=1)
    assert curvature.max() / curvature.min() - 1 < 1e-9
    assert curvature.mean() == pytest.approx(1 / radius, rel=1e-4)


def test_extruder_is_linear_in_each_piece_continuous_and_conserved(printer):
    square = np.array([[0, 0, 0, 0], [0.01, 0, 0, 0.0004], [0.01, 0.01, 0, 0.0008],
                       [0, 0.01, 0, 0.0012]])
    path = built(printer, polyline(square))
    pieces = path.pieces
    ends = path.evaluate(pieces.s_end, hi=pieces.s_end)  # each piece's own end
    starts = path.evaluate(pieces.s_begin)
    np.testing.assert_allclose(ends.position[:-1, 3], starts.position[1:, 3], atol=1e-15)
    assert path.evaluate(path.end_s).position[3] == pytest.approx(0.0012, abs=1e-15)
    for index in range(len(pieces)):
        s = dense(path, pieces.s_begin[index], pieces.s_end[index], 11)
        e = path.evaluate(s, s[0], s[-1]).position[:, 3]
        np.testing.assert_allclose(np.diff(e, 2), 0.0, atol=1e-15)  # linear in s
    # on a line e follows the move's own ratio; the arc carries what it replaced
    assert pieces.unit[0, 3] == pytest.approx(0.04)
    turn = math.pi / 2
    assert pieces.unit[1, 3] == pytest.approx(0.04 * 2 * math.tan(turn / 2) / turn)


def test_rests_at_stops_dwells_extruder_moves_reversals_and_the_end(printer):
    x = [[0, 0, 0, 0], [0.01, 0, 0, 0], [0.01, 0, 0, 0], [0.02, 0, 0, 0], [0.02, 0, 0, -0.001],
         [0.03, 0, 0, -0.001], [0.025, 0, 0, -0.001], [0.025, 0.01, 0, -0.001]]
    points = np.array(x, float)
    batch = MoveBatch.from_arrays(points[:-1], points[1:], np.full(7, FEED),
                                  dwell=[0, 0.5, 0, 0, 0, 0, 0], line=np.arange(1, 8))
    path = built(printer, batch)
    grid_s = path.horizon(0.0, 400).s
    # rest points: the start, the stop row (dwell), both ends of the retraction, the reversal,
    # the end of the job; the right-angle corner after the reversal is blended
    expected = np.array([0.0, 0.01, 0.02, 0.021, 0.031])
    assert np.all(path.rest_at(expected))
    assert np.all(path.speed_limit(expected) == 0.0)
    assert np.all(np.isin(np.round(expected, 12), np.round(grid_s, 12)))
    assert path.rest_at(np.array([path.end_s]))[0]
    assert path.dwell_at(np.array([0.01, 0.02]))[0] == 0.5
    assert path.dwell_at(np.array([0.01, 0.02]))[1] == 0.0
    assert len(arcs_of(path)) == 1  # only the last corner
    assert not path.rest_at(np.array([0.005, 0.0355])).any()


def test_reversal_and_straight_thresholds(printer):
    reversal = built(printer, polyline(turn_points(math.degrees(REVERSAL_RAD) + 0.1)))
    assert len(arcs_of(reversal)) == 0 and reversal.rest_at(np.array([0.01]))[0]
    straight = built(printer, polyline(turn_points(math.degrees(STRAIGHT_RAD) * 0.5)))
    assert len(arcs_of(straight)) == 0 and not straight.rest_at(np.array([0.01]))[0]
    assert straight.speed_limit(np.array([0.01]))[0] == FEED


def test_speed_limit_is_feed_rapid_and_actuator_velocity(printer):
    # corexy: along x both motors turn at 196 rad/m, along the diagonal one at 277: 110 rad/s caps
    points = [[0, 0, 0], [0.05, 0, 0], [0.1, 0.05, 0]]
    fast = polyline(points, feed=5.0)
    path = built(printer, fast)
    along_x, diagonal = path.speed_limit(np.array([0.02, 0.07 + 0.05 * (math.sqrt(2) - 1)]))
    rads = abs(printer.rads_per_m[0])
    assert along_x == pytest.approx(110.0 / rads)
    assert diagonal == pytest.approx(110.0 / (math.sqrt(2) * rads))
    rapid = MoveBatch.from_arrays([[0, 0, 0, 0]], [[0.05, 0, 0, 0]], [math.inf], rapid=[True])
    assert built(printer, rapid).speed_limit(np.array([0.02]))[0] == pytest.approx(
        min(printer.limits.rapid_velocity_m_s, 110.0 / rads))
    assert built(printer, polyline(points, feed=0.02)).speed_limit(np.array([0.02]))[0] == 0.02


def test_grid_points_steps_and_turning(printer):
    square = [[0, 0, 0], [0.02, 0, 0], [0.02, 0.003, 0], [0, 0.003, 0]]
    settings = GridSettings(max_ds_m=5e-4, max_turn_deg=3.0, horizon_m=1.0)
    wide = replace_limits(printer, blend_tolerance_m=0.0005)
    path = built(wide, polyline(square))
    horizon = path.horizon(0.0, 2000, settings)
    grid, count = horizon.grid, horizon.grid.count
    s = horizon.s[:count]
    pieces = path.pieces
    boundaries = np.concatenate([pieces.s_begin, [path.end_s]])
    assert np.all(np.min(np.abs(boundaries[:, None] - s[None, :]), axis=1) == 0.0)
    assert np.all(grid.ds[:count - 1] <= settings.max_ds_m * (1 + 1e-12))
    assert np.all(grid.ds[:count - 1] > 0) and grid.ds[count - 1] == 0
    np.testing.assert_allclose(grid.ds[:count - 1], np.diff(s))
    turning = np.arccos(np.clip(np.sum(grid.tangent[1:count, :3] * grid.tangent[:count - 1, :3], axis=1), -1, 1))
    assert np.degrees(turning.max()) <= 3.0 + 1e-9
    assert grid.speed_limit[0] == 0 and grid.speed_limit[count - 1] == 0
    # padding
    assert not grid.valid[count:].any() and np.all(grid.ds[count:] == 0)
    assert np.all(horizon.s[count:] == s[-1])


def test_grid_stops_at_horizon_length_or_point_count(printer):
    path = built(printer, polyline([[0, 0, 0], [0.1, 0, 0]]))
    by_length = path.horizon(0.01, 1000, GridSettings(horizon_m=0.02))
    assert by_length.s[0] == 0.01 and by_length.s[by_length.grid.count - 1] == pytest.approx(0.03)
    assert by_length.grid.count == 41   # 0.5 mm steps; no rest within (the horizon starts at speed)
    by_points = path.horizon(0.0, 10)
    assert by_points.grid.count == 10 and by_points.grid.valid.all()
    assert by_points.s[-1] == pytest.approx((10 - 1 - len(REST_STEPS)) * 5e-4)   # finer beside the job start


def test_grid_is_finer_beside_a_rest_point(printer):
    """A reversal rests: the steps beside it are REST_STEPS of max_ds_m, so a start from rest
    is not capped at v1^2 / 2 ds by one long first step."""
    path = built(printer, polyline([[0, 0, 0], [0.01, 0, 0], [0.0, 0, 0]]))
    horizon = path.horizon(0.0, 200)
    s = horizon.s[:horizon.grid.count]
    beside = np.concatenate([0.01 - REST_STEPS * 5e-4, 0.01 + REST_STEPS * 5e-4])
    assert np.all(np.min(np.abs(s[:, None] - beside[None, :]), axis=0) < 1e-12)
    assert np.all(np.diff(s) > 0)


def test_evaluate_agrees_with_numerical_derivatives(printer):
    rng = np.random.default_rng(7)
    points = np.cumsum(rng.uniform(-0.004, 0.004, (12, 4)), axis=0)
    points[:, 3] = np.linspace(0, 0.001, 12)
    wide = replace_limits(printer, blend_tolerance_m=0.0003)
    path = built(wide, polyline(points))
    pieces = path.pieces
    for index in range(len(pieces)):
        radius = pieces.radius[index]
        h = 1e-5 if radius == 0 else 1e-3 * radius  # central differences err by h^2 / r^2
        if pieces.length[index] < 10 * h:
            continue
        s = np.linspace(pieces.s_begin[index] + 2 * h, pieces.s_end[index] - 2 * h, 7)
        lo, hi = np.full(7, pieces.s_begin[index]), np.full(7, pieces.s_end[index])
        state = path.evaluate(s, lo, hi)
        forward, backward = path.evaluate(s + h, lo, hi), path.evaluate(s - h, lo, hi)
        tangent = (forward.position - backward.position) / (2 * h)
        curvature = (forward.position - 2 * state.position + backward.position) / h ** 2
        np.testing.assert_allclose(state.tangent, tangent, atol=1e-6)
        scale = max(1.0, np.abs(state.curvature).max())
        np.testing.assert_allclose(state.curvature, curvature, atol=1e-4 * scale)


def test_streaming_in_batches_equals_all_at_once(printer):
    rng = np.random.default_rng(3)
    points = np.cumsum(rng.uniform(-0.003, 0.003, (40, 4)), axis=0)
    whole = polyline(points)
    at_once = built(printer, whole).pieces
    streamed = BlendedPath(printer)
    finals = []
    for begin in range(0, len(whole), 7):
        streamed.add(whole.slice(begin, begin + 7))
        final_s = streamed.final_s
        finals.append((final_s, streamed.evaluate(np.linspace(0, final_s, 50)).position))
    streamed.finish()
    for name in ("s_begin", "length", "start", "unit", "radius", "rest_end", "line"):
        np.testing.assert_allclose(getattr(streamed.pieces, name), getattr(at_once, name), atol=1e-15)
    # the geometry before final_s never changed as more moves arrived
    for final_s, positions in finals:
        np.testing.assert_allclose(streamed.evaluate(np.linspace(0, final_s, 50)).position, positions,
                                   atol=1e-15)


def test_reading_the_path_changes_none_of_its_state(printer):
    """The node's status timer and the sampler read paths from their own threads: a read must
    not write (a lazily filled cache, written from a reader's thread while the planner extended
    the path, once held stale pieces and cut a stretch past the final end)."""
    path = BlendedPath(printer)
    path.add(polyline(turn_points(60.0)))
    state = dict(vars(path))
    s = np.linspace(path.start_s, path.end_s, 30)
    path.pieces, path.start_s, path.end_s, path.final_s, path.finished, path.junction_steps
    path.evaluate(s), path.speed_limit(s), path.rest_at(s), path.rest_points(), path.dwell_at(s)
    path.horizon(0.0, 64)
    assert vars(path).keys() == state.keys()
    assert all(vars(path)[name] is value for name, value in state.items())


def test_a_path_read_from_another_thread_while_it_grows_is_never_stale(printer):
    rng = np.random.default_rng(5)
    moves = polyline(np.cumsum(rng.uniform(-0.003, 0.003, (400, 4)), axis=0))
    read, alone = BlendedPath(printer), BlendedPath(printer)
    stop = threading.Event()

    def reader():
        while not stop.is_set():
            read.pieces, read.final_s, read.end_s

    thread = threading.Thread(target=reader)
    thread.start()
    try:
        for begin in range(0, len(moves), 3):
            for path in (read, alone):
                path.add(moves.slice(begin, begin + 3))
            assert read.final_s == alone.final_s
            np.testing.assert_array_equal(read.pieces.s_end, alone.pieces.s_end)
    finally:
        stop.set()
        thread.join()


def test_the_tail_rests_until_more_moves_arrive(printer):
    path = BlendedPath(printer)
    path.add(polyline(turn_points(90.0)))
    assert path.rest_at(np.array([path.end_s]))[0]
    assert path.end_s == pytest.approx(path.pieces.length.sum())
    # the blend with a next move may still take up to half of the last move
    assert path.end_s - path.final_s == pytest.approx(0.005)
    final_s = path.final_s
    before = path.evaluate(np.linspace(0, final_s, 20)).position
    path.add(polyline([[0.01, 0.01, 0], [0.0, 0.01, 0]]))
    assert path.final_s > final_s
    np.testing.assert_array_equal(path.evaluate(np.linspace(0, final_s, 20)).position, before)


def test_dropping_the_head_keeps_memory_bounded(printer):
    path = BlendedPath(printer)
    angle = np.linspace(0, 200 * math.pi, 20001)
    points = np.stack([0.1 + 0.01 * np.cos(angle), 0.1 + 0.01 * np.sin(angle), np.zeros_like(angle)], axis=1)
    moves = polyline(points)
    sizes = []
    for begin in range(0, len(moves), 500):
        path.add(moves.slice(begin, begin + 500))
        path.drop_before(path.final_s - 0.01)
        sizes.append(len(path.pieces))
    assert max(sizes) < 2000
    s = np.linspace(path.start_s, path.final_s, 100)
    radius = np.linalg.norm(path.evaluate(s).position[:, :2] - 0.1, axis=1)
    np.testing.assert_allclose(radius, 0.01, atol=printer.limits.blend_tolerance_m)


def test_a_job_without_moves_rests_at_the_start(printer):
    path = built(printer)
    horizon = path.horizon(0.0, 8)
    assert horizon.grid.count == 1
    np.testing.assert_array_equal(horizon.grid.position[0], printer.start_position_m)


def test_mill_has_no_extruder_column(mill):
    path = built(mill, polyline([[0, 0, 0], [0.01, 0, 0], [0.01, 0.01, -0.001]]))
    assert path.pieces.start.shape[1] == 3
    assert len(arcs_of(path)) == 1


def test_blend_tolerance_is_validated():
    parameters = read_parameters_file(machine_path("corexy_printer"))
    for bad in (0.0, -1e-5):
        parameters["machine.limits.blend_tolerance_m"] = bad
        with pytest.raises(ConfigError, match="blend_tolerance_m: must be > 0"):
            machine_from_parameters(parameters)
    del parameters["machine.limits.blend_tolerance_m"]
    with pytest.raises(ConfigError, match="blend_tolerance_m: missing"):
        machine_from_parameters(parameters)


def test_a_batch_that_does_not_continue_the_path_is_refused(printer):
    path = BlendedPath(printer)
    path.add(polyline([[0, 0, 0], [0.01, 0, 0]]))
    with pytest.raises(ValueError, match="line 1: the move starts at .* not where the last one ended"):
        path.add(polyline([[0.02, 0, 0], [0.03, 0, 0]]))


def test_zero_feed_is_refused_with_its_line(printer):
    with pytest.raises(ValueError, match="line 1: a move needs a feed > 0"):
        built(printer, polyline([[0, 0, 0], [0.01, 0, 0]], feed=0.0))



def test_a_step_in_extrusion_per_mm_caps_the_speed_where_it_steps(printer):
    """A priming move (12 mm of filament over 2 mm) meets a printing move (0.03 per mm) at a
    corner: the extruder's velocity steps with the path speed where the tangent's e column
    steps, so there the speed is capped at the axis's step / the jump; elsewhere it is not."""
    steps = junction_velocity_steps(printer, 0.001)
    assert steps.shape == (4,) and np.all(steps > 0)
    points = [[0, 0, 0, 0], [0.002, 0, 0, 0.012], [0.002, 0.02, 0, 0.0126]]
    capped = BlendedPath(printer, steps)
    plain = BlendedPath(printer)
    for path in (capped, plain):
        path.add(polyline(points, feed=0.2))
        path.finish()
    grid = capped.horizon(0.0, 400).grid
    count = grid.count
    s = capped.horizon(0.0, 400).s[:count]
    (_, before), (_, after) = capped._sides(capped.pieces, s)
    jump = np.abs(after.tangent[:, 3] - before.tangent[:, 3])
    stepping = jump > 1e-9
    assert stepping.any()
    assert np.all(grid.speed_limit[:count][stepping] * jump[stepping] <= steps[3] * (1 + 1e-9))
    uncapped = plain.horizon(0.0, 400).grid.speed_limit[:count]
    assert np.all(uncapped[stepping] > grid.speed_limit[:count][stepping])
    np.testing.assert_array_equal(grid.speed_limit[:count][~stepping], uncapped[~stepping])


def test_every_grid_point_where_pieces_meet_carries_both_sides_geometry(printer):
    """A step is judged on its own piece at both ends (grid.py): where a line meets a blend arc
    the point leaves with the arc's curvature and arrives with the line's, and the reverse at
    the arc's end; everywhere else the two sides agree."""
    path = built(printer, polyline(turn_points(90.0)))
    (arc,) = arcs_of(path)
    horizon = path.horizon(0.0, 400)
    grid, count = horizon.grid, horizon.grid.count
    s = horizon.s[:count]
    radius = arc.radius
    start = int(np.flatnonzero(s == arc.s_begin)[0])
    end = int(np.flatnonzero(np.isclose(s, arc.s_end, rtol=0.0, atol=1e-12))[0])
    leaving = np.linalg.norm(grid.curvature[:count, :3], axis=1)
    arriving = np.linalg.norm(grid.arriving_curvature[:count, :3], axis=1)
    assert leaving[start] == pytest.approx(1 / radius) and arriving[start] == 0.0
    assert leaving[end] == 0.0 and arriving[end] == pytest.approx(1 / radius)
    elsewhere = np.ones(count, bool)
    elsewhere[[start, end]] = False
    elsewhere[0] = False   # nothing arrives at the horizon's first point
    np.testing.assert_allclose(grid.arriving_curvature[:count][elsewhere], grid.curvature[:count][elsewhere], atol=1e-9)
    np.testing.assert_allclose(grid.arriving_tangent[:count][elsewhere], grid.tangent[:count][elsewhere], atol=1e-9)


def test_each_half_of_a_blend_runs_at_most_at_its_own_moves_feed(printer):
    """A travel (0.12 m/s) meets a print move (0.018 m/s) at a 45 degree corner: the blend's
    first half replaces the travel's end and may run at the travel's feed, its second half the
    print move's start, and the corner between them takes the lower feed, as a trapezoid's
    junction does. (One arc at the lower feed held the travel to the print feed there.)"""
    points = np.array([[0.0, 0.0, 0.0, 0.0], [0.01, 0.0, 0.0, 0.0], [0.017, 0.007, 0.0, 0.0003]])
    batch = MoveBatch.from_arrays(points[:-1], points[1:], np.array([0.12, 0.018]), line=np.array([1, 2]))
    path = built(printer, batch)
    (arc,) = arcs_of(path)
    corner = 0.5 * (arc.s_begin + arc.s_end)
    inside = np.array([arc.s_begin + 0.1 * arc.length, corner, arc.s_end - 0.1 * arc.length])
    travel_side, at_corner, print_side = path.speed_limit(inside)
    assert print_side == pytest.approx(0.018) and at_corner == pytest.approx(0.018)
    assert travel_side > 0.1
    assert list(path.evaluate(inside).line) == [1, 2, 2]
    assert np.isclose(path.horizon(0.0, 400).s, corner, rtol=0.0, atol=1e-12).any()   # a grid point at the corner
