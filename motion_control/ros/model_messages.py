"""MachineConfig models <-> ModelParams messages: the model exchange topic's payload."""
from __future__ import annotations

import math

from motion_control_msgs.msg import AxisParams, ModelParams, MotorParams

MOTOR_FIELDS = ("resistance_ohm", "inductance_h", "ke_v_s_per_rad", "kt_nm_per_a", "kd_nm_s_per_rad",
                "coulomb_friction_nm", "rotor_inertia_kg_m2", "supply_voltage_v", "current_limit_a")
AXIS_FIELDS = ("moving_mass_kg", "coulomb_friction_n", "viscous_friction_n_s_per_m", "gravity_m_s2")
MOTOR_STD_FIELDS = ("kt_nm_per_a", "kd_nm_s_per_rad", "coulomb_friction_nm")   # each has a <name>_std field
AXIS_STD_FIELDS = ("coulomb_friction_n", "viscous_friction_n_s_per_m")


def nominal_model_message(machine, version: int = 1) -> ModelParams:
    """The nominal model of a machine config, as the planners believe it."""
    return _model_message(machine, machine.motors, machine.axes, version, f"nominal: {machine.source}")


def fitted_model_message(machine, fit, version: int, origin: str) -> ModelParams:
    """A refit's model (model_fitting.job_fit.JobFit): the prior with the fitted values, their
    standard deviations (NaN for what was held), the held-out current errors before and after,
    what was fitted and what was degenerate."""
    message = _model_message(machine, fit.plant.motors, fit.plant.axes, version, f"fitted: {origin}")
    for group, names, fields in (("motors", machine.actuator_names, MOTOR_STD_FIELDS),
                                 ("axes", machine.axis_names, AXIS_STD_FIELDS)):
        for entry, name in zip(getattr(message, group), names):
            for field in fields:
                value = fit.fitted.get(f"{group}.{name}.{field}")
                setattr(entry, f"{field}_std", value[1] if value else math.nan)
    message.fit_error_a, message.fit_error_mae_a = fit.after.rms_a, fit.after.mae_a
    message.prior_error_a, message.prior_error_mae_a = fit.before.rms_a, fit.before.mae_a
    message.samples_used = fit.samples_fitted
    message.fitted_parameters = list(fit.fitted)
    message.degenerate = list(fit.degenerate)
    return message


def _model_message(machine, motors, axes, version: int, origin: str) -> ModelParams:
    message = ModelParams(version=version, machine_name=machine.name, kinematics=machine.kinematics, origin=origin,
                          fit_error_a=math.nan, fit_error_mae_a=math.nan, prior_error_a=math.nan,
                          prior_error_mae_a=math.nan)
    message.axis_names = list(machine.axis_names)
    message.actuator_names = list(machine.actuator_names)
    message.kinematics_matrix = machine.kinematic_params.matrix.ravel().tolist()
    message.motors = [_motor(motors, i, name) for i, name in enumerate(machine.actuator_names)]
    message.axes = [_axis(axes, i, name) for i, name in enumerate(machine.axis_names)]
    return message


def _motor(motors, index: int, name: str) -> MotorParams:
    values = {field: float(getattr(motors, field)[index]) for field in MOTOR_FIELDS}
    stds = {f"{field}_std": math.nan for field in MOTOR_STD_FIELDS}
    return MotorParams(name=name, pole_pairs=int(motors.pole_pairs[index]), **values, **stds)


def _axis(axes, index: int, name: str) -> AxisParams:
    stds = {f"{field}_std": math.nan for field in AXIS_STD_FIELDS}
    return AxisParams(name=name, **{field: float(getattr(axes, field)[index]) for field in AXIS_FIELDS}, **stds)
