"""Friction: Coulomb offset plus viscous slope, smoothed with tanh (seed 5.3.2), as JAX functions.

tanh instead of sign keeps the derivative finite at zero speed, which the optimizer's gradients
and the simulator's integrator both need. The same law serves axes (N, m/s) and actuators
(N*m, rad/s); only the smoothing band differs, because 1 mm/s of belt is about 0.2 rad/s of pulley.
"""
from __future__ import annotations

import jax.numpy as jnp

from machine_models.params import AxisParams, MotorParams

SMOOTH_M_S = 1e-3    # the seed's default band, for axes
SMOOTH_RAD_S = 0.2   # about the same physical band at the rotor (32 mm/rev belt: 1 mm/s = 0.2 rad/s)


def coulomb_friction_force(offset, slope, speed, smooth_interval=SMOOTH_M_S):
    """Resisting force (N or N*m) at speed (m/s or rad/s): tanh(speed / band) * offset + slope * speed.

    offset: Coulomb force (N or N*m); slope: viscous coefficient (N/(m/s) or N*m/(rad/s));
    smooth_interval: half-width of the band around zero speed where tanh blends the sign."""
    speed = jnp.asarray(speed)
    return jnp.tanh(speed / smooth_interval) * offset + slope * speed


def axis_friction_force(axes: AxisParams, velocity, smooth_m_s=SMOOTH_M_S):
    """Friction of every cartesian axis (..., n_axes) in N at axis velocities (..., n_axes) in m/s."""
    return coulomb_friction_force(axes.coulomb_friction_n, axes.viscous_friction_n_s_per_m,
                                  velocity, smooth_m_s)


def actuator_friction_torque(motors: MotorParams, speed, smooth_rad_s=SMOOTH_RAD_S):
    """Rotor friction (..., n_actuators) in N*m at rotor speeds in rad/s: Coulomb + kd * speed."""
    return coulomb_friction_force(motors.coulomb_friction_nm, motors.kd_nm_s_per_rad,
                                  speed, smooth_rad_s)
