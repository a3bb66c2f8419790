"""Inverse model: the actuator currents a cartesian velocity and acceleration require.

Written once for every linear machine (seed eq. 5.4 for the mill, eq. 5.5 for the printer):

    F     = m a + Fc_axis(v) - m g               N, per axis (g signed along the axis: Z is -9.81)
    w     = M v,  w_dot = M a                    rad/s, rad/s^2 (kinematics.inverse_kinematics)
    Q     = J^T F + J_rotor w_dot + Fc_act(w)    N*m, per actuator (kinematics.actuator_torques)
    I     = Q / kt                               A

Fixes against the seed: forces map to torques with J^T (J = dx/dtheta), not with f_IK itself;
actuator friction is a function of actuator VELOCITY (eq. 5.5 writes Fc(A_actu)).
The CNC form (eq. 5.4, damping fitted on the axes only because actuator and axis damping are
degenerate on a 1:1 machine) is this same function with the actuator friction set to zero
(coulomb_friction_nm = kd = 0); the printer form keeps both, since CoreXY rotor speeds mix x and y.

All functions take (..., n_axes) series, are jit-friendly and differentiable in v and a.
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from machine_models import kinematics
from machine_models.friction import SMOOTH_M_S, SMOOTH_RAD_S, actuator_friction_torque, axis_friction_force
from machine_models.motor import dq_current_bounds
from machine_models.params import AxisParams, KinematicParams, MotorParams


class Plant(NamedTuple):
    """Everything the inverse model needs, as one pytree (pass it through jit and grad)."""
    motors: MotorParams
    axes: AxisParams
    kinematics: KinematicParams


def _as_jax(tree):
    return type(tree)(*(jnp.asarray(value, dtype=float) for value in tree))


def plant_from_machine(machine, truth: bool = False) -> Plant:
    """The planner's nominal plant of a MachineConfig, or the simulator's true one (truth=True)."""
    motors, axes = (machine.true_motors, machine.true_axes) if truth else (machine.motors, machine.axes)
    return Plant(_as_jax(motors), _as_jax(axes), _as_jax(machine.kinematic_params))


def required_axis_forces(axes: AxisParams, velocity, acceleration, smooth_m_s=SMOOTH_M_S):
    """F = m a + Fc(v) - m g per axis in N: holding still against gravity already needs force."""
    mass = axes.moving_mass_kg
    inertial = mass * (jnp.asarray(acceleration) - axes.gravity_m_s2)
    return inertial + axis_friction_force(axes, velocity, smooth_m_s)


def required_torques(plant: Plant, velocity, acceleration, smooth_m_s=SMOOTH_M_S,
                     smooth_rad_s=SMOOTH_RAD_S):
    """Actuator torques (..., n_actuators) in N*m for axis velocities and accelerations (..., n_axes)."""
    forces = required_axis_forces(plant.axes, velocity, acceleration, smooth_m_s)
    speed = kinematics.inverse_kinematics(plant.kinematics, velocity)
    rotor_accel = kinematics.inverse_kinematics(plant.kinematics, acceleration)
    load = kinematics.actuator_torques(plant.kinematics, forces)
    rotor = plant.motors.rotor_inertia_kg_m2 * rotor_accel
    return load + rotor + actuator_friction_torque(plant.motors, speed, smooth_rad_s)


def required_currents(plant: Plant, velocity, acceleration, smooth_m_s=SMOOTH_M_S,
                      smooth_rad_s=SMOOTH_RAD_S):
    """Actuator currents (..., n_actuators) in A: I = Q / kt."""
    torques = required_torques(plant, velocity, acceleration, smooth_m_s, smooth_rad_s)
    return torques / plant.motors.kt_nm_per_a


def current_excess(plant: Plant, velocity, acceleration, margin=1.0):
    """How far (A, >= 0) each required current lies outside margin x the exact dq bounds, per actuator.

    The judge of a plan: zero everywhere means every actuator stays within `margin` of what the
    driver can deliver at its speed (margin 0.8: keep 20% in reserve)."""
    required = required_currents(plant, velocity, acceleration)
    speed = kinematics.inverse_kinematics(plant.kinematics, velocity)
    lower, upper = dq_current_bounds(plant.motors, speed, margin=margin)
    return jnp.maximum(0.0, jnp.maximum(required - upper, lower - required))

