"""MachineConfig models <-> ModelParams messages: the model exchange topic's payload."""
from __future__ import annotations

import math

from motion_control_msgs.msg import AxisParams, ModelParams, MotorParams

MOTOR_FIELDS = ("resistance_ohm", "inductance_h", "ke_v_s_per_rad", "kt_nm_per_a", "kd_nm_s_per_rad",
                "coulomb_friction_nm", "rotor_inertia_kg_m2", "supply_voltage_v", "current_limit_a")
AXIS_FIELDS = ("moving_mass_kg", "coulomb_friction_n", "viscous_friction_n_s_per_m", "gravity_m_s2")


def nominal_model_message(machine, version: int = 1) -> ModelParams:
    """The nominal model of a machine config, as the planners believe it."""
    message = ModelParams(version=version, machine_name=machine.name, kinematics=machine.kinematics,
                          origin=f"nominal: {machine.source}", fit_error_a=math.nan)
    message.axis_names = list(machine.axis_names)
    message.actuator_names = list(machine.actuator_names)
    message.kinematics_matrix = machine.kinematic_params.matrix.ravel().tolist()
    message.motors = [_motor(machine.motors, i, name) for i, name in enumerate(machine.actuator_names)]
    message.axes = [_axis(machine.axes, i, name) for i, name in enumerate(machine.axis_names)]
    return message


def _motor(motors, index: int, name: str) -> MotorParams:
    values = {field: float(getattr(motors, field)[index]) for field in MOTOR_FIELDS}
    return MotorParams(name=name, pole_pairs=int(motors.pole_pairs[index]), **values)


def _axis(axes, index: int, name: str) -> AxisParams:
    return AxisParams(name=name, **{field: float(getattr(axes, field)[index]) for field in AXIS_FIELDS})
