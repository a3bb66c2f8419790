"""What the motors can deliver, seen from the machine: torque-speed curves per actuator,
acceleration-velocity envelopes per axis (seed 5.7.1), and trapezoid limits chosen from them
(seed 7.3.1).

A trapezoid planner moves along straight lines: on a move in unit direction u the axis velocity
is v = s u and the acceleration a = s_dd u, with path speed |s| <= V(u) and |s_dd| <= A(u), where
V(u) = min_i vmax_i / |u_i| and A(u) = min_i amax_i / |u_i| (per-axis limits scale the move).
Required currents are affine in s_dd at fixed s, so at every speed the feasible path
accelerations form one interval, found in closed form per actuator. On a curved path (the
optimizer's blended corners) the axis acceleration gains curvature * s^2, still affine in s_dd.
Available currents are the exact dq-loop bounds (motor.dq_current_bounds): the seed's amplitude
model (current_bounds) lets braking at speed ask for more than the windings' voltage allows.
"""
from __future__ import annotations

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np

from machine_models import kinematics
from machine_models.inverse_model import Plant, plant_from_machine, required_currents
from machine_models.motor import dq_current_bounds, smooth_current_bounds, torque


def torque_speed_curve(motors, speeds, smooth=False):
    """(Q_min, Q_max), each (n_speeds, n_actuators) in N*m: electromagnetic torque available
    at rotor speeds (n_speeds,) rad/s; the exact dq bounds by default, the seed's tanh ones if smooth."""
    bounds = smooth_current_bounds if smooth else dq_current_bounds
    lower, upper = bounds(motors, jnp.asarray(speeds)[:, None])
    return torque(motors, lower), torque(motors, upper)


def no_load_speed(motors):
    """Rotor speed V / ke (rad/s) per actuator where the hard I_max reaches zero."""
    return motors.supply_voltage_v / motors.ke_v_s_per_rad


def direction_no_load_speed(plant: Plant, direction):
    """Path speed (m/s) along unit direction u at which the first actuator reaches V / ke."""
    rotor_per_path = jnp.abs(kinematics.inverse_kinematics(plant.kinematics, direction))
    moving = rotor_per_path > 0
    per_actuator = no_load_speed(plant.motors) / jnp.where(moving, rotor_per_path, 1.0)
    return jnp.min(jnp.where(moving, per_actuator, jnp.inf), axis=-1)


def acceleration_interval(plant: Plant, direction, speeds, margin=1.0, curvature=None):
    """(lo, hi) path acceleration (m/s^2) feasible along tangent u at path speeds s.

    direction (..., n_axes) is dx/ds (a unit vector on a line) and broadcasts against speeds
    (...); curvature (..., n_axes) is d2x/ds2 (None: a straight line), so the axis acceleration
    is u s_dd + curvature s^2. Feasible means every actuator's required current lies within
    margin x its exact dq bounds; margin broadcasts against speeds (a per-point effort scale
    times the model margin). Empty where lo > hi."""
    direction = jnp.asarray(direction, dtype=float)
    speeds = jnp.asarray(speeds, dtype=float)
    velocity = speeds[..., None] * direction
    tangent = jnp.broadcast_to(direction, velocity.shape)
    centripetal = jnp.zeros_like(velocity) if curvature is None else speeds[..., None] ** 2 * curvature
    # Linear in acceleration: one JVP gives the current at zero path acceleration and its slope.
    base, gain = jax.jvp(lambda a: required_currents(plant, velocity, centripetal + a),
                         (jnp.zeros_like(velocity),), (tangent,))
    rotor_speed = kinematics.inverse_kinematics(plant.kinematics, velocity)
    lower, upper = dq_current_bounds(plant.motors, rotor_speed, margin=jnp.asarray(margin)[..., None])
    safe = jnp.where(gain == 0.0, 1.0, gain)
    from_lower, from_upper = (lower - base) / safe, (upper - base) / safe
    # An actuator the move does not accelerate only has to hold its current within bounds.
    idle = jnp.where((base >= lower) & (base <= upper), jnp.inf, -jnp.inf)
    lo = jnp.where(gain > 0, from_lower, jnp.where(gain < 0, from_upper, -idle))
    hi = jnp.where(gain > 0, from_upper, jnp.where(gain < 0, from_lower, idle))
    return jnp.max(lo, axis=-1), jnp.min(hi, axis=-1)


@functools.partial(jax.jit, static_argnames="n_speeds")
def box_acceleration(plant: Plant, direction, max_speed, margin=1.0, n_speeds=101):
    """Largest symmetric path acceleration (m/s^2, >= 0) feasible at every |s| <= max_speed along u.

    direction (..., n_axes) broadcasts against max_speed (...); speeds are sampled on a grid
    that contains 0 and +-max_speed, where the binding corners usually are."""
    fractions = jnp.linspace(-1.0, 1.0, n_speeds)
    speeds = jnp.asarray(max_speed)[..., None] * fractions
    lo, hi = acceleration_interval(plant, jnp.asarray(direction)[..., None, :], speeds, margin)
    return jnp.maximum(0.0, jnp.min(jnp.minimum(hi, -lo), axis=-1))


def move_limits(directions, max_velocity, max_accel):
    """(V(u), A(u)): the path speed and acceleration per-axis limits allow along each direction."""
    share = np.abs(np.asarray(directions))
    with np.errstate(divide="ignore"):
        speed = np.where(share > 1e-12, max_velocity / share, np.inf).min(axis=-1)
        accel = np.where(share > 1e-12, max_accel / share, np.inf).min(axis=-1)
    return speed, accel


