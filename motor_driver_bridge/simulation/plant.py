"""The simulated machine's physics: per-motor dq electrics and the mechanics that couple them.

Parameters are the TRUE machine (plant_from_machine(machine, truth=True)); the firmware sees only
the nominal ones. Friction, kinematics and the torque map come from machine_models unchanged.

Mechanics, in axis coordinates x (one per axis) so that any linear machine with full column
rank M (theta = M x) works, CoreXY included:

    (m + M^T J_r M) x_dd = M^T (kt iq - Fc_act(M x_d) - Q_detent(M x)) - Fc_axis(x_d) + m g

For a square M this is the actuator-space law (J_r + J^T m J) theta_dd = Q - Fc_act - J^T (Fc_axis
- m g), J = M^-1, multiplied by M^T. M^T is the dual of kinematics.actuator_torques (Q = J^T F):
power balance Q . theta_d = F . x_d gives F = M^T Q. The same step advances the actuator
angles (theta_dd = M x_dd), so that the current ticks need no kinematics product of their own.

Electrics, per motor, in the rotor's dq frame (two-phase PM motor, ke = kt in SI units):

    v_d = R i_d + L di_d/dt - w_e L i_q,   v_q = R i_q + L di_q/dt + w_e L i_d + ke w

The PWM holds the voltage fixed in the stator frame for one current-loop tick while the rotor
turns by w_e dt, so the voltage the dq frame sees rotates back by w_e dt over the tick. With the
speed constant over the tick this linear ODE has an exact solution, used here (dt w_e reaches
0.5 rad at 100 rad/s and 10 kHz, where explicit Euler would diverge). The lag it leaves is the
effect the seed fits into ke (5.5.1). The H-bridge current limit scales the drive voltage back so
that the current ends the tick on the limit (it cannot act on the back-EMF's share).
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from machine_models import kinematics
from machine_models.friction import SMOOTH_M_S, SMOOTH_RAD_S, actuator_friction_torque, axis_friction_force
from machine_models.inverse_model import Plant
from machine_models.params import AxisParams, KinematicParams, MotorParams
from motor_driver_bridge.simulation.phasor import rotate_back

DETENTS_PER_POLE_PAIR = 4  # a hybrid stepper's detent torque has 4 periods per electrical cycle


class PlantConstants(NamedTuple):
    motors: MotorParams             # true, (n_motors,) each
    axes: AxisParams                # true, (n_axes,) each
    kinematics: KinematicParams
    mass: jnp.ndarray               # (n_axes, n_axes): m + M^T J_r M
    gravity_force: jnp.ndarray      # (n_axes,) m g, N
    accel_map: jnp.ndarray          # (n_axes + n_motors, n_motors + n_axes): see accelerations
    gravity_accel: jnp.ndarray      # (n_axes + n_motors,) axis and actuator accelerations of gravity
    decay: jnp.ndarray              # (n_motors,) exp(-R dt / L): the winding's decay over a tick
    drive_gain: jnp.ndarray         # (n_motors,) (1 - decay) / R: current per volt over a tick
    bridge_limit_a: jnp.ndarray     # (n_motors,) H-bridge current limit
    detent_nm: jnp.ndarray          # (n_motors,) detent torque amplitude
    dt: jnp.ndarray                 # current-loop tick, s


class PlantState(NamedTuple):
    position: jnp.ndarray   # (n_axes,) m
    velocity: jnp.ndarray   # (n_axes,) m/s
    angle: jnp.ndarray      # (n_motors,) rad, M @ position, carried to save a product per tick
    speed: jnp.ndarray      # (n_motors,) rad/s, M @ velocity
    current_d: jnp.ndarray  # (n_motors,) true d-axis current, A
    current_q: jnp.ndarray  # (n_motors,) true q-axis current, A


class EnergyLedger(NamedTuple):
    """Energy since reset, J: what the bridges supplied and where it went."""
    supplied: jnp.ndarray        # (n_motors,) into the windings (negative: returned to the supply)
    copper: jnp.ndarray          # (n_motors,) R i^2 loss
    rotor_friction: jnp.ndarray  # (n_motors,)
    axis_friction: jnp.ndarray   # (n_axes,)


def axis_mass_matrix(plant: Plant) -> np.ndarray:
    """m + M^T J_r M (n_axes, n_axes): axis masses plus the rotor inertias they drive."""
    matrix = np.asarray(plant.kinematics.matrix)
    rotor = np.asarray(plant.motors.rotor_inertia_kg_m2)
    return np.diag(np.asarray(plant.axes.moving_mass_kg)) + matrix.T @ (rotor[:, None] * matrix)


def friction_stiffness_rate(plant: Plant) -> float:
    """Largest d(friction)/d(speed) over inertia, 1/s: explicit Euler on the mechanics needs
    dt times this below 1 (friction's tanh band makes it stiff near zero speed)."""
    matrix = np.asarray(plant.kinematics.matrix)
    axes, motors = plant.axes, plant.motors
    axis_slope = np.asarray(axes.coulomb_friction_n) / SMOOTH_M_S + np.asarray(axes.viscous_friction_n_s_per_m)
    rotor_slope = np.asarray(motors.coulomb_friction_nm) / SMOOTH_RAD_S + np.asarray(motors.kd_nm_s_per_rad)
    stiffness = np.diag(axis_slope) + matrix.T @ (rotor_slope[:, None] * matrix)
    mass = axis_mass_matrix(plant)
    return float(np.max(np.real(np.linalg.eigvals(np.linalg.solve(mass, stiffness)))))


def acceleration_maps(plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """(A, g) with [x_dd; theta_dd] = A @ [Q; F_friction] + g for actuator torques Q and axis
    friction forces F: x_dd = mass^-1 (M^T Q - F + m g), theta_dd = M x_dd. One product per
    tick gives both accelerations."""
    matrix = np.asarray(plant.kinematics.matrix)
    inverse = np.linalg.inv(axis_mass_matrix(plant))
    axis_map = np.hstack([inverse @ matrix.T, -inverse])
    gravity = inverse @ (np.asarray(plant.axes.moving_mass_kg) * np.asarray(plant.axes.gravity_m_s2))
    return np.vstack([axis_map, matrix @ axis_map]), np.concatenate([gravity, matrix @ gravity])


def plant_constants(plant: Plant, dt: float, bridge_limit_a, detent_nm) -> PlantConstants:
    mass = axis_mass_matrix(plant)
    motors = plant.motors
    decay = np.exp(-np.asarray(motors.resistance_ohm) * dt / np.asarray(motors.inductance_h))
    gravity = np.asarray(plant.axes.moving_mass_kg) * np.asarray(plant.axes.gravity_m_s2)
    accel_map, gravity_accel = acceleration_maps(plant)
    return PlantConstants(motors=motors, axes=plant.axes, kinematics=plant.kinematics,
                          mass=jnp.asarray(mass), gravity_force=jnp.asarray(gravity),
                          accel_map=jnp.asarray(accel_map), gravity_accel=jnp.asarray(gravity_accel),
                          decay=jnp.asarray(decay),
                          drive_gain=jnp.asarray((1.0 - decay) / np.asarray(motors.resistance_ohm)),
                          bridge_limit_a=jnp.asarray(bridge_limit_a, dtype=float),
                          detent_nm=jnp.asarray(detent_nm, dtype=float), dt=jnp.asarray(dt))


def actuator_angles(constants: PlantConstants, position):
    return kinematics.inverse_kinematics(constants.kinematics, position)


def detent_angle(constants: PlantConstants, theta):
    return DETENTS_PER_POLE_PAIR * constants.motors.pole_pairs * theta


def detent_torque(constants: PlantConstants, theta):
    """Cogging: -A sin(4 p theta), N*m, the torque of the potential A (1 - cos(4 p theta)) / (4 p)."""
    return -constants.detent_nm * jnp.sin(detent_angle(constants, theta))


def bridge_scale(free_d, free_q, drive_d, drive_q, limit):
    """s in [0, 1] so that |free + s drive| <= limit, as large as possible: how much of its drive
    voltage the bridge lets through when the current would end the tick beyond its limit.

    The larger root of |free + s drive|^2 = limit^2; it is >= 1 whenever the full drive stays
    within the limit, so the clip alone gives s = 1 then."""
    a2 = free_d * free_d + free_q * free_q
    d2 = drive_d * drive_d + drive_q * drive_q + 1e-30
    cross = free_d * drive_d + free_q * drive_q
    root = jnp.sqrt(jnp.maximum(cross * cross - d2 * (a2 - limit * limit), 0.0))
    return jnp.clip((root - cross) / d2, 0.0, 1.0)


def electrical_step(constants: PlantConstants, current_d, current_q, voltage_d, voltage_q, speed,
                    turn_cos, turn_sin, bridges_on):
    """One tick of the windings, exact for constant speed and stator-fixed PWM voltage.

    voltage_*: applied at the tick start, in the true dq frame; turn_*: cos, sin of w_e dt;
    bridges_on: 1 drives, 0 leaves the phases open (the current collapses through the body
    diodes into the supply, which takes back the stored energy).
    Returns (current_d, current_q, supplied J, copper J) at the tick end."""
    motors, dt, decay = constants.motors, constants.dt, constants.decay
    resistance, inductance = motors.resistance_ohm, motors.inductance_h
    reactance = motors.pole_pairs * speed * inductance
    # back-EMF share: -j ke w (1 - decay e^{-j w_e dt}) / (R + j w_e L)
    emf = motors.ke_v_s_per_rad * speed
    num_d, num_q = emf * decay * turn_sin, -emf * (1.0 - decay * turn_cos)
    inverse = 1.0 / (resistance * resistance + reactance * reactance)
    emf_d = (num_d * resistance + num_q * reactance) * inverse
    emf_q = (num_q * resistance - num_d * reactance) * inverse
    free_d, free_q = rotate_back(decay * current_d, decay * current_q, turn_cos, turn_sin)
    free_d, free_q = free_d + emf_d, free_q + emf_q
    late_d, late_q = rotate_back(voltage_d, voltage_q, turn_cos, turn_sin)
    gain = constants.drive_gain
    scale = bridge_scale(free_d, free_q, gain * late_d, gain * late_q, constants.bridge_limit_a) * bridges_on
    end_d = (free_d + scale * gain * late_d) * bridges_on
    end_q = (free_q + scale * gain * late_q) * bridges_on
    # trapezoid of v . i; the voltage is fixed in the stator, so at the tick end it reads v e^{-j w_e dt}
    power = voltage_d * current_d + voltage_q * current_q + late_d * end_d + late_q * end_q
    stored = 0.5 * inductance * (current_d * current_d + current_q * current_q)
    supplied = bridges_on * 0.5 * dt * scale * power - (1.0 - bridges_on) * stored
    squares = current_d * current_d + current_q * current_q + end_d * end_d + end_q * end_q
    copper = 0.5 * dt * resistance * squares * bridges_on
    return end_d, end_q, supplied, copper


def mechanical_step(constants: PlantConstants, state: PlantState, motor_torque, with_detent: bool):
    """Semi-implicit Euler over one tick under motor torques (n_motors,) held over the tick.

    Returns (position, velocity, angle, speed, rotor friction J, axis friction J). with_detent
    is static: cogging costs a sin per motor per tick, so it is traced only when some motor has it."""
    rotor_friction = actuator_friction_torque(constants.motors, state.speed)
    torque = motor_torque - rotor_friction
    if with_detent:
        torque = torque + detent_torque(constants, state.angle)
    axis_friction = axis_friction_force(constants.axes, state.velocity)
    accel = constants.accel_map @ jnp.concatenate([torque, axis_friction]) + constants.gravity_accel
    n_axes = state.position.shape[0]
    velocity = state.velocity + constants.dt * accel[:n_axes]
    speed = state.speed + constants.dt * accel[n_axes:]
    return (state.position + constants.dt * velocity, velocity, state.angle + constants.dt * speed, speed,
            constants.dt * rotor_friction * state.speed, constants.dt * axis_friction * state.velocity)


def synchronised(constants: PlantConstants, state: PlantState) -> PlantState:
    """angle and speed recomputed from the axes (once per position tick, against rounding drift)."""
    angle, speed = actuator_angles(constants, jnp.stack([state.position, state.velocity]))
    return state._replace(angle=angle, speed=speed)


def kinetic_energy(constants: PlantConstants, velocity):
    return 0.5 * velocity @ constants.mass @ velocity


def potential_energy(constants: PlantConstants, position):
    """Gravity (-m g . x) plus the detent potential, J."""
    theta = actuator_angles(constants, position)
    detent = constants.detent_nm * (1.0 - jnp.cos(detent_angle(constants, theta)))
    scale = DETENTS_PER_POLE_PAIR * constants.motors.pole_pairs
    return -jnp.sum(constants.gravity_force * position) + jnp.sum(detent / scale)


def magnetic_energy(constants: PlantConstants, current_d, current_q):
    return 0.5 * jnp.sum(constants.motors.inductance_h * (current_d * current_d + current_q * current_q))
