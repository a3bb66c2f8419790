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
from motor_driver_bridge.simulation.phasor import rotate_back, small_angle_sinc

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
    winding_rate: jnp.ndarray       # (n_motors,) R / L, 1/s
    conductance: jnp.ndarray        # (n_motors,) 1 / R
    decay_mean: jnp.ndarray         # (n_motors,) integral of a(t) = e^{-R t / L} over a tick, s
    decay2_mean: jnp.ndarray        # (n_motors,) integral of a(t)^2 over a tick, s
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


class WindingStep(NamedTuple):
    """One current tick of the windings (n_motors,) each."""
    current_d: jnp.ndarray    # A, at the tick end
    current_q: jnp.ndarray
    mean_q: jnp.ndarray       # A, the q current's mean over the tick: the torque's
    supplied: jnp.ndarray     # J into the windings over the tick
    copper: jnp.ndarray       # J of R i^2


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
    resistance = np.asarray(motors.resistance_ohm)
    rate = resistance / np.asarray(motors.inductance_h)
    decay = np.exp(-rate * dt)
    gravity = np.asarray(plant.axes.moving_mass_kg) * np.asarray(plant.axes.gravity_m_s2)
    accel_map, gravity_accel = acceleration_maps(plant)
    return PlantConstants(motors=motors, axes=plant.axes, kinematics=plant.kinematics,
                          mass=jnp.asarray(mass), gravity_force=jnp.asarray(gravity),
                          accel_map=jnp.asarray(accel_map), gravity_accel=jnp.asarray(gravity_accel),
                          decay=jnp.asarray(decay),
                          drive_gain=jnp.asarray((1.0 - decay) / resistance),
                          winding_rate=jnp.asarray(rate), conductance=jnp.asarray(1.0 / resistance),
                          decay_mean=jnp.asarray((1.0 - decay) / rate),
                          decay2_mean=jnp.asarray((1.0 - decay * decay) / (2.0 * rate)),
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
                    turn_cos, turn_sin, bridges_on) -> WindingStep:
    """One tick of the windings, exact for constant speed and stator-fixed PWM voltage.

    voltage_*: applied at the tick start, in the true dq frame; turn_*: cos, sin of w_e dt;
    bridges_on: 1 drives, 0 leaves the phases open (the current collapses through the body
    diodes into the supply, which takes back the stored energy).

    In the frame of the rotor at the tick start (fixed in the stator over the tick) the current
    is w(t) = P + C e^{j w_e t} + a(t) D, a(t) = e^{-R t / L}: P = v / R the drive, C the back-EMF's
    share, D = i0 - P - C the transient; the dq current is w(t) e^{-j w_e t}. Its end, mean,
    the energy v . w and the copper loss R |w|^2 over the tick all have closed forms."""
    motors, dt, decay = constants.motors, constants.dt, constants.decay
    resistance, rate = motors.resistance_ohm, constants.winding_rate
    electrical = motors.pole_pairs * speed
    reactance = electrical * motors.inductance_h
    # C = -j ke w / (R + j w_e L); |R + j w_e L|^2 = L^2 |R/L + j w_e|^2 serves F below too
    impedance2 = 1.0 / (resistance * resistance + reactance * reactance)
    emf = motors.ke_v_s_per_rad * speed * impedance2
    c_d, c_q = -emf * reactance, -emf * resistance
    # the end without drive, and what the drive adds: the bridge limit scales the drive only
    late_d, late_q = rotate_back(voltage_d, voltage_q, turn_cos, turn_sin)
    gain = constants.drive_gain
    free_d, free_q = rotate_back(decay * current_d, decay * current_q, turn_cos, turn_sin)
    free_d = free_d + c_d - decay * (c_d * turn_cos + c_q * turn_sin)
    free_q = free_q + c_q - decay * (c_q * turn_cos - c_d * turn_sin)
    scale = bridge_scale(free_d, free_q, gain * late_d, gain * late_q, constants.bridge_limit_a) * bridges_on
    end_d = (free_d + scale * gain * late_d) * bridges_on
    end_q = (free_q + scale * gain * late_q) * bridges_on
    p_d, p_q = scale * voltage_d * constants.conductance, scale * voltage_q * constants.conductance
    d_d, d_q = current_d - p_d - c_d, current_q - p_q - c_q
    # tick integrals: of e^{-j w_e t} (E), of a(t) e^{-j w_e t} (F = (1 - a e^{-j w_e dt}) / (R/L + j w_e)),
    # of a(t) (A1) and a(t)^2 (A2)
    sinc, cosc = small_angle_sinc(electrical * dt)
    e_d, e_q = dt * sinc, -dt * cosc
    one_d, one_q = 1.0 - decay * turn_cos, decay * turn_sin
    inverse = motors.inductance_h * motors.inductance_h * impedance2
    f_d = (one_d * rate + one_q * electrical) * inverse
    f_q = (one_q * rate - one_d * electrical) * inverse
    a1, a2 = constants.decay_mean, constants.decay2_mean
    # mean dq current: (P E + C dt + D F) / dt
    mean_q = (p_d * e_q + p_q * e_d + d_d * f_q + d_q * f_d) * (1.0 / dt) + c_q
    # supplied: R Re(P conj(int w)), int w = P dt + C conj(E) + D A1
    w_d = p_d * dt + c_d * e_d + c_q * e_q + d_d * a1
    w_q = p_q * dt + c_q * e_d - c_d * e_q + d_q * a1
    supplied = resistance * (p_d * w_d + p_q * w_q)
    # copper: R (|P|^2 dt + |C|^2 dt + |D|^2 A2 + 2 Re(P conj(C) E) + 2 Re(P conj(D)) A1 + 2 Re(C conj(D) conj(F)))
    pc_d, pc_q = p_d * c_d + p_q * c_q, p_q * c_d - p_d * c_q
    cd_d, cd_q = c_d * d_d + c_q * d_q, c_q * d_d - c_d * d_q
    squares = (p_d * p_d + p_q * p_q + c_d * c_d + c_q * c_q) * dt + (d_d * d_d + d_q * d_q) * a2
    cross = (pc_d * e_d - pc_q * e_q) + (p_d * d_d + p_q * d_q) * a1 + (cd_d * f_d + cd_q * f_q)
    copper = resistance * (squares + 2.0 * cross)
    stored = 0.5 * motors.inductance_h * (current_d * current_d + current_q * current_q)
    return WindingStep(end_d, end_q, mean_q * bridges_on,
                       bridges_on * supplied - (1.0 - bridges_on) * stored, bridges_on * copper)


