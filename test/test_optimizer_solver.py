"""The optimizing planner's solver and its time-optimal reference, on grids built by hand."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from machine_models.config import load_machine
from machine_models.envelope import acceleration_interval
from machine_models.inverse_model import plant_from_machine, required_currents
from machine_models.motor import dq_current_bounds
from motion_planner.optimizer import sample_grids, solver as solver_module
from motion_planner.optimizer.reference import path_time
from motion_planner.optimizer.settings import SolverSettings
from motion_planner.optimizer.solver import Solver, horizon_time

MARGIN = 0.8
N_POINTS = 400
DS = 0.0005


@pytest.fixture(scope="module")
def printer():
    machine = load_machine("corexy_printer")
    return machine, plant_from_machine(machine)


@pytest.fixture(scope="module")
def solver():
    return Solver(SolverSettings(), N_POINTS, 4)


def straight_grid(length=0.1, speed_limit=1.0, current_scale=1.0):
    return sample_grids.grid_from_pieces([sample_grids.Line([0, 0], [length, 0])], DS, N_POINTS, 4,
                                         speed_limit, current_scale)


def rounded_square_grid(radius=0.002, speed_limit=0.5):
    corners = np.array([[0, 0], [0.04, 0], [0.04, 0.04], [0.0, 0.04], [0.0, 0.08]])
    return sample_grids.grid_from_pieces(sample_grids.rounded_polyline(corners, radius), DS, N_POINTS, 4, speed_limit)


def analytic_straight_profile(plant, length, speed_limit, s):
    """Time-optimal speed on a rest-to-rest x move at positions s: the acceleration envelope
    integrated finely by scipy in x = v^2 (forward from rest, backward from the end), capped."""
    direction = np.array([1.0, 0, 0, 0])
    # The envelope tabulated once on a fine speed grid (the model evaluated per ODE step is slow).
    speeds = np.linspace(0.0, speed_limit, 20001)
    table = {side: np.asarray(bound) for side, bound in zip(("lo", "hi"),
                                                             acceleration_interval(plant, direction, speeds, MARGIN))}

    def envelope(x, side):
        return 2.0 * np.interp(np.sqrt(max(x, 0.0)), speeds, table[side])

    def curve(side, start, end):
        solution = solve_ivp(lambda _, x: [envelope(x[0], side)], (start, end), [0.0], dense_output=True,
                             max_step=length / 4000, rtol=1e-8, atol=1e-12)
        return np.maximum(solution.sol(s)[0], 0.0)

    return np.sqrt(np.minimum.reduce([curve("hi", 0.0, length), curve("lo", length, 0.0),
                                      np.full_like(s, speed_limit ** 2)]))


def hard_current_use(plant, grid, v, margin):
    """Peak required / (margin x scale x hard dq bound) over both ends of every step, computed
    here from the grid and the speeds alone: a step's start with the geometry leaving its first
    point, its end with the geometry arriving at its last (both on the step's own piece)."""
    valid = np.asarray(grid.valid)
    count = int(valid.sum())
    ds = grid.ds[:count - 1]
    v = np.asarray(v[:count], float)
    accel = (v[1:] ** 2 - v[:-1] ** 2) / (2 * ds)
    worst = 0.0
    for rows, speeds, t, k in ((slice(0, count - 1), v[:-1], grid.tangent, grid.curvature),
                               (slice(1, count), v[1:], grid.arriving_tangent, grid.arriving_curvature)):
        velocity = t[rows] * speeds[:, None]
        acceleration = t[rows] * accel[:, None] + k[rows] * speeds[:, None] ** 2
        required = np.asarray(required_currents(plant, velocity, acceleration))
        rotor = velocity @ np.asarray(plant.kinematics.matrix).T
        lower, upper = (np.asarray(b) for b in dq_current_bounds(
            plant.motors, rotor, margin=(margin * grid.current_scale[rows])[:, None]))
        worst = max(worst, float(np.max(np.maximum(required / upper, required / lower))))
    return worst


def test_reference_matches_the_analytic_straight_move(printer, solver):
    _, plant = printer
    grid = straight_grid()
    s = np.concatenate([[0.0], np.cumsum(grid.ds[:grid.count - 1])])
    analytic = analytic_straight_profile(plant, 0.1, 1.0, s)
    v = solver.reference(grid, 0.0, plant, MARGIN)
    analytic_time = float(path_time(jnp.asarray(grid.ds[:grid.count]), jnp.asarray(analytic), jnp.ones(grid.count, bool)))
    reference_time = float(path_time(jnp.asarray(grid.ds), jnp.asarray(v), jnp.asarray(grid.valid)))
    assert analytic_time <= reference_time <= 1.02 * analytic_time
    assert np.all(v[:grid.count] <= analytic * 1.01 + 1e-3)
    assert hard_current_use(plant, grid, v, MARGIN) <= 1.0 + 1e-3


def test_solver_reaches_95_percent_of_the_analytic_straight_move(printer, solver):
    _, plant = printer
    grid = straight_grid()
    s = np.concatenate([[0.0], np.cumsum(grid.ds[:grid.count - 1])])
    analytic = analytic_straight_profile(plant, 0.1, 1.0, s)
    result = solver.solve(grid, 0.0, plant, MARGIN, solver.reference(grid, 0.0, plant, MARGIN))
    analytic_time = float(path_time(jnp.asarray(grid.ds[:grid.count]), jnp.asarray(analytic), jnp.ones(grid.count, bool)))
    assert result.ok
    assert analytic_time / result.time_s >= 0.95
    assert result.v.max() >= 0.95 * analytic.max()
    assert hard_current_use(plant, grid, result.v, MARGIN) <= 1.02


def test_reference_on_an_arc_respects_the_centripetal_limit(printer, solver):
    _, plant = printer
    radius = 0.001
    arc = sample_grids.Arc([0.0, 0.0], radius, 0.0, 3 * np.pi)
    grid = sample_grids.grid_from_pieces([arc], DS / 4, N_POINTS, 4, 1.0)
    v = solver.reference(grid, 0.0, plant, MARGIN)
    middle = slice(grid.count // 3, 2 * grid.count // 3)
    tangent, curvature = grid.tangent[middle], grid.curvature[middle]
    # Along the arc the actuators share v^2 / r differently as the tangent turns: at the
    # reference's speeds every point's interval is non-empty, and 5% faster some are empty.
    lo, hi = (np.asarray(b) for b in acceleration_interval(plant, tangent, v[middle], MARGIN, curvature))
    assert np.all(lo <= hi) and np.all(v[middle] < 0.9)
    lo, hi = (np.asarray(b) for b in acceleration_interval(plant, tangent, 1.05 * v[middle], MARGIN, curvature))
    assert np.any(lo > hi)
    # Every step is checked at both ends (and its middle), also where the tangent turns fast.
    assert hard_current_use(plant, grid, v, MARGIN) <= 1.0 + 1e-4


def test_solver_keeps_feed_limits_start_speed_and_final_rest(printer, solver):
    _, plant = printer
    v0 = 0.05
    reference, grid, _ = solver.feasible_reference(rounded_square_grid(), v0, plant, MARGIN)
    result = solver.solve(grid, v0, plant, MARGIN, reference)
    assert result.finite and result.within_limits
    assert result.v[0] == pytest.approx(v0)
    assert result.v[grid.count - 1] == 0.0 and np.all(result.v[grid.count:] == 0.0)
    assert np.all(result.v <= grid.speed_limit + 1e-6)
    # the corners slow it down and it recovers between them
    corner = np.argmax(np.linalg.norm(grid.curvature, axis=1))
    assert result.v[corner] < 0.8 * result.v[corner + 40]


def test_a_cruise_at_the_feed_runs_at_the_feed_not_just_below_it(printer, solver):
    """A long move whose feed binds: Adam's sigmoid never reaches the limit, so without the
    final at-limit step every cruise ran about 0.1% slow (the trapezoid beat the optimizer by
    5 ms on triangle.gcode)."""
    _, plant = printer
    feed = 0.1
    reference, grid, _ = solver.feasible_reference(straight_grid(length=0.1, speed_limit=feed), 0.0, plant, MARGIN)
    result = solver.solve(grid, 0.0, plant, MARGIN, reference)
    assert result.within_limits
    cruise = reference[:grid.count] >= feed * (1 - 1e-9)
    assert cruise.sum() > grid.count // 2
    assert np.all(result.v[:grid.count][cruise] == pytest.approx(feed, rel=1e-6))
    assert result.time_s <= horizon_time(grid, reference) * (1 + 1e-4)


def test_solver_stays_near_the_reference_and_within_the_margin(printer, solver):
    _, plant = printer
    # The planner's warm start: the reference repaired where a step's middle breaks the model.
    reference, grid, _ = solver.feasible_reference(rounded_square_grid(), 0.0, plant, MARGIN)
    result = solver.solve(grid, 0.0, plant, MARGIN, reference)
    reference_time = float(path_time(jnp.asarray(grid.ds), jnp.asarray(reference), jnp.asarray(grid.valid)))
    assert result.ok
    assert result.time_s <= 1.03 * reference_time
    assert hard_current_use(plant, grid, result.v, MARGIN) <= 1.02


def use_along_pieces(plant, pieces, grid, v, margin, per_step=9):
    """Peak required / (margin x hard dq bound) all along the path itself: per_step points
    inside every step, on the exact geometry of the piece the step lies on (v^2 linear in s,
    constant path acceleration), independent of how the grid describes its points."""
    count = grid.count
    s = np.concatenate([[0.0], np.cumsum(grid.ds[:count - 1])])
    v = np.asarray(v[:count], float)
    ends = np.cumsum([piece.length for piece in pieces])
    offsets = np.concatenate([[0.0], ends[:-1]])
    fraction = np.linspace(0.0, 1.0, per_step)
    worst = 0.0
    for i in range(count - 1):
        k = min(int(np.searchsorted(ends, 0.5 * (s[i] + s[i + 1]))), len(pieces) - 1)
        here = s[i] + fraction * (s[i + 1] - s[i])
        x = v[i] ** 2 + fraction * (v[i + 1] ** 2 - v[i] ** 2)
        accel = (v[i + 1] ** 2 - v[i] ** 2) / (2 * (s[i + 1] - s[i]))
        _, tangent, curvature = pieces[k].at(np.clip(here - offsets[k], 0.0, pieces[k].length))
        velocity = np.zeros((per_step, 4))
        acceleration = np.zeros((per_step, 4))
        velocity[:, :2] = tangent * np.sqrt(x)[:, None]
        acceleration[:, :2] = tangent * accel + curvature * x[:, None]
        required = np.asarray(required_currents(plant, velocity, acceleration))
        rotor = velocity @ np.asarray(plant.kinematics.matrix).T
        lower, upper = (np.asarray(b) for b in dq_current_bounds(plant.motors, rotor, margin=margin))
        worst = max(worst, float(np.max(np.maximum(required / upper, required / lower))))
    return worst


def test_plans_keep_the_margin_all_along_the_path_where_lines_meet_tight_blends(printer, solver):
    """Where a line meets a blend arc the curvature steps. Judged with one side only, a line's
    end at speed passed with the arc's centripetal term cancelling part of a CoreXY motor's
    tangential demand: the line itself asked up to 1.17 x the motor's current (short_segments)."""
    _, plant = printer
    rng = np.random.default_rng(7)
    heading, corners = 0.0, [np.zeros(2)]
    for _ in range(16):   # short moves, turns of 20-100 degrees, blends of a few tenths of a mm
        heading += np.radians(rng.uniform(20.0, 100.0)) * rng.choice([-1.0, 1.0])
        corners.append(corners[-1] + rng.uniform(0.002, 0.006) * np.array([np.cos(heading), np.sin(heading)]))
    pieces = sample_grids.rounded_polyline(np.array(corners), 0.0003)
    grid = sample_grids.grid_from_pieces(pieces, DS, N_POINTS, 4, 1.0, max_turn_rad=np.radians(5.0))   # as path.py
    reference, grid, _ = solver.feasible_reference(grid, 0.0, plant, MARGIN)
    assert use_along_pieces(plant, pieces, grid, reference, MARGIN) <= 1.02
    result = solver.solve(grid, 0.0, plant, MARGIN, reference)
    assert result.within_limits
    assert use_along_pieces(plant, pieces, grid, result.v, MARGIN) <= 1.02


def test_effort_scale_half_keeps_currents_within_half_the_limit(printer, solver):
    _, plant = printer
    grid = straight_grid(current_scale=0.5)
    result = solver.solve(grid, 0.0, plant, MARGIN, solver.reference(grid, 0.0, plant, MARGIN))
    assert result.within_limits
    full = straight_grid()
    assert hard_current_use(plant, full, result.v, MARGIN) <= 0.5 * 1.02
    faster = solver.solve(full, 0.0, plant, MARGIN, solver.reference(full, 0.0, plant, MARGIN))
    assert faster.time_s < result.time_s


def test_solver_is_deterministic(printer, solver):
    _, plant = printer
    grid = rounded_square_grid()
    reference = solver.reference(grid, 0.0, plant, MARGIN)
    first, second = (solver.solve(grid, 0.0, plant, MARGIN, reference) for _ in range(2))
    np.testing.assert_array_equal(first.v, second.v)
    np.testing.assert_array_equal(first.costs, second.costs)


def test_model_swap_changes_the_result_without_a_recompile(printer, solver):
    machine, plant = printer
    traces = solver.trace_count
    reference, grid, _ = solver.feasible_reference(rounded_square_grid(), 0.0, plant, MARGIN)
    nominal = solver.solve(grid, 0.0, plant, MARGIN, reference)
    weak_motors = plant.motors._replace(kt_nm_per_a=0.5 * plant.motors.kt_nm_per_a)
    weak = plant._replace(motors=weak_motors)
    reference, weak_grid, _ = solver.feasible_reference(rounded_square_grid(), 0.0, weak, 0.7)
    swapped = solver.solve(weak_grid, 0.0, weak, 0.7, reference)
    assert solver.trace_count == traces
    assert swapped.time_s > 1.05 * nominal.time_s
    assert swapped.within_limits


@pytest.mark.parametrize("where", ["grid", "plant"])
def test_injected_nan_is_reported_and_speeds_stay_finite(printer, solver, where):
    _, plant = printer
    grid = rounded_square_grid()
    reference = solver.reference(grid, 0.0, plant, MARGIN)
    if where == "grid":
        curvature = grid.curvature.copy()
        curvature[50, 0] = np.nan
        grid = grid._replace(curvature=curvature)
    else:
        plant = plant._replace(axes=plant.axes._replace(moving_mass_kg=plant.axes.moving_mass_kg.at[0].set(jnp.nan)))
    result = solver.solve(grid, 0.0, plant, MARGIN, reference)
    assert not result.ok and not result.finite
    assert np.all(np.isfinite(result.v))
    assert np.all(np.isfinite(solver.reference(grid, 0.0, plant, MARGIN)))


def test_cost_gradient_matches_finite_differences(printer):
    _, plant = printer
    grid = rounded_square_grid()
    with jax.enable_x64(True):
        wide = jax.tree.map(lambda a: jnp.asarray(np.asarray(a), jnp.float64), plant)
        horizon = solver_module.Horizon(*(jnp.asarray(np.asarray(getattr(grid, name)))
                                          for name in solver_module.Horizon._fields))
        knobs = solver_module.SolverKnobs(*(jnp.float64(x) for x in SolverSettings().knobs()))
        theta = jnp.asarray(np.random.default_rng(3).normal(0.0, 1.0, N_POINTS))

        def loss(t):
            return solver_module.cost(t, horizon, 0.0, wide, MARGIN, knobs, 0.2)

        gradient = np.asarray(jax.grad(loss)(theta))
        for index in (1, 40, 77, grid.count // 2, grid.count - 3):
            step = jnp.zeros(N_POINTS).at[index].set(1e-6)
            numeric = (float(loss(theta + step)) - float(loss(theta - step))) / 2e-6
            assert gradient[index] == pytest.approx(numeric, rel=1e-4, abs=1e-8)
        assert np.all(gradient[grid.count:] == 0.0) and gradient[0] == 0.0


def test_wrong_shapes_and_settings_are_refused_by_name(printer, solver):
    _, plant = printer
    with pytest.raises(ValueError, match="grid.ds"):
        solver.solve(straight_grid()._replace(ds=np.zeros(5)), 0.0, plant, MARGIN, np.zeros(N_POINTS))
    with pytest.raises(ValueError, match="v_init"):
        solver.solve(straight_grid(), 0.0, plant, MARGIN, np.zeros(5))
    with pytest.raises(ValueError, match="solver.learning_rate"):
        SolverSettings(learning_rate=-1.0)
    with pytest.raises(ValueError, match="solver.saturation"):
        SolverSettings(saturation="relu")
    with pytest.raises(ValueError, match="solver.iterations"):
        SolverSettings(iterations=0)
    with pytest.raises(ValueError, match="solver.bogus"):
        SolverSettings.from_parameters({"solver.bogus": 1})
    assert SolverSettings.from_parameters({"solver.iterations": 7}).iterations == 7


def test_didt_is_taken_over_the_setpoint_interval_not_the_grid_step(printer):
    """A current ramping at 1000 A/s reads as 1000 A/s whatever the grid steps: steps ten times
    shorter than the 1 ms interval neither inflate it (the old difference over one step gave
    the same change over a tenth of the time) nor hide it."""
    _, plant = printer
    n, interval, slope = 60, 0.001, 1000.0
    for step in (1e-4, 2e-3):
        dt = np.full(n - 1, step)
        times = np.concatenate([[0.0], np.cumsum(dt)])
        current = np.repeat((slope * times)[:, None], 4, axis=1) * 1e-3
        currents = solver_module.StepCurrents(
            dt=jnp.asarray(dt), mask=jnp.ones(n - 1, bool), start=jnp.asarray(current[:-1]),
            end=jnp.asarray(current[1:]), rotor_start=jnp.zeros((n - 1, 4)), rotor_end=jnp.zeros((n - 1, 4)))
        horizon = solver_module.Horizon(ds=jnp.ones(n), tangent=jnp.zeros((n, 4)), curvature=jnp.zeros((n, 4)),
                                        arriving_tangent=jnp.zeros((n, 4)), arriving_curvature=jnp.zeros((n, 4)),
                                        speed_limit=jnp.ones(n), current_scale=jnp.ones(n),
                                        didt_scale=jnp.ones(n), valid=jnp.ones(n, bool))
        rate, _, _, mask = solver_module.current_rates(currents, plant, horizon, MARGIN, interval)
        rate, mask = np.asarray(rate), np.asarray(mask)[:, 0]
        assert mask.all()
        np.testing.assert_allclose(rate[:, 0], slope * 1e-3, rtol=1e-3)


def test_reference_keeps_every_step_within_the_hard_model(printer, solver):
    """On a tight blend at speed the bounds move within a step: the reference checks each
    step's start, middle and end (the passes judge a step as step_use does), so the repair
    that guards it has nothing left to do."""
    _, plant = printer
    grid = rounded_square_grid(radius=0.0005, speed_limit=1.0)
    plain = solver.reference(grid, 0.0, plant, MARGIN)
    v, repaired_grid, repaired = solver.feasible_reference(grid, 0.0, plant, MARGIN)
    assert repaired
    assert solver.step_use(grid, plain, plant, MARGIN).max() <= 1.0 + 1e-4
    np.testing.assert_allclose(v, plain)
    assert np.all(repaired_grid.speed_limit <= grid.speed_limit)
