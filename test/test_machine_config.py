import numpy as np
import pytest

from machine_models import kinematics
from machine_fixtures import hand_limits_parameters
from machine_models.config import (ConfigError, load_machine, machine_from_parameters, machine_path,
                                   read_parameters_file)


@pytest.fixture(scope="module")
def printer():
    return load_machine("corexy_printer")


def test_shipped_machines_load():
    for name in ("corexy_printer", "cartesian_mill"):
        machine = load_machine(name)
        assert machine.n_actuators == len(machine.rads_per_m)
        assert machine.motors.kt_nm_per_a.shape == (machine.n_actuators,)


def test_corexy_matrix_matches_seed(printer):
    r = printer.rads_per_m
    theta = np.asarray(kinematics.inverse_kinematics(printer.kinematic_params, [0.01, 0.02, 0.003, 0.0]))
    assert theta[0] == pytest.approx((0.01 - 0.02) * r[0])
    assert theta[1] == pytest.approx((0.01 + 0.02) * r[1])
    assert theta[2] == pytest.approx(0.003 * r[2])


def test_forward_inverts_inverse(printer):
    x = np.array([[0.1, 0.05, 0.01, 0.002], [0.0, 0.2, 0.1, -0.001]])
    theta = kinematics.inverse_kinematics(printer.kinematic_params, x)
    assert np.allclose(kinematics.forward_kinematics(printer.kinematic_params, theta), x)


def test_torque_is_jacobian_transpose_of_force():
    """A cartesian axis on a 32 mm/rev belt: Q = F * 0.032 / 2 pi (not F * 2 pi / 0.032)."""
    machine = load_machine("cartesian_mill")
    params = kinematics.KinematicParams(matrix=np.diag([2 * np.pi / 0.032] * 3))
    torque = np.asarray(kinematics.actuator_torques(params, [10.0, 0.0, 0.0]))
    assert torque[0] == pytest.approx(10.0 * 0.032 / (2 * np.pi))
    assert machine.kinematics == "cartesian"


def test_power_balance_on_corexy(printer):
    force = np.array([3.0, -2.0, 5.0, 1.0])
    velocity = np.array([0.1, 0.3, -0.01, 0.02])
    torque = np.asarray(kinematics.actuator_torques(printer.kinematic_params, force))
    omega = np.asarray(kinematics.inverse_kinematics(printer.kinematic_params, velocity))
    assert torque @ omega == pytest.approx(force @ velocity)


@pytest.mark.parametrize("key, value, reason", [
    ("machine.limits.max_accel_m_s2", [3.0, -1.0, 0.3, 10.0], r"max_accel_m_s2\[1\]: must be > 0"),
    ("machine.kinematics", "delta", "must be one of corexy, cartesian, linear"),
    ("machine.motors.kt_nm_per_a", [0.17, 0.17], "must hold 4 values"),
    ("machine.rads_per_m", [0.0, 1.0, 1.0, 1.0], "must be non-zero"),
    ("machine.limits.rapid_velocity_m_s", float("nan"), "must be finite"),
    ("machine.axis_names", ["x", "x", "z", "e"], "unique"),
    ("machine.limits.source", "guess", "must be one of config, models"),
])
def test_bad_values_are_refused_with_the_key_and_reason(key, value, reason):
    parameters = hand_limits_parameters("corexy_printer")
    parameters[key] = value
    with pytest.raises(ConfigError, match=reason):
        machine_from_parameters(parameters)


def test_missing_value_is_named(printer):
    parameters = dict(printer.parameters)
    del parameters["machine.limits.junction_deviation_m"]
    with pytest.raises(ConfigError, match="junction_deviation_m: missing"):
        machine_from_parameters(parameters)


def test_unknown_machine_lists_known_ones():
    with pytest.raises(ConfigError, match="corexy_printer"):
        load_machine("no_such_machine")


def test_machine_from_the_yaml_text_a_recording_holds():
    from machine_models.config import machine_from_yaml
    original = load_machine("cartesian_mill")
    with open(original.source, encoding="utf-8") as stream:
        copy = machine_from_yaml(stream.read(), source="bag")
    assert copy.name == original.name and copy.source == "bag"
    assert np.array_equal(copy.kinematic_params.matrix, original.kinematic_params.matrix)
    with pytest.raises(ConfigError, match="not YAML"):
        machine_from_yaml("machine: [unclosed", source="bag")


def test_shipped_limits_come_from_the_models():
    from machine_models.envelope import trapezoid_limits_from_models
    machine = load_machine("cartesian_mill")
    assert machine.limits.source == "models"
    velocity, accel = trapezoid_limits_from_models(machine, margin=machine.limits.model_margin)
    assert np.allclose(machine.limits.max_velocity_m_s, velocity)
    assert np.allclose(machine.limits.max_accel_m_s2, accel)


def test_model_margin_must_be_a_fraction():
    parameters = read_parameters_file(machine_path("cartesian_mill"))
    parameters["machine.limits.model_margin"] = 1.5
    with pytest.raises(ConfigError, match="model_margin: must be <= 1"):
        machine_from_parameters(parameters)
