"""The kinematic model's damping from chirp telemetry (seed 5.5.2).

The only free parameters of the kinematic model are the axes' friction (Coulomb offset and
viscous slope): masses and rotor inertias are measured, kt comes from the motor test. The
estimate is machine_models.inverse_model.required_currents itself, fed the measured motion
(actuator speeds and accelerations taken back to axis space with forward_kinematics), and
compared with the measured q currents of every motor the chirped axes move; scipy's least
squares fits the friction terms. Rotor friction stays as given: fitting both sets on one axis
would be degenerate (seed 5.5.2, eq. 5.4).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import numpy as np
from scipy.optimize import least_squares

from machine_models import kinematics
from machine_models.inverse_model import Plant, required_currents
from machine_models.params import KinematicParams
from model_fitting.motor_fit import rms

COULOMB_SCALE_N = 1.0           # parameter scales when a nominal value is 0
VISCOUS_SCALE_N_S_PER_M = 1.0


@dataclass(frozen=True)
class FrictionFit:
    axes: tuple[str, ...]
    coulomb_friction_n: tuple[float, ...]
    viscous_friction_n_s_per_m: tuple[float, ...]
    motors: tuple[str, ...]                 # whose currents were fitted
    rms_current_residual_a: float           # with the fitted friction
    rms_current_residual_start_a: float     # with the friction the fit started from
    samples: int


_currents = jax.jit(required_currents)


def axis_motion(plant: Plant, actuator_velocity, actuator_acceleration):
    """Axis velocities and accelerations (n, n_axes) of measured actuator ones (n, n_actuators)."""
    to_axes = kinematics.forward_kinematics
    return (np.asarray(to_axes(plant.kinematics, actuator_velocity)),
            np.asarray(to_axes(plant.kinematics, actuator_acceleration)))


def moved_motors(params: KinematicParams, axis_indices) -> np.ndarray:
    """Indices of the actuators the given axes turn (a non-zero column of the kinematics)."""
    matrix = np.asarray(params.matrix)
    return np.nonzero(np.any(matrix[:, list(axis_indices)] != 0.0, axis=1))[0]


def with_friction(plant: Plant, axis_indices, values) -> Plant:
    """plant with the Coulomb and viscous friction of the given axes set from values
    (coulomb_0, viscous_0, coulomb_1, ...)."""
    coulomb = np.array(plant.axes.coulomb_friction_n, dtype=float)
    viscous = np.array(plant.axes.viscous_friction_n_s_per_m, dtype=float)
    for k, axis in enumerate(axis_indices):
        coulomb[axis], viscous[axis] = values[2 * k], values[2 * k + 1]
    return plant._replace(axes=plant.axes._replace(coulomb_friction_n=coulomb, viscous_friction_n_s_per_m=viscous))


def predicted_currents(plant: Plant, velocity, acceleration) -> np.ndarray:
    """In float64: least squares steps parameters by 1e-8 relative, below float32's resolution."""
    with jax.enable_x64(True):
        return np.asarray(_currents(plant, velocity, acceleration))


def fit_axis_friction(plant: Plant, axis_names, fitted_axes, actuator_names, actuator_velocity,
                      actuator_acceleration, currents) -> FrictionFit:
    """Coulomb and viscous friction of fitted_axes from aligned telemetry of every motor.

    plant: the model to start from (kt from the motor fit, masses and inertias measured);
    actuator_velocity, actuator_acceleration, currents: (n, n_actuators) obsv_velocity,
    obsv_accel and cur_q on one time base."""
    axis_indices = [axis_names.index(name) for name in fitted_axes]
    velocity, acceleration = axis_motion(plant, actuator_velocity, actuator_acceleration)
    currents = np.asarray(currents, dtype=float)
    keep = np.all(np.isfinite(velocity), axis=1) & np.all(np.isfinite(acceleration), axis=1) & np.all(
        np.isfinite(currents), axis=1)
    velocity, acceleration, currents = velocity[keep], acceleration[keep], currents[keep]
    motors = moved_motors(plant.kinematics, axis_indices)

    def residual(x):
        trial = with_friction(plant, axis_indices, x)
        return (predicted_currents(trial, velocity, acceleration)[:, motors] - currents[:, motors]).ravel()

    start = []
    scale = []
    for axis in axis_indices:
        coulomb = float(plant.axes.coulomb_friction_n[axis])
        viscous = float(plant.axes.viscous_friction_n_s_per_m[axis])
        start += [coulomb, viscous]
        scale += [coulomb or COULOMB_SCALE_N, viscous or VISCOUS_SCALE_N_S_PER_M]
    result = least_squares(residual, start, x_scale=scale, bounds=(0.0, np.inf))
    return FrictionFit(tuple(fitted_axes), tuple(float(v) for v in result.x[0::2]),
                       tuple(float(v) for v in result.x[1::2]), tuple(actuator_names[k] for k in motors),
                       rms(residual(result.x)), rms(residual(np.array(start))), int(keep.sum()))
