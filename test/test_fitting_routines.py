"""Characterisation routines (model_fitting): what they command, and what they refuse."""
from __future__ import annotations

import numpy as np
import pytest

from machine_models import kinematics
from machine_models.config import load_machine
from model_fitting.characterisation import RoutineError, one_motor, rl_request
from model_fitting.chirp_program import chirp_test, sweep_phase
from model_fitting.flywheel_bench import flywheel_bench
from model_fitting.motor_program import motor_test, speed_rollout, stable_time_step, with_inertia

PRINTER = load_machine("corexy_printer")
MILL = load_machine("cartesian_mill")
FLYWHEEL = 5e-5


@pytest.fixture(scope="module")
def program():
    return motor_test(PRINTER, "a", FLYWHEEL)


def test_motor_program_runs_each_level_both_ways_from_rest_up_to_the_current_limit(program):
    commands = [step.iq_a for step in program.steps]
    assert commands[1::2] == [0.0] * (len(commands) // 2), "every step is followed by a coast at 0 A"
    driven = commands[0::2]
    assert driven[0::2] == [-level for level in driven[1::2]], "each level forward, then backward"
    assert max(driven) == pytest.approx(PRINTER.motors.current_limit_a[0])
    assert len(set(driven)) >= 6
    assert program.steps[-1].iq_a == 0.0 and program.predicted_terminal_rad_s[-1] == pytest.approx(0.0, abs=0.5)
    assert program.total_inertia_kg_m2 == pytest.approx(FLYWHEEL + PRINTER.motors.rotor_inertia_kg_m2[0])


def test_each_step_lasts_until_the_nominal_rotor_has_settled_at_its_terminal_velocity(program):
    bench = with_inertia(one_motor(PRINTER.motors, 0), program.total_inertia_kg_m2)
    dt = stable_time_step(bench)
    speed = 0.0
    for step, terminal in zip(program.steps, program.predicted_terminal_rad_s):
        trace = np.asarray(speed_rollout(bench, step.iq_a, speed, dt, int(round(step.duration_s / dt))))
        assert trace[-1] == pytest.approx(terminal, rel=0.02, abs=0.5)
        speed = trace[-1]


def test_motor_program_refuses_with_every_reason_at_once():
    with pytest.raises(RoutineError) as refused:
        motor_test(PRINTER, "a", -1.0, levels_a=[3.0, 0.001], margin=0.5)
    text = " ".join(refused.value.reasons)
    assert len(refused.value.reasons) == 4
    for expected in ("flywheel_inertia_kg_m2", "exceeds the current limit", "Coulomb", "margin"):
        assert expected in text


def test_motor_program_refuses_speeds_beyond_the_flywheel_rating_and_unknown_motors():
    with pytest.raises(RoutineError, match="above max_speed_rad_s"):
        motor_test(PRINTER, "a", FLYWHEEL, levels_a=[2.5], max_speed_rad_s=50.0)
    with pytest.raises(RoutineError, match="no motor 'q'"):
        motor_test(PRINTER, "q", FLYWHEEL)


@pytest.mark.parametrize("machine, axis, sweep, amplitude", [(PRINTER, "x", "linear", 0.005), (PRINTER, "z", "log", 0.002),
                                                             (MILL, "y", "linear", 0.005)])
def test_chirp_starts_and_ends_at_rest_inside_the_workspace(machine, axis, sweep, amplitude):
    chirp = chirp_test(machine, axis, amplitude, 1.0, 3.0, 3.0, sweep=sweep)
    for states in (chirp.axis_velocities, chirp.axis_accelerations, chirp.actuator_velocities,
                   chirp.actuator_accelerations):
        assert np.abs(states[[0, -1]]).max() < 1e-9
    assert np.allclose(chirp.axis_positions[0], machine.start_position_m)
    assert np.allclose(chirp.axis_positions[-1], chirp.centre_m)
    xyz = chirp.axis_positions[:, :3]
    assert np.all(xyz >= machine.workspace_min_m - 1e-9) and np.all(xyz <= machine.workspace_max_m + 1e-9)
    moving = chirp.axis_positions[:, machine.axis_names.index(axis)]
    assert np.ptp(moving[chirp.times_s >= chirp.chirp_start_s]) == pytest.approx(2 * amplitude, rel=0.05)


def test_chirp_velocities_and_accelerations_are_the_derivatives_of_its_positions():
    chirp = chirp_test(PRINTER, "x", 0.01, 1.0, 8.0, 4.0)
    dt = chirp.sample_interval_s
    velocity = np.gradient(chirp.axis_positions[:, 0], dt)
    acceleration = np.gradient(chirp.axis_velocities[:, 0], dt)
    assert np.abs(velocity - chirp.axis_velocities[:, 0]).max() < 2e-3 * np.abs(chirp.axis_velocities).max()
    assert np.abs(acceleration - chirp.axis_accelerations[:, 0]).max() < 5e-3 * np.abs(chirp.axis_accelerations).max()


@pytest.mark.parametrize("sweep", ["linear", "log"])
def test_chirp_frequency_runs_from_start_to_end(sweep):
    _, rate, _ = sweep_phase(np.array([0.0, 5.0]), 0.5, 6.0, 5.0, sweep)
    assert rate / (2 * np.pi) == pytest.approx([0.5, 6.0])


def test_chirp_actuator_setpoints_are_the_axis_path_through_the_kinematics():
    chirp = chirp_test(PRINTER, "y", 0.01, 1.0, 5.0, 3.0)
    expected = np.asarray(kinematics.inverse_kinematics(PRINTER.kinematic_params, chirp.axis_positions))
    assert np.allclose(chirp.actuator_positions, expected)
    assert np.abs(chirp.actuator_velocities[:, 0]).max() > 0 and np.abs(chirp.actuator_velocities[:, 2:]).max() == 0


def test_chirp_refuses_a_path_out_of_the_workspace_and_beyond_the_motors():
    with pytest.raises(RoutineError) as refused:
        chirp_test(PRINTER, "x", 0.2, 1.0, 30.0, 6.0)
    text = " ".join(refused.value.reasons)
    assert "outside the workspace" in text and "motor a would need" in text and "motor b would need" in text
    with pytest.raises(RoutineError, match="motor z would reach .* above its limit 60 rad/s"):
        chirp_test(PRINTER, "z", 0.005, 1.0, 4.0, 3.0)


def test_chirp_refuses_bad_parameters_with_every_reason_at_once():
    with pytest.raises(RoutineError) as refused:
        chirp_test(PRINTER, "q", -1.0, 2.0, 1.0, 6.0, sweep="cubic")
    assert len(refused.value.reasons) == 3
    with pytest.raises(RoutineError, match="samples per cycle"):
        chirp_test(PRINTER, "x", 0.001, 1.0, 200.0, 3.0)
    with pytest.raises(RoutineError, match="must exceed start_hz"):
        chirp_test(PRINTER, "x", 0.001, 4.0, 2.0, 3.0)
    with pytest.raises(RoutineError, match="less than one cycle"):
        chirp_test(PRINTER, "x", 0.001, 0.2, 2.0, 3.0)


def test_rl_request_defaults_fit_the_motor_and_refusals_name_the_limit():
    request = rl_request(PRINTER, "z")
    assert 0 < request.target_current_a <= PRINTER.motors.current_limit_a[2]
    assert request.target_current_a * PRINTER.motors.resistance_ohm[2] <= request.max_voltage_v
    assert request.max_voltage_v <= PRINTER.motors.supply_voltage_v[2]
    with pytest.raises(RoutineError) as refused:
        rl_request(PRINTER, "z", target_current_a=3.0, max_voltage_v=30.0)
    assert len(refused.value.reasons) == 2
    with pytest.raises(RoutineError, match="cannot drive"):
        rl_request(PRINTER, "z", target_current_a=2.0, max_voltage_v=1.0)


def test_flywheel_bench_puts_the_machine_s_motor_on_a_flywheel_of_the_given_inertia():
    bench = flywheel_bench(PRINTER, "b", FLYWHEEL)
    assert bench.actuator_names[0] == "b"
    assert bench.axes.moving_mass_kg[0] == FLYWHEEL and not np.any(bench.true_axes.coulomb_friction_n)
    assert bench.true_motors.kt_nm_per_a[0] == PRINTER.true_motors.kt_nm_per_a[1]
    assert bench.motors.kt_nm_per_a[0] == PRINTER.motors.kt_nm_per_a[1]
    with pytest.raises(ValueError, match="flywheel inertia"):
        flywheel_bench(PRINTER, "b", 0.0)
