"""Path speed and acceleration limits of straight moves, from axis and actuator limits.

On a move with unit direction u (per metre of path; the e entry rides along as de/length) the
axis rates are v*u and the actuator rates v*(M @ u), so every per-axis or per-actuator maximum
scales the path limit by 1/|component| (GRBL's limit_value_by_axis_maximum). On CoreXY a motor
limit is therefore direction dependent in cartesian terms: a diagonal loads one motor only.
"""
from __future__ import annotations

import dataclasses
import functools
import threading
from concurrent.futures import Future

import jax
import numpy as np

from machine_models.config import MachineConfig
from machine_models.kinematics import inverse_kinematics
from machine_models.model_limits import model_limits
from machine_models.params import AxisParams, MotorParams


def to_actuators(machine: MachineConfig, axis_values: np.ndarray) -> np.ndarray:
    """Axis positions, rates or directions (..., n_axes) -> actuator ones, in float64."""
    with jax.enable_x64(True):
        return np.asarray(inverse_kinematics(machine.kinematic_params, axis_values))


def replace_limits(machine: MachineConfig, **changes) -> MachineConfig:
    """The machine with some fields of its Limits replaced."""
    return dataclasses.replace(machine, limits=dataclasses.replace(machine.limits, **changes))


def with_model(machine: MachineConfig, plant, margin: float | None = None) -> MachineConfig:
    """The machine with a new nominal model (a machine_models.inverse_model.Plant of the same
    shape) and, under limits.source models, the axis limits derived from that model at margin
    (None: the machine's limits.model_margin)."""
    motors = MotorParams(*(np.asarray(value, float) for value in plant.motors))
    axes = AxisParams(*(np.asarray(value, float) for value in plant.axes))
    machine = dataclasses.replace(machine, motors=motors, axes=axes)
    if machine.limits.source != "models":
        return machine
    if margin is not None:
        machine = replace_limits(machine, model_margin=float(margin))
    velocity, accel = model_limits(machine, machine.limits.model_margin)
    return replace_limits(machine, max_velocity_m_s=velocity, max_accel_m_s2=accel)


def derive_in_background(machine: MachineConfig, plant, margin: float | None) -> Future:
    """with_model(machine, plant, margin) in a daemon thread (seconds of JAX work: a planning
    cycle must not wait for it; a node that stops mid-derivation does not either), its result
    or exception in the future."""
    future = Future()

    def derive():
        try:
            future.set_result(with_model(machine, plant, margin))
        except Exception as error:
            future.set_exception(error)
    threading.Thread(target=derive, name="model_limits", daemon=True).start()
    return future


def component_limit(maximum: np.ndarray, unit: np.ndarray) -> np.ndarray:
    """Largest s with |s * unit[:, i]| <= maximum[i] for every i; maximum <= 0 means no limit.

    Rows with no limited non-zero component give inf."""
    magnitude = np.abs(unit)
    limited = (magnitude > 0.0) & (maximum > 0.0)
    ratio = np.divide(maximum, magnitude, out=np.full(unit.shape, np.inf), where=limited)
    return functools.reduce(np.minimum, ratio.T, np.full(len(unit), np.inf))  # few columns: faster than min(axis=1)


def junction_velocity_steps(machine: MachineConfig, interval_s: float) -> np.ndarray:
    """Per axis, the most its velocity may step where the path's direction jumps (m/s): what its
    acceleration limit (limits.max_accel_m_s2: derived from the models at model_margin when
    limits.source is models) does in one setpoint interval, so that the step, taken between two
    samples, asks no more of the motor than that acceleration. Both planners take it where the
    extrusion per mm steps (two moves of different extrusion meet): the optimizer's blended path
    at every tangent jump, the trapezoid's junctions on the e axis (JunctionModel)."""
    return np.asarray(machine.limits.max_accel_m_s2, float)[:machine.n_axes] * float(interval_s)


class DirectionLimits:
    """Path speed and acceleration limits for batches of unit directions."""

    def __init__(self, machine: MachineConfig, path_accel_m_s2: float = np.inf):
        self.machine = machine
        limits = machine.limits
        self.axis_velocity = np.asarray(limits.max_velocity_m_s, float)
        self.axis_accel = np.asarray(limits.max_accel_m_s2, float)
        self.actuator_velocity = np.asarray(limits.actuator_max_velocity_rad_s, float)
        self.actuator_accel = np.asarray(limits.actuator_max_accel_rad_s2, float)
        self.path_accel = float(path_accel_m_s2)

    def speed_and_accel(self, unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(max path speed m/s, max path acceleration m/s^2) per row of unit (n, n_axes)."""
        rates = to_actuators(self.machine, unit)
        speed = np.minimum(component_limit(self.axis_velocity, unit),
                           component_limit(self.actuator_velocity, rates))
        return speed, self._accel(unit, rates)

    def accel(self, unit: np.ndarray) -> np.ndarray:
        return self._accel(unit, to_actuators(self.machine, unit))

    def _accel(self, unit: np.ndarray, rates: np.ndarray) -> np.ndarray:
        accel = np.minimum(component_limit(self.axis_accel, unit),
                           component_limit(self.actuator_accel, rates))
        return np.minimum(accel, self.path_accel)
