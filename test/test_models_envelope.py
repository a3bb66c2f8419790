"""Envelopes and model-derived trapezoid limits: the limits keep every straight move within the
current margin, and they are tight."""
import jax.numpy as jnp
import numpy as np
import pytest

from machine_models.config import load_machine
from machine_models.envelope import (acceleration_interval, coupled_groups, move_limits,
                                     torque_speed_curve, trapezoid_limits_from_models,
                                     trapezoid_move_time)
from machine_models.inverse_model import current_excess, plant_from_machine
from machine_models.motor import dq_current_bounds

MARGIN = 0.8
MACHINES = ("corexy_printer", "cartesian_mill")


@pytest.fixture(scope="module", params=MACHINES)
def derived(request):
    machine = load_machine(request.param)
    return machine, trapezoid_limits_from_models(machine, MARGIN)


def straight_moves(machine, max_velocity, max_accel, n=21):
    """Every axis alone and 72 directions in the xy plane, each over an n x n grid of its box."""
    directions = [np.eye(machine.n_axes)[k] for k in range(machine.n_axes)]
    for angle in np.linspace(0.0, 2 * np.pi, 72, endpoint=False):
        directions.append(np.eye(machine.n_axes)[0] * np.cos(angle) + np.eye(machine.n_axes)[1] * np.sin(angle))
    directions = np.array(directions)
    speed, accel = move_limits(directions, max_velocity, max_accel)
    grid = np.linspace(-1.0, 1.0, n)
    velocity = directions[:, None, None, :] * (speed[:, None, None, None] * grid[None, :, None, None])
    acceleration = directions[:, None, None, :] * (accel[:, None, None, None] * grid[None, None, :, None])
    shape = (len(directions), n, n, machine.n_axes)
    return np.broadcast_to(velocity, shape), np.broadcast_to(acceleration, shape)


def test_derived_limits_keep_required_current_within_the_margin(derived):
    machine, (max_velocity, max_accel) = derived
    velocity, acceleration = straight_moves(machine, max_velocity, max_accel)
    excess = current_excess(plant_from_machine(machine), velocity, acceleration, MARGIN)
    assert float(jnp.max(excess)) <= 1e-4


def test_derived_limits_are_tight(derived):
    machine, (max_velocity, max_accel) = derived
    plant = plant_from_machine(machine)
    for grown in ((max_velocity, 1.05 * max_accel), (1.05 * max_velocity, max_accel)):
        velocity, acceleration = straight_moves(machine, *grown)
        assert float(jnp.max(current_excess(plant, velocity, acceleration, MARGIN))) > 1e-3


def test_corexy_diagonal_binds_the_xy_limits():
    machine = load_machine("corexy_printer")
    max_velocity, max_accel = trapezoid_limits_from_models(machine, MARGIN)
    # x alone could accelerate far harder at every allowed speed: the diagonals set the limit.
    plant = plant_from_machine(machine)
    x_only = np.zeros(4)
    x_only[0] = 1.0
    lo, hi = acceleration_interval(plant, x_only, np.linspace(-max_velocity[0], max_velocity[0], 11), MARGIN)
    assert float(jnp.min(hi)) > 1.5 * max_accel[0] and float(jnp.max(lo)) < -1.5 * max_accel[0]


def test_area_criterion_also_fits_and_gives_the_larger_box(derived):
    machine, (max_velocity, max_accel) = derived
    area_velocity, area_accel = trapezoid_limits_from_models(machine, MARGIN, move_length_m=None)
    velocity, acceleration = straight_moves(machine, area_velocity, area_accel)
    assert float(jnp.max(current_excess(plant_from_machine(machine), velocity, acceleration, MARGIN))) <= 1e-4
    assert np.all(area_velocity * area_accel >= max_velocity * max_accel * (1 - 1e-6))


def test_acceleration_interval_edges_are_where_the_current_runs_out():
    machine = load_machine("cartesian_mill")
    plant = plant_from_machine(machine)
    z_only = np.array([0.0, 0.0, 1.0])
    speeds = np.array([-0.03, 0.0, 0.03])
    lo, hi = (np.asarray(x) for x in acceleration_interval(plant, z_only, speeds, MARGIN))
    assert np.all(lo < 0) and np.all(hi > 0)
    # Holding or rising, gravity makes up the harder way; moving down, friction holds the head.
    assert np.all(hi[1:] < -lo[1:]) and hi[0] > -lo[0]
    for edge, step in ((hi, 1.01), (lo, 1.01), (hi, 0.99), (lo, 0.99)):
        excess = current_excess(plant, speeds[:, None] * z_only, (step * edge)[:, None] * z_only, MARGIN)
        assert (float(jnp.max(excess)) > 0) == (step > 1)


def test_torque_speed_curve_is_kt_times_the_dq_current_bounds():
    plant = plant_from_machine(load_machine("corexy_printer"))
    speeds = np.linspace(-150.0, 150.0, 31)
    lower, upper = torque_speed_curve(plant.motors, speeds)
    current_lower, current_upper = dq_current_bounds(plant.motors, speeds[:, None])
    assert upper.shape == (31, 4)
    np.testing.assert_allclose(upper, 0.17 * np.asarray(current_upper), rtol=1e-6)
    np.testing.assert_allclose(lower, 0.17 * np.asarray(current_lower), rtol=1e-6)
    smooth_lower, smooth_upper = torque_speed_curve(plant.motors, speeds, smooth=True)
    assert np.all(np.asarray(smooth_upper)[10:21] <= np.asarray(upper)[10:21] + 1e-6)


def test_coupled_groups_and_move_limits():
    printer, mill = (load_machine(name) for name in MACHINES)
    assert coupled_groups(printer.kinematic_params.matrix) == [(0, 1), (2,), (3,)]
    assert coupled_groups(mill.kinematic_params.matrix) == [(0,), (1,), (2,)]
    diagonal = np.array([[np.sqrt(0.5), np.sqrt(0.5), 0.0]])
    speed, accel = move_limits(diagonal, np.array([0.1, 0.2, 0.3]), np.array([4.0, 2.0, 1.0]))
    assert speed[0] == pytest.approx(0.1 / np.sqrt(0.5)) and accel[0] == pytest.approx(2.0 / np.sqrt(0.5))


def test_trapezoid_move_time_closed_forms():
    assert float(trapezoid_move_time(0.01, 0.1, 10.0)) == pytest.approx(0.01 / 0.1 + 0.1 / 10.0)
    assert float(trapezoid_move_time(0.0001, 0.1, 10.0)) == pytest.approx(2 * np.sqrt(0.0001 / 10.0))
    assert float(trapezoid_move_time(0.01, 0.1, 0.0)) == np.inf


def test_margin_outside_0_1_is_refused():
    with pytest.raises(ValueError, match="margin"):
        trapezoid_limits_from_models(load_machine("cartesian_mill"), margin=1.2)