def coupled_groups(matrix) -> list[tuple[int, ...]]:
    """Axes that share an actuator, transitively (CoreXY: (x, y), then z and e alone)."""
    uses = np.abs(np.asarray(matrix)) > 1e-12 * np.abs(np.asarray(matrix)).max()
    groups: list[set[int]] = []
    for row in uses:
        axes = set(np.flatnonzero(row).tolist())
        touching = [g for g in groups if g & axes]
        for g in touching:
            axes |= g
            groups.remove(g)
        groups.append(axes)
    return sorted(tuple(sorted(g)) for g in groups)


def group_directions(group, n_axes, max_velocity, max_accel, n_angles=90):
    """Unit directions (n, n_axes) covering a coupled group: a half circle in every pair's plane
    (opposite directions share a move's +-s range) and the corners of its velocity and
    acceleration boxes, where per-axis limits let the actuators see the most."""
    rows = []
    angles = np.linspace(0.0, np.pi, n_angles, endpoint=False)
    for i, k in itertools.combinations(group, 2):
        plane = np.zeros((n_angles, n_axes))
        plane[:, i], plane[:, k] = np.cos(angles), np.sin(angles)
        rows.append(plane)
    for limits in (max_velocity, max_accel):
        for signs in itertools.product((1.0, -1.0), repeat=len(group) - 1):
            corner = np.zeros(n_axes)
            corner[list(group)] = limits[list(group)] * np.array((1.0, *signs))
            rows.append(corner[None, :] / np.linalg.norm(corner))
    return np.concatenate(rows)


def trapezoid_move_time(length, max_velocity, max_accel):
    """Time (s) of a rest-to-rest trapezoid move of `length` m; a triangle if cruise is never reached."""
    velocity, accel = np.asarray(max_velocity, float), np.asarray(max_accel, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        trapezoid = length / velocity + velocity / accel
        triangle = 2.0 * np.sqrt(length / accel)
        time = np.where(length * accel >= velocity ** 2, trapezoid, triangle)
    return np.where((velocity > 0) & (accel > 0), time, np.inf)


def limits_score(max_velocity, max_accel, move_length_m):
    """Higher is better. move_length_m=None: box area vmax * amax; else minus the time of a
    rest-to-rest move of that length (the box shape that is fastest for moves of that size)."""
    if move_length_m is None:
        return np.asarray(max_velocity) * np.asarray(max_accel)
    return -trapezoid_move_time(move_length_m, max_velocity, max_accel)


def best_single_axis_box(plant: Plant, axis: int, margin, move_length_m, n_candidates=200):
    """(vmax, amax) for one axis moving alone, the best-scoring box inside the margined envelope.
    Candidates vmax run up to the no-load speed; each gets the largest amax that fits."""
    direction = jnp.zeros(plant.kinematics.matrix.shape[1]).at[axis].set(1.0)
    top = direction_no_load_speed(plant, direction)
    candidates = np.asarray(top * jnp.arange(1, n_candidates + 1) / n_candidates)
    accel = np.asarray(box_acceleration(plant, direction, candidates, margin))
    best = int(np.argmax(limits_score(candidates, accel, move_length_m)))
    return float(candidates[best]), float(accel[best])


def joint_scale(plant: Plant, group, directions, max_velocity, max_accel, margin, move_length_m,
                n_candidates=100):
    """(velocity scale, acceleration scale) in (0, 1] for a coupled group: the best-scoring pair
    (score summed over the group's axes) such that every straight move the scaled limits allow
    stays within the margin."""
    speed, accel = move_limits(directions, max_velocity, max_accel)
    scales = np.arange(1, n_candidates + 1) / n_candidates
    reachable = box_acceleration(plant, directions, scales[:, None] * speed[None, :], margin)
    accel_scale = np.minimum(1.0, np.min(np.asarray(reachable) / accel[None, :], axis=1))
    axes = list(group)
    scores = limits_score(scales[:, None] * max_velocity[axes], accel_scale[:, None] * max_accel[axes],
                          move_length_m).sum(axis=1)
    best = int(np.argmax(scores))
    return float(scales[best]), float(accel_scale[best])


def trapezoid_limits_from_models(machine, margin=0.8, move_length_m=0.01, truth=False):
    """(max_velocity_m_s, max_accel_m_s2) per axis for a trapezoid planner, from the models.

    Constraint: required current within `margin` of the hard-clipped available current on every
    actuator, over every straight move the limits allow. Each axis first gets its best box moving
    alone; axes sharing actuators (CoreXY x, y) then scale their boxes together, velocities by one
    factor and accelerations by another, until every direction in their plane fits too (a
    diagonal drives one motor at twice the per-axis speed).

    Criterion (see limits_score): the box that moves `move_length_m` fastest, rest to rest.
    The largest box area (move_length_m=None) is the obvious alternative, but with light axes and
    the rotor inertia dominating it picks huge accelerations at a low speed: on the printer it
    makes 10 mm moves 40 to 60% slower than the time criterion (printer, mill).
    Nominal models by default: those are what the planner believes (truth=True: the simulator's)."""
    if not 0.0 < margin <= 1.0:
        raise ValueError(f"margin must be in (0, 1], got {margin}")
    plant = plant_from_machine(machine, truth)
    n_axes = machine.n_axes
    max_velocity, max_accel = np.zeros(n_axes), np.zeros(n_axes)
    for axis in range(n_axes):
        max_velocity[axis], max_accel[axis] = best_single_axis_box(plant, axis, margin, move_length_m)
    for group in coupled_groups(machine.kinematic_params.matrix):
        if len(group) < 2:
            continue
        directions = group_directions(group, n_axes, max_velocity, max_accel)
        speed_scale, accel_scale = joint_scale(plant, group, directions, max_velocity, max_accel,
                                               margin, move_length_m)
        max_velocity[list(group)] *= speed_scale
        max_accel[list(group)] *= accel_scale
    return max_velocity, max_accel
