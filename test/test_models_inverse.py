"""Inverse model: currents required for axis velocities and accelerations, on both machines."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from machine_models import kinematics
from machine_models.config import load_machine
from machine_models.inverse_model import (current_excess, plant_from_machine, required_axis_forces,
                                          required_currents, required_torques)


@pytest.fixture(scope="module")
def printer():
    return plant_from_machine(load_machine("corexy_printer"))


@pytest.fixture(scope="module")
def mill():
    return plant_from_machine(load_machine("cartesian_mill"))


def without_friction_and_inertia(plant):
    motors = plant.motors._replace(coulomb_friction_nm=0.0 * plant.motors.kd_nm_s_per_rad,
                                   kd_nm_s_per_rad=0.0 * plant.motors.kd_nm_s_per_rad)
    return plant._replace(motors=motors)


def test_kinematic_torques_balance_power(printer):
    states = np.random.default_rng(3).normal(size=(2, 16, 4))
    forces, velocity = states[0] * 10.0, states[1] * 0.1
    torques = kinematics.actuator_torques(printer.kinematics, forces)
    speed = kinematics.inverse_kinematics(printer.kinematics, velocity)
    np.testing.assert_allclose(np.sum(torques * speed, axis=-1), np.sum(forces * velocity, axis=-1),
                               rtol=1e-4, atol=1e-5)


def test_torques_are_forces_divided_by_rads_per_m_not_multiplied(mill):
    plant = without_friction_and_inertia(mill)
    plant = plant._replace(motors=plant.motors._replace(rotor_inertia_kg_m2=0.0 * plant.motors.kd_nm_s_per_rad))
    accel = jnp.array([1.0, 0.0, 0.0])
    torque = required_torques(plant, jnp.zeros(3), accel)
    assert float(torque[0]) == pytest.approx(4.0 / 785.398163397, rel=1e-5)


def test_mill_z_needs_current_to_hold_still_against_gravity(mill):
    current = required_currents(mill, jnp.zeros(3), jnp.zeros(3))
    expected = 2.0 * 9.81 / 1570.796326795 / 0.17
    assert float(current[2]) == pytest.approx(expected, rel=1e-5)
    assert float(current[0]) == 0.0 and float(current[1]) == 0.0


def test_corexy_pure_x_splits_torque_equally_and_pure_y_oppositely(printer):
    velocity, accel = jnp.array([0.2, 0.0, 0.0, 0.0]), jnp.array([5.0, 0.0, 0.0, 0.0])
    torque = required_torques(printer, velocity, accel)
    assert float(torque[0]) == pytest.approx(float(torque[1]), rel=1e-6)
    assert abs(float(torque[0])) > 0
    torque_y = required_torques(printer, velocity[jnp.array([1, 0, 2, 3])], accel[jnp.array([1, 0, 2, 3])])
    assert float(torque_y[0]) == pytest.approx(-float(torque_y[1]), rel=1e-6)


def test_actuator_friction_follows_actuator_velocity_not_acceleration(printer):
    massless = printer._replace(axes=printer.axes._replace(moving_mass_kg=0.0 * printer.axes.moving_mass_kg))
    inertia_free = massless._replace(motors=massless.motors._replace(
        rotor_inertia_kg_m2=0.0 * massless.motors.rotor_inertia_kg_m2))
    at_rest = required_torques(inertia_free, jnp.zeros(4), jnp.array([5.0, -3.0, 1.0, 2.0]))
    np.testing.assert_allclose(at_rest, 0.0, atol=1e-9)
    velocity = jnp.array([0.1, 0.05, 0.0, 0.0])
    moving = required_torques(inertia_free, velocity, jnp.zeros(4))
    speed = kinematics.inverse_kinematics(printer.kinematics, velocity)
    motors = printer.motors
    rotor = np.tanh(np.asarray(speed) / 0.2) * motors.coulomb_friction_nm + motors.kd_nm_s_per_rad * speed
    axes = kinematics.actuator_torques(printer.kinematics, required_axis_forces(massless.axes, velocity, 0.0 * velocity))
    np.testing.assert_allclose(moving, rotor + axes, rtol=1e-5, atol=1e-7)


def test_cnc_form_is_the_same_function_with_actuator_friction_zero(mill):
    plant = without_friction_and_inertia(mill)
    velocity, accel = jnp.array([0.03, -0.02, 0.01]), jnp.array([0.5, 0.2, -0.3])
    torque = required_torques(plant, velocity, accel)
    rads_per_m = np.array([785.398163397, 785.398163397, 1570.796326795])
    forces = np.asarray(required_axis_forces(mill.axes, velocity, accel))
    expected = forces / rads_per_m + np.asarray(mill.motors.rotor_inertia_kg_m2) * rads_per_m * np.asarray(accel)
    np.testing.assert_allclose(torque, expected, rtol=1e-5)


def test_time_series_jit_and_grad(printer):
    series = jnp.linspace(0.0, 1.0, 24)[:, None] * jnp.array([0.2, -0.1, 0.01, 0.05])
    currents = jax.jit(required_currents)(printer, series, 3.0 * series)
    assert currents.shape == (24, 4)
    grad = jax.grad(lambda v: jnp.sum(required_currents(printer, v, v) ** 2))(series)
    assert np.all(np.isfinite(np.asarray(grad)))


def test_current_excess_is_zero_at_rest_and_positive_for_an_impossible_move(mill):
    assert float(jnp.max(current_excess(mill, jnp.zeros(3), jnp.zeros(3), 0.8))) == 0.0
    excess = current_excess(mill, jnp.array([0.05, 0.0, 0.0]), jnp.array([100.0, 0.0, 0.0]), 0.8)
    assert float(excess[0]) > 1.0 and float(excess[1]) == 0.0
