"""The drivers' loop tuning from the machine model: current PI gains, the inertia each actuator
feels, position PID gains by pole placement. Plain arithmetic (numpy, no JAX): the driver
bridge is the lightest node of the graph and imports only this, so it starts in a fraction of a
second and, when it dies, the kernel tears it down in milliseconds (a process that has loaded
JAX takes about 90 ms, and a dead bridge is noticed only then). The functions take floats,
numpy or JAX arrays alike.
"""
from __future__ import annotations

import math

import numpy as np


def current_loop_gains(motor, bandwidth_hz):
    """(kp, ki) of the FOC current PI loop for crossover 2 pi f_c: kp = wc L (V/A), ki = wc R (V/(A s)).

    The PI zero ki/kp = R/L cancels the winding's pole, leaving wc/s open loop. The seed (5.4)
    writes kp = R, ki = wc L: swapped, which leaves the loop crossing near R/L rad/s whatever
    bandwidth was asked for, with an uncancelled pole."""
    crossover = 2.0 * math.pi * bandwidth_hz
    return crossover * motor.inductance_h, crossover * motor.resistance_ohm


def position_loop_gains(inertia_kg_m2, kt_nm_per_a, bandwidth_hz) -> dict:
    """Gains of the driver's position PID (A/rad, A/(rad s), A/(rad/s)) and velocity PI by pole
    placement on J theta'' = kt i: a triple pole at w = 2 pi f gives kp = 3 w^2 J/kt,
    ki = w^3 J/kt, kd = 3 w J/kt; the velocity PI is the PID's PD part."""
    w = 2.0 * math.pi * bandwidth_hz
    per_amp = inertia_kg_m2 / kt_nm_per_a
    return {"position_kp": 3 * w * w * per_amp, "position_ki": w ** 3 * per_amp, "position_kd": 3 * w * per_amp,
            "velocity_kp": 3 * w * per_amp, "velocity_ki": 3 * w * w * per_amp}


def actuator_inertia(kinematics_matrix, moving_mass_kg, rotor_inertia_kg_m2) -> np.ndarray:
    """Inertia each actuator feels when it alone accelerates (kg m^2): J_r + (J^T m J)_kk, with
    J = dx/dtheta the pseudo-inverse of the kinematics matrix (theta = M x).

    This is the inertial part of the inverse model (machine_models.inverse_model.required_torques:
    Q = J^T (m a) + J_r theta_dd) for theta_dd = e_k; test_simulation_physics holds the two equal."""
    jacobian = np.linalg.pinv(np.asarray(kinematics_matrix, dtype=float))     # (n_axes, n_actuators)
    reflected = np.asarray(moving_mass_kg, dtype=float) @ (jacobian ** 2)
    return np.asarray(rotor_inertia_kg_m2, dtype=float) + reflected
