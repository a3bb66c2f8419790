"""Machine models <-> ModelParams messages: the model exchange topic's payload.

The one place where a ModelParams becomes a machine_models.inverse_model.Plant and back, and
where a received model is checked before a planner may adopt it.
"""
from __future__ import annotations

import math

import numpy as np
from motion_control_msgs.msg import AxisParams, ModelParams, MotorParams

from machine_models import params
from machine_models.inverse_model import Plant

MOTOR_FIELDS = ("resistance_ohm", "inductance_h", "ke_v_s_per_rad", "kt_nm_per_a", "kd_nm_s_per_rad",
                "coulomb_friction_nm", "rotor_inertia_kg_m2", "supply_voltage_v", "current_limit_a")
AXIS_FIELDS = ("moving_mass_kg", "coulomb_friction_n", "viscous_friction_n_s_per_m", "gravity_m_s2")
MOTOR_STD_FIELDS = ("kt_nm_per_a", "kd_nm_s_per_rad", "coulomb_friction_nm")   # each has a <name>_std field
AXIS_STD_FIELDS = ("coulomb_friction_n", "viscous_friction_n_s_per_m")

# Sign rules, as machine_models.config applies them to a machine file: "> 0" or ">= 0".
POSITIVE = {"resistance_ohm", "inductance_h", "ke_v_s_per_rad", "kt_nm_per_a", "rotor_inertia_kg_m2",
            "supply_voltage_v", "current_limit_a"}
NON_NEGATIVE = {"kd_nm_s_per_rad", "coulomb_friction_nm", "moving_mass_kg", "coulomb_friction_n",
                "viscous_friction_n_s_per_m"}
# A refit moves parameters by percents (the simulated machine: kt 8% low, friction 30% high);
# a value ten times off the machine's datasheet model is a broken fit or a unit error.
PLAUSIBLE_FACTOR = 10.0
# Gravity is not fitted; more than twice the earth's along an axis is not a machine on earth.
MAX_GRAVITY_M_S2 = 2 * 9.81


def nominal_model_message(machine, version: int = 1) -> ModelParams:
    """The nominal model of a machine config, as the planners believe it."""
    plant = Plant(machine.motors, machine.axes, machine.kinematic_params)
    return model_message(plant, machine, version, origin=f"nominal: {machine.source}")


def fitted_model_message(machine, fit, version: int, origin: str) -> ModelParams:
    """A refit's model (model_fitting.job_fit.JobFit): the prior with the fitted values, their
    standard deviations (NaN for what was held), the held-out current errors before and after,
    the plan error per motor (JobFit.plan_error), what was fitted and what was degenerate."""
    message = model_message(fit.plant, machine, version, f"fitted: {origin}")
    for group, names, fields in (("motors", machine.actuator_names, MOTOR_STD_FIELDS),
                                 ("axes", machine.axis_names, AXIS_STD_FIELDS)):
        for entry, name in zip(getattr(message, group), names):
            for field in fields:
                value = fit.fitted.get(f"{group}.{name}.{field}")
                setattr(entry, f"{field}_std", value[1] if value else math.nan)
    message.fit_error_a, message.fit_error_mae_a = fit.after.rms_a, fit.after.mae_a
    message.prior_error_a, message.prior_error_mae_a = fit.before.rms_a, fit.before.mae_a
    if fit.plan_error:
        message.plan_error_a = [fit.plan_error[name].rms_a if name in fit.plan_error else math.nan
                                for name in machine.actuator_names]
    message.samples_used = fit.samples_fitted
    message.fitted_parameters = list(fit.fitted)
    message.degenerate = list(fit.degenerate)
    return message


def model_message(plant: Plant, machine, version: int, origin: str, fit_error_a: float = math.nan) -> ModelParams:
    """A Plant of machine (its names and kinematics) as a ModelParams message."""
    message = ModelParams(version=version, machine_name=machine.name, kinematics=machine.kinematics,
                          origin=origin, fit_error_a=float(fit_error_a), fit_error_mae_a=math.nan,
                          prior_error_a=math.nan, prior_error_mae_a=math.nan)
    message.axis_names = list(machine.axis_names)
    message.actuator_names = list(machine.actuator_names)
    message.kinematics_matrix = np.asarray(plant.kinematics.matrix, float).ravel().tolist()
    message.motors = [_motor(plant.motors, i, name) for i, name in enumerate(machine.actuator_names)]
    message.axes = [_axis(plant.axes, i, name) for i, name in enumerate(machine.axis_names)]
    return message