# The simulated power-off brake (protocol 1.2 BRAKE): a stiff, damped spring to the angle where
# it engaged, up to its holding torque (a NEMA17 brake holds some 0.4 N*m; more than the motor's
# own 0.42 N*m is not needed). 20 N*m/rad leaves a gravity-loaded Z (0.02 N*m) 1 mrad (1.3 um)
# off; with 9e-6 kg m^2 on the printer's Z its natural frequency times the 0.1 ms tick is 0.15,
# well inside the explicit step's stability.
BRAKE_HOLDING_NM = 0.4
BRAKE_STIFFNESS_NM_PER_RAD = 20.0
BRAKE_DAMPING_NM_S_PER_RAD = 0.02


def brake_torque(angle, speed, brake_on, brake_angle):
    """Torque (n_motors,) of the engaged brakes on the rotors, 0 where none is engaged."""
    held = -(BRAKE_STIFFNESS_NM_PER_RAD * (angle - brake_angle) + BRAKE_DAMPING_NM_S_PER_RAD * speed)
    return brake_on * jnp.clip(held, -BRAKE_HOLDING_NM, BRAKE_HOLDING_NM)


def mechanical_step(constants: PlantConstants, state: PlantState, motor_torque, with_detent: bool):
    """Semi-implicit Euler over one tick under motor torques (n_motors,) held over the tick.

    Returns (position, velocity, angle, speed, rotor friction J, axis friction J). with_detent
    is static: cogging costs a sin per motor per tick, so it is traced only when some motor has it."""
    rotor_friction = actuator_friction_torque(constants.motors, state.speed)
    torque = motor_torque - rotor_friction
    if with_detent:
        torque = torque + detent_torque(constants, state.angle)
    axis_friction = axis_friction_force(constants.axes, state.velocity)
    # a broadcast product and sum, not a dot: XLA fuses it with its neighbours
    accel = jnp.sum(constants.accel_map * jnp.concatenate([torque, axis_friction]), axis=1) + constants.gravity_accel
    n_axes = state.position.shape[0]
    velocity = state.velocity + constants.dt * accel[:n_axes]
    speed = state.speed + constants.dt * accel[n_axes:]
    # friction's work over the step at the mean speed: what the step takes from the kinetic
    # energy (m (v1^2 - v0^2) / 2 = F dt (v0 + v1) / 2); near standstill v1 is often -v0
    half_dt = 0.5 * constants.dt
    return (state.position + constants.dt * velocity, velocity, state.angle + constants.dt * speed, speed,
            half_dt * rotor_friction * (state.speed + speed), half_dt * axis_friction * (state.velocity + velocity))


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
