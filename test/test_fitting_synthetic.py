"""The fits on synthetic records made with machine_models itself: each recovers the parameters
it was generated with, and the telemetry helpers keep samples in order and in step."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from machine_models.config import load_machine
from machine_models.inverse_model import plant_from_machine, required_currents
from machine_models.motor import rotor_acceleration
from model_fitting.characterisation import one_motor
from model_fitting.kinematic_fit import fit_axis_friction
from model_fitting.motor_fit import fit_ke, fit_kt_kd, position_acceleration, speed_weights
from model_fitting.rl_fit import fit_rl, one_step_prediction
from model_fitting.telemetry import aligned_current, segments, series_from_batches, stream_due_time

PRINTER = load_machine("corexy_printer")
NOMINAL = one_motor(PRINTER.motors, 0)
TRUE = one_motor(PRINTER.true_motors, 0)
DT = 1e-3
RNG = np.random.default_rng(7)


def flywheel_record(inertia=5.5e-5):
    """Speed, acceleration, position and current of the true motor under current steps, by
    Euler steps of machine_models.motor.rotor_acceleration (no back-EMF limit: current given)."""
    motor = TRUE._replace(rotor_inertia_kg_m2=inertia)
    levels = [0.06, 0.0, -0.06, 0.0, 0.5, 0.0, -0.5, 0.0]
    current = np.concatenate([np.full(1500, level) for level in levels])
    speed, position = np.zeros(len(current)), np.zeros(len(current))
    accel = np.zeros(len(current))
    for k in range(len(current) - 1):
        accel[k] = float(rotor_acceleration(motor, current[k], speed[k]))
        speed[k + 1] = speed[k] + DT * accel[k]
        position[k + 1] = position[k] + DT * speed[k + 1]
    accel[-1] = float(rotor_acceleration(motor, current[-1], speed[-1]))
    return current, speed, accel, position


@pytest.fixture(scope="module")
def flywheel():
    return flywheel_record()


def test_speed_weights_give_each_speed_bin_the_same_total_weight():
    speed = np.concatenate([np.full(900, 100.0), np.linspace(0.0, 99.0, 100)])
    weights = speed_weights(speed, bins=10)
    assert weights.mean() == pytest.approx(1.0)
    totals = np.bincount(np.clip(np.digitize(speed, np.linspace(0, 100, 11)[1:-1]), 0, 9), weights=weights)
    assert np.allclose(totals, totals[0])


def test_kt_kd_and_coulomb_are_recovered_from_the_accelerations_they_produced(flywheel):
    current, speed, accel, _ = flywheel
    noisy = current + RNG.normal(0.0, 0.002, len(current))
    fit = fit_kt_kd(NOMINAL, 5.5e-5, noisy, speed, accel)
    assert fit.kt_nm_per_a == pytest.approx(TRUE.kt_nm_per_a, rel=0.01)
    assert fit.kd_nm_s_per_rad == pytest.approx(TRUE.kd_nm_s_per_rad, rel=0.05)
    assert fit.coulomb_friction_nm == pytest.approx(TRUE.coulomb_friction_nm, rel=0.05)
    assert fit.rms_current_residual_a == pytest.approx(0.002, rel=0.3)


def test_kt_kd_from_positions_filter_the_model_alike_and_recover_the_motor(flywheel):
    current, speed, _, position = flywheel
    accel, kernel = position_acceleration(position, np.arange(len(position)) * 1000)
    fit = fit_kt_kd(NOMINAL, 5.5e-5, current, speed, accel, kernel=kernel)
    assert fit.kt_nm_per_a == pytest.approx(TRUE.kt_nm_per_a, rel=0.01)
    assert fit.kd_nm_s_per_rad == pytest.approx(TRUE.kd_nm_s_per_rad, rel=0.05)


def test_position_acceleration_is_exact_for_a_parabola_and_blank_across_a_gap():
    stamps = np.arange(100, dtype=np.uint64) * 1000
    stamps[60:] += 5000                                   # five samples lost
    t = stamps * 1e-6
    accel, kernel = position_acceleration(3.0 * t * t, stamps, window=5)
    assert kernel.sum() == pytest.approx(1.0) and len(kernel) == 9
    assert np.allclose(accel[5:55], 6.0)
    assert np.all(np.isnan(accel[55:65])) and np.all(np.isnan(accel[:5]))
    assert np.allclose(accel[65:95], 6.0)


def test_ke_is_recovered_from_the_q_voltage_equation():
    t = np.arange(3000) * DT
    speed = 120.0 * np.sin(2 * np.pi * 0.5 * t)
    current = 0.8 * np.cos(2 * np.pi * 0.5 * t)
    rate = np.gradient(current, t)
    voltage = TRUE.resistance_ohm * current + TRUE.inductance_h * rate + TRUE.ke_v_s_per_rad * speed
    fit = fit_ke(NOMINAL, TRUE.resistance_ohm, TRUE.inductance_h, t, np.zeros_like(t),
                 voltage + RNG.normal(0.0, 0.05, len(t)), current, speed)
    assert fit.ke_v_s_per_rad == pytest.approx(TRUE.ke_v_s_per_rad, rel=0.005)
    slow = fit_ke(NOMINAL, TRUE.resistance_ohm, TRUE.inductance_h, t, np.zeros_like(t), voltage, current, speed,
                  max_speed_rad_s=40.0)
    assert slow.samples < fit.samples and slow.ke_v_s_per_rad == pytest.approx(TRUE.ke_v_s_per_rad, rel=0.005)


@pytest.mark.parametrize("lag", [0, 1])
def test_rl_fit_recovers_the_winding_and_the_voltage_pairing(lag):
    resistance, inductance = 1.575, 0.0031
    voltage = np.concatenate([np.zeros(5), np.linspace(0.1, 1.6, 60), np.full(50, 1.6), np.tile([2.0, -2.0], 20)])
    current = np.zeros(len(voltage))
    for k in range(1, len(voltage)):
        current[k] = one_step_prediction(resistance, inductance, DT, current[k - 1], voltage[k - lag])
    current += RNG.normal(0.0, 0.002, len(current))
    fit = fit_rl(np.arange(len(voltage)) * DT, voltage, current, np.zeros_like(voltage), np.zeros_like(voltage),
                 1.5, 0.003)
    assert fit.voltage_lag_samples == lag and fit.channel == "d"
    assert fit.resistance_ohm == pytest.approx(resistance, rel=0.01)
    assert fit.inductance_h == pytest.approx(inductance, rel=0.02)


def test_axis_friction_is_recovered_from_currents_the_inverse_model_requires():
    truth = plant_from_machine(PRINTER, truth=True)
    start = plant_from_machine(PRINTER)._replace(motors=truth.motors)
    t = np.arange(4000) * DT
    phase = 2 * np.pi * (1.0 * t + 0.5 * t * t)
    velocity = np.zeros((len(t), 4))
    acceleration = np.zeros((len(t), 4))
    velocity[:, 0] = 0.01 * 2 * np.pi * (1.0 + t) * np.cos(phase)
    acceleration[:, 0] = np.gradient(velocity[:, 0], t)
    currents = np.asarray(required_currents(truth, velocity, acceleration)) + RNG.normal(0.0, 0.01, (len(t), 4))
    matrix = PRINTER.kinematic_params.matrix
    fit = fit_axis_friction(start, list(PRINTER.axis_names), ["x"], list(PRINTER.actuator_names),
                            velocity @ matrix.T, acceleration @ matrix.T, currents)
    assert fit.motors == ("a", "b")
    assert fit.coulomb_friction_n[0] == pytest.approx(float(truth.axes.coulomb_friction_n[0]), rel=0.03)
    assert fit.viscous_friction_n_s_per_m[0] == pytest.approx(float(truth.axes.viscous_friction_n_s_per_m[0]), rel=0.05)
    assert fit.rms_current_residual_a < fit.rms_current_residual_start_a


def batch(stamp_s, first_us, count):
    times = first_us + 1000 * np.arange(count)
    values = {field: np.zeros(count) for field in ("encoder_raw", "maxl_position", "maxl_velocity", "maxl_accel",
                                                  "maxl_jerk", "obsv_position", "obsv_velocity", "obsv_accel",
                                                  "vcc_rails", "vcc_d", "vcc_q", "cur_cmd", "cur_d", "cur_q")}
    values["cur_q"] = times * 1e-6
    return (round(stamp_s * 1e9), SimpleNamespace(timestamp_us=times.astype(np.uint64), **values))


def test_series_from_batches_sorts_drops_repeats_and_takes_the_least_latency_as_clock_offset():
    batches = [batch(100.0115, 10_000, 10), batch(100.0012, 0, 10), batch(100.0305, 10_000, 20)]
    series = series_from_batches("a", batches)
    assert np.all(np.diff(series.timestamp_us.astype(np.int64)) == 1000) and len(series) == 30
    # host stamp - last sample's driver time: 99.9925, 99.9922, 100.0015 s: the least is the offset
    assert series.host_time_s[0] - series.time_s[0] == pytest.approx(99.9922, abs=1e-9)


def test_aligned_current_averages_neighbours_within_runs_without_gaps():
    stamps = np.array([0, 1000, 2000, 5000, 6000], dtype=np.uint64)
    assert [len(range(*s.indices(5))) for s in segments(stamps)] == [3, 2]
    aligned = aligned_current(np.array([0.0, 1.0, 2.0, 10.0, 12.0]), stamps)
    assert np.allclose(aligned, [0.5, 1.5, 2.0, 11.0, 12.0])


def test_stream_due_time_finds_when_the_driver_started_the_stream():
    commanded = np.sin(np.linspace(0.0, 6.0, 400)) ** 3
    due = 2.0 + 0.0033
    times = 1.5 + np.arange(1200) * DT
    maxl = np.interp(times, due + np.arange(len(commanded)) * DT, commanded)
    series = SimpleNamespace(time_s=times, maxl_position=maxl)
    assert stream_due_time(series, DT, commanded, guess_s=2.02) == pytest.approx(due, abs=5e-5)
