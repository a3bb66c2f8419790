"""Kinematics of linear machines, written once as pure JAX functions of KinematicParams.

Every machine here is linear: actuator angles theta (rad) = M @ x (m), with M built from the
configured kinematics and rads_per_m. Velocities and accelerations map through the same M.
Forces do NOT: by the power balance Q . dtheta = F . dx, actuator torques are Q = J^T F with
J = dx/dtheta = M^-1 (the seed's eq. 5.4/5.5 push forces through f_IK itself, which is wrong:
on a 32 mm/rev belt it would give Q = F * 2 pi / 0.032 instead of Q = F * 0.032 / (2 pi)).
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from machine_models.params import KinematicParams

KINDS = ("corexy", "cartesian", "linear")


def build_matrix(kind: str, rads_per_m: np.ndarray, n_axes: int, matrix_values=None) -> np.ndarray:
    """The (n_actuators, n_axes) matrix M of actuator = M @ axis.

    corexy (seed 5.3.2): a = (x - y) r_a, b = (x + y) r_b, then one actuator per further axis.
    cartesian: one actuator per axis. linear: M given row-major in matrix_values.
    """
    n_act = len(rads_per_m)
    if kind == "linear":
        values = np.asarray(matrix_values, dtype=float)
        if values.size != n_act * n_axes:
            raise ValueError(f"kinematics_matrix must hold {n_act} x {n_axes} values, got {values.size}")
        matrix = values.reshape(n_act, n_axes)
    else:
        if n_act != n_axes:
            raise ValueError(f"{kind} needs one actuator per axis ({n_axes}), got {n_act}")
        mix = np.eye(n_axes)
        if kind == "corexy":
            mix[0, :2] = (1.0, -1.0)
            mix[1, :2] = (1.0, 1.0)
        matrix = rads_per_m[:, None] * mix
    if n_act == n_axes and abs(np.linalg.det(matrix)) < 1e-12:
        raise ValueError("kinematics matrix is singular: the machine cannot reach every direction")
    if np.linalg.matrix_rank(matrix) < n_axes:
        raise ValueError("kinematics matrix has rank below the number of axes")
    return matrix


def inverse_kinematics(params: KinematicParams, axis_positions):
    """Axis positions (..., n_axes) in m -> actuator angles (..., n_actuators) in rad.

    The same map takes axis velocities and accelerations to actuator ones."""
    return jnp.asarray(axis_positions) @ jnp.asarray(params.matrix).T


def forward_kinematics(params: KinematicParams, actuator_positions):
    """Actuator angles (..., n_actuators) in rad -> axis positions (..., n_axes) in m."""
    return jnp.asarray(actuator_positions) @ jnp.linalg.pinv(jnp.asarray(params.matrix)).T


def actuator_torques(params: KinematicParams, axis_forces):
    """Axis forces (..., n_axes) in N -> actuator torques (..., n_actuators) in N*m: Q = J^T F.

    J = dx/dtheta = pinv(M); J^T F puts the power F.v = Q.omega in balance."""
    return jnp.asarray(axis_forces) @ jnp.linalg.pinv(jnp.asarray(params.matrix))
