"""Parameter containers: NamedTuples of arrays, so they are JAX pytrees (jit, grad, vmap).

Arrays are indexed per actuator (MotorParams) or per cartesian axis (AxisParams).
"""
from typing import NamedTuple

import numpy as np


class MotorParams(NamedTuple):
    resistance_ohm: np.ndarray
    inductance_h: np.ndarray
    pole_pairs: np.ndarray
    ke_v_s_per_rad: np.ndarray
    kt_nm_per_a: np.ndarray
    kd_nm_s_per_rad: np.ndarray
    coulomb_friction_nm: np.ndarray
    rotor_inertia_kg_m2: np.ndarray
    supply_voltage_v: np.ndarray
    current_limit_a: np.ndarray


class AxisParams(NamedTuple):
    moving_mass_kg: np.ndarray
    coulomb_friction_n: np.ndarray
    viscous_friction_n_s_per_m: np.ndarray
    gravity_m_s2: np.ndarray


class KinematicParams(NamedTuple):
    """Linear kinematics: actuator positions (rad) = matrix @ axis positions (m)."""
    matrix: np.ndarray  # (n_actuators, n_axes)
