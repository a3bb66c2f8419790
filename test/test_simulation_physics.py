"""Simulated machine, piece by piece: the exact winding step against an ODE solver, the bridge
limit, the coupled mechanics against the inverse model, the encoder, the MAXL interpolator, the
Kalman observer and the firmware's default gains. No jitted chunk here: these run in a second."""
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from machine_models.config import load_machine
from machine_models.inverse_model import plant_from_machine, required_torques
from machine_models.loop_tuning import actuator_inertia, current_loop_gains
from motor_driver_bridge.driver_config import configure_for
from motor_driver_bridge.simulation import encoder as enc
from motor_driver_bridge.simulation import firmware as fw
from motor_driver_bridge.simulation import plant as pl
from motor_driver_bridge.simulation import spline
from motor_driver_bridge.simulation.observer import ObserverState, observe, steady_state_gain, transition
from motor_driver_bridge.simulation.phasor import small_angle_cos_sin, small_angle_error_bound, small_angle_sinc

DT = 1e-4


@pytest.fixture(scope="module")
def machine():
    return load_machine("corexy_printer")


@pytest.fixture(scope="module")
def truth(machine):
    with jax.enable_x64(True):
        return plant_from_machine(machine, truth=True)


@pytest.fixture(scope="module")
def constants(truth, machine):
    with jax.enable_x64(True):
        limit = 1.3 * np.asarray(machine.true_motors.current_limit_a)
        return pl.plant_constants(truth, DT, limit, np.zeros(machine.n_actuators))


def dq_ode(motor, speed, start, voltage_at_start):
    """The dq winding equations with the PWM voltage fixed in the stator (it turns back by
    w_e t in the rotor frame), integrated by scipy with the tick's integrals of i_q, v . i and
    R i^2 alongside: the reference for the exact step."""
    r, l, p, ke = (float(motor.resistance_ohm), float(motor.inductance_h), float(motor.pole_pairs),
                   float(motor.ke_v_s_per_rad))
    we = p * speed

    def rate(t, y):
        vd = voltage_at_start[0] * np.cos(we * t) + voltage_at_start[1] * np.sin(we * t)
        vq = voltage_at_start[1] * np.cos(we * t) - voltage_at_start[0] * np.sin(we * t)
        i_d, i_q = y[0], y[1]
        return [(vd - r * i_d + we * l * i_q) / l, (vq - r * i_q - we * l * i_d - ke * speed) / l,
                i_q, vd * i_d + vq * i_q, r * (i_d * i_d + i_q * i_q)]

    return solve_ivp(rate, (0.0, DT), [*start, 0.0, 0.0, 0.0], rtol=1e-12, atol=1e-14).y[:, -1]


def winding_step(constants, speed, start, voltage, bridges_on=1.0):
    with jax.enable_x64(True):
        turn = constants.motors.pole_pairs * speed * DT
        step = pl.electrical_step(constants, jnp.full(4, start[0]), jnp.full(4, start[1]), jnp.full(4, voltage[0]),
                                  jnp.full(4, voltage[1]), jnp.full(4, speed), jnp.cos(turn), jnp.sin(turn),
                                  jnp.full(4, bridges_on))
        return pl.WindingStep(*(float(x[0]) for x in step))


@pytest.mark.parametrize("speed", [0.0, 40.0, -120.0])
def test_the_exact_winding_step_matches_the_dq_equations(constants, speed):
    step = winding_step(constants, speed, (0.3, -0.8), (5.0, 9.0))
    motor = jax.tree.map(lambda a: a[0], constants.motors)
    i_d, i_q, charge_q, supplied, copper = dq_ode(motor, speed, [0.3, -0.8], [5.0, 9.0])
    assert (step.current_d, step.current_q) == pytest.approx((i_d, i_q), rel=1e-9, abs=1e-12)
    assert step.mean_q == pytest.approx(charge_q / DT, rel=1e-8)
    assert step.supplied == pytest.approx(supplied, rel=1e-8)
    assert step.copper == pytest.approx(copper, rel=1e-8)