def plant_from_message(message: ModelParams) -> Plant:
    """The Plant a ModelParams describes (numpy float arrays; check it with model_problem first)."""
    n_actuators, n_axes = len(message.actuator_names), len(message.axis_names)
    motors = {field: np.array([getattr(m, field) for m in message.motors], float) for field in MOTOR_FIELDS}
    motors["pole_pairs"] = np.array([m.pole_pairs for m in message.motors], float)
    axes = {field: np.array([getattr(a, field) for a in message.axes], float) for field in AXIS_FIELDS}
    matrix = np.array(message.kinematics_matrix, float).reshape(n_actuators, n_axes)
    return Plant(params.MotorParams(**motors), params.AxisParams(**axes), params.KinematicParams(matrix))


def model_problem(message: ModelParams, machine, version_in_use: int) -> str | None:
    """Why a received model may not replace the one in use (None: it may).

    It must be newer, for the same machine (name, kinematics, axis and actuator names, kinematics
    matrix), complete, and physically plausible: every value finite, the machine file's sign
    rules, pole pairs as configured, no value PLAUSIBLE_FACTOR or more off the configured one."""
    if message.version <= version_in_use:
        return f"version {message.version} is not newer than the version in use, {version_in_use}"
    identity = [("machine_name", message.machine_name, machine.name),
                ("kinematics", message.kinematics, machine.kinematics),
                ("axis_names", list(message.axis_names), list(machine.axis_names)),
                ("actuator_names", list(message.actuator_names), list(machine.actuator_names)),
                ("motors[].name", [m.name for m in message.motors], list(machine.actuator_names)),
                ("axes[].name", [a.name for a in message.axes], list(machine.axis_names))]
    for field, got, expected in identity:
        if got != expected:
            return f"{field}: this planner drives {expected!r}, the model is for {got!r}"
    matrix = np.asarray(machine.kinematic_params.matrix, float)
    if len(message.kinematics_matrix) != matrix.size or not np.allclose(
            np.reshape(message.kinematics_matrix, matrix.shape), matrix, rtol=1e-6, atol=0.0):
        # 1e-6: the same machine after a float32 round trip (a fitter's JAX arrays), not a new one
        return "kinematics_matrix: differs from the machine's"
    for index, motor in enumerate(message.motors):
        if motor.pole_pairs != int(machine.motors.pole_pairs[index]):
            return (f"motors[{motor.name}].pole_pairs: must stay {int(machine.motors.pole_pairs[index])}, "
                    f"got {motor.pole_pairs}")
        for field in MOTOR_FIELDS:
            problem = _value_problem(field, getattr(motor, field), float(getattr(machine.motors, field)[index]))
            if problem:
                return f"motors[{motor.name}].{field}: {problem}"
    for index, axis in enumerate(message.axes):
        for field in AXIS_FIELDS:
            problem = _value_problem(field, getattr(axis, field), float(getattr(machine.axes, field)[index]))
            if problem:
                return f"axes[{axis.name}].{field}: {problem}"
    return None


def _value_problem(field: str, value: float, configured: float) -> str | None:
    if not math.isfinite(value):
        return f"must be finite, got {value!r}"
    if field in POSITIVE and not value > 0.0:
        return f"must be > 0, got {value!r}"
    if field in NON_NEGATIVE and value < 0.0:
        return f"must be >= 0, got {value!r}"
    if field == "gravity_m_s2":
        return None if abs(value) <= MAX_GRAVITY_M_S2 else f"must be within +-{MAX_GRAVITY_M_S2:g}, got {value!r}"
    if configured > 0.0 and not configured / PLAUSIBLE_FACTOR < value < configured * PLAUSIBLE_FACTOR:
        return (f"{value!r} is not plausible: the machine's configured value is {configured!r}, "
                f"a model may differ from it by less than a factor {PLAUSIBLE_FACTOR:g}")
    return None


def _motor(motors, index: int, name: str) -> MotorParams:
    values = {field: float(getattr(motors, field)[index]) for field in MOTOR_FIELDS}
    stds = {f"{field}_std": math.nan for field in MOTOR_STD_FIELDS}
    return MotorParams(name=name, pole_pairs=int(motors.pole_pairs[index]), **values, **stds)


def _axis(axes, index: int, name: str) -> AxisParams:
    stds = {f"{field}_std": math.nan for field in AXIS_STD_FIELDS}
    return AxisParams(name=name, **{field: float(getattr(axes, field)[index]) for field in AXIS_FIELDS}, **stds)
