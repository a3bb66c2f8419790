"""Kinematics of linear machines, written once as pure JAX functions of KinematicParams.

Every machine here is linear: actuator angles theta (rad) = M @ x (m), with M built from the
configured kinematics and rads_per_m (machine_models/kinematic_matrix.py, numpy only, so that
reading a machine's configuration does not load JAX). Velocities and accelerations map through the same M.
Forces do NOT: by the power balance Q . dtheta = F . dx, actuator torques are Q = J^T F with
J = dx/dtheta = M^-1 (the seed's eq. 5.4/5.5 push forces through f_IK itself, which is wrong:
on a 32 mm/rev belt it would give Q = F * 2 pi / 0.032 instead of Q = F * 0.032 / (2 pi)).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from machine_models.params import KinematicParams


def _namespace(*values):
    """jax.numpy when any input is a JAX array (or a tracer, inside jit or grad), else numpy:
    host code sampling setpoints calls these with arrays of every length, and a jnp matmul
    compiles once per new shape (dozens of XLA compiles in a job, each stalling its thread)."""
    return jnp if any(isinstance(v, jax.Array) for v in values) else np


def inverse_kinematics(params: KinematicParams, axis_positions):
    """Axis positions (..., n_axes) in m -> actuator angles (..., n_actuators) in rad.

    The same map takes axis velocities and accelerations to actuator ones."""
    xp = _namespace(axis_positions, params.matrix)
    return xp.asarray(axis_positions) @ xp.asarray(params.matrix).T


def forward_kinematics(params: KinematicParams, actuator_positions):
    """Actuator angles (..., n_actuators) in rad -> axis positions (..., n_axes) in m."""
    xp = _namespace(actuator_positions, params.matrix)
    return xp.asarray(actuator_positions) @ xp.linalg.pinv(xp.asarray(params.matrix)).T


def actuator_torques(params: KinematicParams, axis_forces):
    """Axis forces (..., n_axes) in N -> actuator torques (..., n_actuators) in N*m: Q = J^T F.

    J = dx/dtheta = pinv(M); J^T F puts the power F.v = Q.omega in balance."""
    xp = _namespace(axis_forces, params.matrix)
    return xp.asarray(axis_forces) @ xp.linalg.pinv(xp.asarray(params.matrix))