def test_the_winding_step_conserves_energy(constants):
    """v . i = R i^2 + d/dt (L i^2 / 2) + ke w i_q, over the tick, exactly (ke = kt in SI units)."""
    speed = 90.0
    step = winding_step(constants, speed, (0.4, 1.2), (-3.0, 20.0))
    inductance, ke = float(constants.motors.inductance_h[0]), float(constants.motors.ke_v_s_per_rad[0])
    stored = 0.5 * inductance * (step.current_d ** 2 + step.current_q ** 2 - 0.4 ** 2 - 1.2 ** 2)
    assert step.supplied == pytest.approx(step.copper + stored + ke * speed * step.mean_q * DT, rel=1e-10)


def test_open_bridges_drop_the_current_and_return_its_energy(constants):
    step = winding_step(constants, 10.0, (1.0, 2.0), (0.0, 0.0), bridges_on=0.0)
    assert (step.current_d, step.current_q, step.mean_q, step.copper) == (0.0, 0.0, 0.0, 0.0)
    assert step.supplied == pytest.approx(-0.5 * 0.003 * 5.0)


def test_the_bridge_limit_stops_the_current_on_the_limit(constants):
    limit = float(constants.bridge_limit_a[0])
    # 24 V on a winding already at 3 A would end the tick well beyond the limit
    step = winding_step(constants, 0.0, (3.0, 0.0), (24.0, 0.0))
    with jax.enable_x64(True):
        within = float(pl.bridge_scale(jnp.asarray(0.5), jnp.asarray(0.0), jnp.asarray(0.1), jnp.asarray(0.0), limit))
    assert np.hypot(step.current_d, step.current_q) == pytest.approx(limit, rel=1e-9)
    assert within == 1.0


