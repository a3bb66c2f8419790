"""The kinematics matrix M of a linear machine (actuator angles = M @ axis positions), built from
the configuration. Plain numpy: reading a machine's configuration (every node does) must not load
JAX; the pure JAX functions of M are in machine_models/kinematics.py."""
from __future__ import annotations

import numpy as np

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
