"""The time-optimal speed profile of one horizon under the hard model alone (TOPP-RA style).

The bound the optimizing planner reports its optimality against, and Adam's warm start.

Work in x = v^2, so that constant path acceleration u within step i is x[i+1] = x[i] + 2 ds u.
At a point with speed v the actuator currents are affine in u (axis acceleration
tangent * u + curvature * v^2), so the feasible u form one interval found in closed form per
actuator: machine_models.envelope.acceleration_interval, within margin * current_scale of the
exact dq bounds. A step is feasible when its u lies in the interval at both of its ends (the
start at x[i] with point i's geometry, the end at x[i+1] with point i + 1's): the setpoints are
sampled all along the step, not only where it begins.

1. Maximum velocity curve: per point the largest x <= speed_limit^2 whose interval is not
   empty and lets the step end short of rest (bisection, all points at once).
2. Backward pass: the largest x[i] from which the next point's controllable set [0, K[i+1]]
   can be reached by braking (a few arrival speeds tried); ends at rest at the last valid point.
3. Forward pass from x[0] = v0^2: the hardest feasible acceleration that stays controllable.

The intervals depend on x nonlinearly (back-EMF, friction, the dq voltage circle, centripetal
demand), so the backward pass checks braking at the step's start and bisects where it fails,
and the forward pass re-evaluates the interval once at the step's end and takes the tighter
value where that keeps the start feasible (exact while driving gets weaker with speed, as the
dq bounds make it).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from machine_models.envelope import acceleration_interval

# Larger than any path acceleration a machine reaches (m/s^2): stands in for an unbounded side
# of an interval so that ds * bound stays finite (0 * inf would be NaN on padding rows).
UNBOUNDED_ACCEL = 1e6
MVC_BISECTIONS = 24
STEP_BISECTIONS = 16
FORCED_BRAKING_KEEPS = 0.25   # of x a step's forced braking must leave
ARRIVAL_FRACTIONS = jnp.array([1.0, 0.8, 0.6, 0.4, 0.2, 0.0])   # of the next point's controllable x


def point_interval(plant, tangent, curvature, bound_scale, speed_squared):
    """(lo, hi) feasible path acceleration at one or more points at speed sqrt(x), finite."""
    speed = jnp.sqrt(jnp.maximum(speed_squared, 0.0))
    lo, hi = acceleration_interval(plant, tangent, speed, bound_scale, curvature)
    return (jnp.clip(lo, -UNBOUNDED_ACCEL, UNBOUNDED_ACCEL), jnp.clip(hi, -UNBOUNDED_ACCEL, UNBOUNDED_ACCEL))


def speed_caps(speed_limit, valid):
    """x caps per point: speed_limit^2 on valid points, 0 on padding and on the last valid
    point (every horizon ends at rest)."""
    index = jnp.arange(speed_limit.shape[0])
    last = jnp.sum(valid) - 1
    cap = jnp.where(valid, jnp.maximum(speed_limit, 0.0) ** 2, 0.0)
    return jnp.where(index == last, 0.0, cap)


def maximum_velocity_curve(plant, tangent, curvature, bound_scale, cap, ds):
    """Largest x in [0, cap] per point where the acceleration interval is not empty and does
    not force braking to (near) rest within the step: on a tight blend the centripetal demand
    can leave only strong braking, and a step forced to end at rest inside the path would stop
    the machine there (x + 2 ds hi >= FORCED_BRAKING_KEEPS x).

    Both fail from some speed upwards (centripetal demand, back-EMF), so bisection finds the
    edge; a point where even rest is infeasible (gravity beyond the motor) gets 0."""
    def feasible(x):
        lo, hi = point_interval(plant, tangent, curvature, bound_scale, x)
        return (lo <= hi) & (x + 2.0 * ds * hi >= FORCED_BRAKING_KEEPS * x)

    def bisect(_, bracket):
        low, high = bracket
        middle = 0.5 * (low + high)
        ok = feasible(middle)
        return jnp.where(ok, middle, low), jnp.where(ok, high, middle)

    low, _ = jax.lax.fori_loop(0, MVC_BISECTIONS, bisect, (jnp.zeros_like(cap), cap))
    return jnp.where(feasible(cap), cap, low)


def controllable_speeds(plant, ds, tangent, curvature, bound_scale, mvc):
    """Largest x (n_points,) per point from which rest at the last valid point stays reachable."""
    step_length = ds[:-1]
    here = (tangent[:-1], curvature[:-1], bound_scale[:-1])
    there = (tangent[1:], curvature[1:], bound_scale[1:])

    def backward(reachable_next, step):
        length, mvc_here, geometry_here, geometry_there = step
        # Arriving below the next point's top can pay where its interval forces acceleration
        # there (lo > 0 at speed on a tight blend): try a few arrival speeds, keep the best.
        arrivals = reachable_next * ARRIVAL_FRACTIONS
        brakes_there, pushes_there = point_interval(plant, *(g[None] for g in geometry_there), arrivals)
        departures = jnp.where(brakes_there <= pushes_there, arrivals - 2.0 * length * brakes_there, -1.0)
        best = jnp.argmax(jnp.minimum(departures, mvc_here))
        arrival, brake_there = arrivals[best], brakes_there[best]
        first = jnp.clip(arrival - 2.0 * length * brake_there, 0.0, mvc_here)

        def brakes_in_time(x):
            lo, _ = point_interval(plant, *geometry_here, x)
            return lo * 2.0 * length <= arrival - x

        def bisect(_, bracket):
            low, high = bracket
            middle = 0.5 * (low + high)
            ok = brakes_in_time(middle)
            return jnp.where(ok, middle, low), jnp.where(ok, high, middle)

        # Usually braking from `first` works here too; where it does not (braking weaker at
        # speed, or a blend whose interval turns positive at speed) bisect for the edge.
        reachable = jax.lax.cond(
            brakes_in_time(first), lambda: first,
            lambda: jax.lax.fori_loop(0, STEP_BISECTIONS, bisect, (jnp.zeros_like(first), first))[0])
        reachable = jnp.where(length > 0, reachable, jnp.minimum(reachable_next, mvc_here))
        return reachable, reachable

    _, controllable_head = jax.lax.scan(backward, mvc[-1], (step_length, mvc[:-1], here, there),
                                        reverse=True)
    return jnp.concatenate([controllable_head, mvc[-1:]])


def time_optimal_speeds(plant, ds, tangent, curvature, speed_limit, current_scale, valid, v0, margin):
    """Path speeds (n_points,) m/s: the fastest profile the hard model allows, from v0 at point 0
    to rest at the last valid point, 0 on padding. Pure JAX, fixed shapes: jit it once."""
    bound_scale = margin * current_scale
    cap = speed_caps(speed_limit, valid)
    mvc = maximum_velocity_curve(plant, tangent, curvature, bound_scale, cap, ds)
    controllable = controllable_speeds(plant, ds, tangent, curvature, bound_scale, mvc)
    step_length = ds[:-1]
    here = (tangent[:-1], curvature[:-1], bound_scale[:-1])
    there = (tangent[1:], curvature[1:], bound_scale[1:])

    def forward(x, step):
        length, reachable_next, geometry_here, geometry_there = step
        brake_here, push_here = point_interval(plant, *geometry_here, x)
        safe_length = jnp.where(length > 0, length, 1.0)
        accel = jnp.minimum(push_here, (reachable_next - x) / (2.0 * safe_length))
        _, push_there = point_interval(plant, *geometry_there, jnp.maximum(x + 2.0 * length * accel, 0.0))
        # The end's limit only where it keeps the start feasible and the step short of rest:
        # on a coarse blend it can ask for more braking than the step has speed.
        corrected = jnp.minimum(accel, push_there)
        keep = (corrected >= brake_here) & (x + 2.0 * length * corrected > 0.0)
        accel = jnp.where(keep, corrected, accel)
        x_next = jnp.clip(x + 2.0 * length * accel, 0.0, reachable_next)
        x_next = jnp.where(length > 0, x_next, jnp.minimum(x, reachable_next))
        return x_next, x_next

    x0 = jnp.asarray(v0, dtype=ds.dtype) ** 2
    _, x_tail = jax.lax.scan(forward, x0, (step_length, controllable[1:], here, there))
    x = jnp.concatenate([x0[None], x_tail])
    return jnp.where(valid, jnp.sqrt(x), 0.0)


def path_time(ds, speeds, valid):
    """Time (s) to traverse the valid steps at these point speeds, constant acceleration per
    step: sum 2 ds / (v[i] + v[i+1]); inf if a step of length > 0 would be taken at rest."""
    length = jnp.where(valid[:-1] & valid[1:], ds[:-1], 0.0)
    mean_speed = 0.5 * (speeds[:-1] + speeds[1:])
    moving = mean_speed > 0
    step_time = jnp.where(moving, length / jnp.where(moving, mean_speed, 1.0),
                          jnp.where(length > 0, jnp.inf, 0.0))
    return jnp.sum(step_time)