def test_forward_dynamics_invert_the_inverse_model(truth, constants):
    rng = np.random.default_rng(3)
    velocity, accel = rng.normal(0, 0.2, 4), rng.normal(0, 3.0, 4)
    with jax.enable_x64(True):
        torque = required_torques(truth, velocity, accel)
        speed = np.asarray(truth.kinematics.matrix) @ velocity
        state = pl.PlantState(jnp.zeros(4), jnp.asarray(velocity), jnp.zeros(4), jnp.asarray(speed), jnp.zeros(4),
                              jnp.zeros(4))
        _, new_velocity, _, new_speed, _, _ = map(np.asarray, pl.mechanical_step(constants, state, torque, False))
    np.testing.assert_allclose((new_velocity - velocity) / DT, accel, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose((new_speed - speed) / DT, np.asarray(truth.kinematics.matrix) @ accel, rtol=1e-9)


def test_kinetic_energy_counts_axes_and_rotors(truth, constants):
    velocity = np.array([0.2, -0.1, 0.01, 0.05])
    speed = np.asarray(truth.kinematics.matrix) @ velocity
    expected = 0.5 * np.sum(np.asarray(truth.axes.moving_mass_kg) * velocity ** 2) \
        + 0.5 * np.sum(np.asarray(truth.motors.rotor_inertia_kg_m2) * speed ** 2)
    with jax.enable_x64(True):
        assert float(pl.kinetic_energy(constants, jnp.asarray(velocity))) == pytest.approx(expected, rel=1e-12)


def test_the_printer_mechanics_are_stable_at_10_khz(truth):
    assert pl.friction_stiffness_rate(truth) * DT < 1.0


def test_small_angle_cos_sin_is_within_its_bound():
    angles = np.linspace(-1.0, 1.0, 2001)
    cos, sin = small_angle_cos_sin(angles)
    bound = small_angle_error_bound(1.0)
    assert np.max(np.abs(cos - np.cos(angles))) <= bound
    assert np.max(np.abs(sin - np.sin(angles))) <= bound
    assert bound < 3.1e-7


def test_small_angle_sinc_is_accurate_to_1_5_rad():
    angles = np.linspace(-1.5, 1.5, 3001)
    angles = angles[angles != 0.0]
    sinc, cosc = small_angle_sinc(angles)
    assert np.max(np.abs(sinc - np.sin(angles) / angles)) < 3e-8
    assert np.max(np.abs(cosc - (1 - np.cos(angles)) / angles)) < 3e-8
    assert small_angle_sinc(0.0) == (1.0, 0.0)


@pytest.fixture(scope="module")
def encoder():
    with jax.enable_x64(True):
        return enc.encoder_model(14, (1, 2), np.radians([[0.1, 0.03]] * 3), [[0.3, 1.1], [2.0, 4.0], [5.0, 0.2]])


def test_encoder_readings_are_whole_counts_of_the_erroneous_angle(encoder):
    theta = np.array([0.0, 3.7, -1234.5678])
    with jax.enable_x64(True):
        error = enc.calibration_error(encoder, theta)
        count = enc.unwrapped_count(encoder, theta, error)
        error, count, raw = map(np.asarray, (error, count, enc.raw_reading(encoder, count)))
    q = 2 * np.pi / 16384
    assert np.all(np.abs(count * q - (theta + error)) <= q / 2)
    assert np.all((raw >= 0) & (raw < 16384) & (raw == np.round(raw)))
    np.testing.assert_allclose(np.max(np.abs(error)), np.radians(0.13), atol=np.radians(0.04))


def test_the_encoder_error_within_a_tick_is_its_taylor_series(encoder):
    """Third order about the tick start: within A (h d)^4 / 24 of the direct sum."""
    with jax.enable_x64(True):
        theta0 = jnp.asarray([0.5, 10.0, -7.0])
        moved = jnp.asarray([0.3, -0.3, 0.01])
        taylor = enc.error_taylor(encoder, theta0)
        near = np.asarray(enc.calibration_error_near(encoder, taylor, theta0, theta0 + moved))
        direct = np.asarray(enc.calibration_error(encoder, theta0 + moved))
        bound = np.sum(np.asarray(encoder.amplitudes) * (np.asarray(encoder.orders) * np.abs(np.asarray(moved))[:, None])
                       ** 4 / 24, axis=-1)
    assert np.all(np.abs(near - direct) <= bound)
    assert np.max(bound) < 0.01 * 2 * np.pi / 16384


def quintic(t):
    """A quintic and its derivatives: the interpolator must reproduce it exactly."""
    c = [0.3, -1.0, 4.0, 2.5, -7.0, 3.0]
    p = np.polynomial.Polynomial(c)
    return p(t), p.deriv(1)(t), p.deriv(2)(t), p.deriv(3)(t)


def test_the_interpolator_reproduces_a_quintic_between_samples():
    h = 0.1
    times = np.arange(4) * h
    p, v, a, _ = quintic(times)
    segment = np.array([1, 2])
    with jax.enable_x64(True):
        samples = [jnp.asarray(np.tile(x[:, None], (1, 2))) for x in (p, v, a)]
        ref = [np.asarray(x) for x in spline.interpolate(*samples, jnp.asarray(segment), jnp.asarray([0.25, 0.8]), h)]
    expected = quintic((segment + np.array([0.25, 0.8])) * h)
    for got, want in zip(ref, expected):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_the_interpolator_meets_every_sample_at_its_ends():
    with jax.enable_x64(True):
        coefficients = spline.hermite_coefficients(1000.0, 2.0, -3.0, 1000.01, 4.0, 5.0, 0.001)
        start = [float(x) for x in spline.evaluate(1000.0, coefficients, 0.0, 0.001)]
        end = [float(x) for x in spline.evaluate(1000.0, coefficients, 1.0, 0.001)]
    assert start[:3] == pytest.approx([1000.0, 2.0, -3.0])
    assert end[0] == pytest.approx(1000.01, abs=1e-12)
    assert end[1:3] == pytest.approx([4.0, 5.0], rel=1e-6)


@pytest.mark.parametrize("natural_hz", [50.0, 250.0])
def test_the_steady_state_observer_is_stable(natural_hz):
    gain = steady_state_gain(1e-3, natural_hz)
    closed = (np.eye(3) - np.outer(gain, [1.0, 0.0, 0.0])) @ transition(1e-3)
    assert np.max(np.abs(np.linalg.eigvals(closed))) < 1.0


def test_the_observer_follows_constant_acceleration_without_error():
    with jax.enable_x64(True):
        gain = jnp.asarray(steady_state_gain(1e-3, 250.0))[None, :]
        state = ObserverState(jnp.zeros(1), jnp.zeros(1), jnp.zeros(1))
        for k in range(1, 200):
            t = k * 1e-3
            state = observe(state, jnp.asarray([3.0 + 20.0 * t + 0.5 * 400.0 * t * t]), gain, 1e-3)
        state = ObserverState(*(float(x[0]) for x in state))
    t = 199e-3
    assert state.position == pytest.approx(3.0 + 20.0 * t + 200.0 * t * t, abs=1e-9)
    assert state.velocity == pytest.approx(20.0 + 400.0 * t, abs=1e-6)
    assert state.accel == pytest.approx(400.0, abs=1e-3)


def test_default_current_gains_come_from_the_nominal_winding(machine):
    nominal = plant_from_machine(machine)
    settings = fw.default_settings(nominal, 40.0, 1000.0, 1000)
    kp, ki = current_loop_gains(machine.motors, 1000.0)
    assert settings[0].current_gains() == pytest.approx((float(kp[0]), float(ki[0])))
    # a CONFIGURE that sends both gains 0 leaves them to the driver, which derives the same
    sent = replace(configure_for(machine, machine.actuator_names[0]), current_kp=0.0, current_ki=0.0)
    assert sent.current_gains() == pytest.approx(settings[0].current_gains())
    # kp = wc L, ki = wc R (the seed swaps them)
    assert settings[0].current_gains() == pytest.approx((2 * np.pi * 1000 * 0.003, 2 * np.pi * 1000 * 1.5))


def test_actuator_inertia_is_rotor_plus_reflected_mass(machine):
    jac = np.linalg.inv(machine.kinematic_params.matrix)
    reflected = np.diag(jac.T @ np.diag(machine.axes.moving_mass_kg) @ jac)
    inertia = actuator_inertia(machine.kinematic_params.matrix, machine.axes.moving_mass_kg,
                               machine.motors.rotor_inertia_kg_m2)
    np.testing.assert_allclose(inertia, machine.motors.rotor_inertia_kg_m2 + reflected, rtol=1e-12)


@pytest.mark.parametrize("name", ["corexy_printer", "cartesian_mill"])
def test_actuator_inertia_is_what_the_inverse_model_asks_of_a_unit_acceleration(name):
    """The drivers' tuning inertia (numpy, so the bridge needs no JAX) is the inverse model's own:
    column k of the torques it asks for theta_dd = e_k, less what it asks at rest (gravity)."""
    machine = load_machine(name)
    with jax.enable_x64(True):
        plant = jax.tree.map(lambda a: jnp.asarray(np.asarray(a), dtype=jnp.float64), plant_from_machine(machine))
        unit_axis_accel = np.linalg.pinv(np.asarray(machine.kinematic_params.matrix)).T   # row k: theta_dd = e_k
        zero = np.zeros_like(unit_axis_accel)
        torques = np.asarray(required_torques(plant, zero, unit_axis_accel) - required_torques(plant, zero, zero))
    inertia = actuator_inertia(machine.kinematic_params.matrix, machine.axes.moving_mass_kg,
                               machine.motors.rotor_inertia_kg_m2)
    np.testing.assert_allclose(inertia, np.diag(torques), rtol=1e-9)


def test_settings_refuse_unknown_and_invalid_fields(machine):
    settings = fw.default_settings(plant_from_machine(machine), 40.0, 1000.0, 1000)[0]
    with pytest.raises(ValueError, match="unknown"):
        fw.changed(settings, position_gain=1.0)
    with pytest.raises(ValueError, match="current_limit_a"):
        fw.changed(settings, current_limit_a=-1.0)
    assert fw.changed(settings, hold_time_ms=10).hold_time_ms == 10
