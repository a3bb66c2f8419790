"""The time-optimal speed profile of one horizon under the hard model alone (TOPP-RA style).

The bound the optimizing planner reports its optimality against, and Adam's warm start.

Work in x = v^2, so that constant path acceleration u within step i is x[i+1] = x[i] + 2 ds u.
At a point with speed v the actuator currents are affine in u (axis acceleration
tangent * u + curvature * v^2), so the feasible u form one interval found in closed form per
actuator: machine_models.envelope.acceleration_interval, within margin * current_scale of the
exact dq bounds. A step is feasible when its u lies in the interval at its start (x[i], point
i's geometry), its middle ((x[i] + x[i+1]) / 2, the geometry averaged, as the hard check
solver.step_use judges it) and its end (x[i+1], point i + 1's geometry arriving on the step's
own piece, grid.py): the setpoints are sampled all along the step, and on a tight blend at speed
the bounds move within it.

1. Maximum velocity curve: per point the largest x <= speed_limit^2 whose interval is not
   empty on either side of the point and lets the step end short of rest (bisection, all
   points at once).
2. Backward pass: the largest x[i] from which some arrival at the next point (a few fractions
   of its controllable x tried at once) makes the whole step feasible; ends at rest at the
   last valid point.
3. Forward pass from x[0] = v0^2: the fastest arrival that keeps the whole step feasible and
   stays controllable.

The intervals depend on x nonlinearly (back-EMF, friction, the dq voltage circle, centripetal
demand), so neither pass is closed form: each tries its first guess (the end braking hardest;
the start accelerating hardest), and where that breaks the step searches a batch of fractions
of it at once and bisects the fastest feasible towards the next above it. The profile is then
feasible at every step's ends and middle by construction (the repair in solver.py only guards
it). Judged at the grid points alone (as the seed's cost does, and these passes did before), a
blend's end at speed asked up to 13x the available current between them.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from machine_models.envelope import acceleration_interval

# Larger than any path acceleration a machine reaches (m/s^2): stands in for an unbounded side
# of an interval so that ds * bound stays finite (0 * inf would be NaN on padding rows).
UNBOUNDED_ACCEL = 1e6
MVC_BISECTIONS = 24
FORCED_BRAKING_KEEPS = 0.25   # of x a step's forced braking must leave
ARRIVAL_FRACTIONS = jnp.array([1.0, 0.9, 0.8, 0.65, 0.5, 0.3, 0.15, 0.0])   # of the next point's controllable x
# Where a step's first guess is infeasible, these fractions of it are tried at once (one
# batched evaluation) and the fastest feasible is bisected towards the next above it.
SEARCH_FRACTIONS = jnp.array([1.0, 0.99, 0.98, 0.96, 0.94, 0.92, 0.9, 0.87, 0.84, 0.8, 0.75, 0.7, 0.6,
                              0.45, 0.25, 0.0])
SEARCH_BISECTIONS = 3
# Rounding at an interval's edge is not a violation: a step built to brake exactly at an edge
# recomputes its acceleration as (y - x) / 2 ds, off by about 1e-5 relative in float32.
ACCEL_SLACK = 1e-4   # relative (and m/s^2 near 0)


class Geometry(NamedTuple):
    """A grid's geometry as the passes and the hard check judge it (grid.PathGrid's fields)."""
    tangent: jax.Array             # (n, n_axes) leaving each point
    curvature: jax.Array
    arriving_tangent: jax.Array    # (n, n_axes) arriving at each point
    arriving_curvature: jax.Array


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


def maximum_velocity_curve(plant, geometry: Geometry, bound_scale, cap, ds):
    """Largest x in [0, cap] per point where the acceleration interval is not empty on either
    side of the point and does not force braking to (near) rest within the step: on a tight
    blend the centripetal demand can leave only strong braking, and a step forced to end at rest
    inside the path would stop the machine there (x + 2 ds hi >= FORCED_BRAKING_KEEPS x).

    Both fail from some speed upwards (centripetal demand, back-EMF), so bisection finds the
    edge; a point where even rest is infeasible (gravity beyond the motor) gets 0."""
    def feasible(x):
        lo, hi = point_interval(plant, geometry.tangent, geometry.curvature, bound_scale, x)
        lo_in, hi_in = point_interval(plant, geometry.arriving_tangent, geometry.arriving_curvature, bound_scale, x)
        return (lo <= hi) & (lo_in <= hi_in) & (x + 2.0 * ds * hi >= FORCED_BRAKING_KEEPS * x)

    def bisect(_, bracket):
        low, high = bracket
        middle = 0.5 * (low + high)
        ok = feasible(middle)
        return jnp.where(ok, middle, low), jnp.where(ok, high, middle)

    low, _ = jax.lax.fori_loop(0, MVC_BISECTIONS, bisect, (jnp.zeros_like(cap), cap))
    return jnp.where(feasible(cap), cap, low)


def step_geometry(geometry: Geometry, bound_scale):
    """(here, middle, there) geometry of every step (n - 1 rows each): its start point leaving
    on the step's piece, its middle (both ends' tangent and curvature averaged, the smaller
    effort scale; the one definition, which the hard check takes too: solver.middle_currents),
    its end point arriving on the step's piece."""
    here = (geometry.tangent[:-1], geometry.curvature[:-1], bound_scale[:-1])
    there = (geometry.arriving_tangent[1:], geometry.arriving_curvature[1:], bound_scale[1:])
    middle = (0.5 * (here[0] + there[0]), 0.5 * (here[1] + there[1]), jnp.minimum(here[2], there[2]))
    return here, middle, there


def _within(u, interval):
    lo, hi = interval
    return (u >= lo - ACCEL_SLACK * (1.0 + jnp.abs(lo))) & (u <= hi + ACCEL_SLACK * (1.0 + jnp.abs(hi)))


def step_feasible(plant, length, middle, x, here_interval, y, there_interval):
    """Whether a step from x to y (both v^2; y may be an array of candidates) keeps its constant
    path acceleration within the feasible interval at its start, its middle (x + y) / 2 and
    its end. The setpoints are sampled all along a step: feasible at one end is not enough
    where the bounds move within it (the end of a tight blend at speed)."""
    u = (y - x) / (2.0 * length)
    middle_interval = point_interval(plant, *middle, 0.5 * (x + y))
    return _within(u, here_interval) & _within(u, middle_interval) & _within(u, there_interval)


def controllable_speeds(plant, ds, geometry: Geometry, bound_scale, mvc):
    """Largest x (n_points,) per point from which rest at the last valid point stays reachable,
    each step feasible at its start, middle and end (step_feasible) for one of a few arrival
    speeds at the next point."""
    step_length = ds[:-1]
    here, middle, there = step_geometry(geometry, bound_scale)

    def backward(reachable_next, step):
        length, mvc_here, geometry_here, geometry_middle, geometry_there = step
        safe_length = jnp.where(length > 0, length, 1.0)
        arrivals = reachable_next * ARRIVAL_FRACTIONS
        there_interval = point_interval(plant, *geometry_there, arrivals)
        brakes_there, pushes_there = there_interval

        def feasible(x):
            """Per departure x (any shape): whether some arrival makes the step feasible."""
            here_interval = point_interval(plant, *geometry_here, x[..., None])
            return jnp.any(step_feasible(plant, safe_length, geometry_middle, x[..., None], here_interval,
                                         arrivals, there_interval), axis=-1)

        # The most any arrival allows when the end brakes its hardest: an upper bound of the
        # controllable x, usually feasible as it is; else the fastest feasible of a few
        # fractions of it (rest, with arrival 0, is feasible wherever the machine can hold
        # still), bisected towards the fraction above.
        departures = jnp.where(brakes_there <= pushes_there, arrivals - 2.0 * length * brakes_there, -1.0)
        first = jnp.clip(jnp.max(departures), 0.0, mvc_here)
        reachable = jax.lax.cond(feasible(first), lambda: first,
                                 lambda: fastest_feasible(feasible, first * SEARCH_FRACTIONS))
        reachable = jnp.where(length > 0, reachable, jnp.minimum(reachable_next, mvc_here))
        return reachable, reachable

    _, controllable_head = jax.lax.scan(backward, mvc[-1], (step_length, mvc[:-1], here, middle, there),
                                        reverse=True)
    return jnp.concatenate([controllable_head, mvc[-1:]])


def fastest_feasible(feasible, candidates):
    """The largest feasible of the candidates (x or v^2 values, any order; feasible maps an
    array to a boolean array), bisected SEARCH_BISECTIONS times towards the nearest infeasible
    candidate above it; -1 where none is feasible."""
    ok = feasible(candidates)
    low = jnp.max(jnp.where(ok, candidates, -1.0))
    above = jnp.min(jnp.where(candidates > low, candidates, jnp.inf))
    high = jnp.where(jnp.isfinite(above) & (low >= 0), above, low)

    def bisect(_, bracket):
        lower, upper = bracket
        middle = 0.5 * (lower + upper)
        good = feasible(middle)
        return jnp.where(good, middle, lower), jnp.where(good, upper, middle)

    return jax.lax.fori_loop(0, SEARCH_BISECTIONS, bisect, (low, high))[0]


def time_optimal_speeds(plant, ds, geometry: Geometry, speed_limit, current_scale, valid, v0, margin):
    """Path speeds (n_points,) m/s: the fastest profile the hard model allows, from v0 at point 0
    to rest at the last valid point, 0 on padding. Pure JAX, fixed shapes: jit it once."""
    bound_scale = margin * current_scale
    cap = speed_caps(speed_limit, valid)
    mvc = maximum_velocity_curve(plant, geometry, bound_scale, cap, ds)
    controllable = controllable_speeds(plant, ds, geometry, bound_scale, mvc)
    step_length = ds[:-1]
    here, middle, there = step_geometry(geometry, bound_scale)

    def forward(x, step):
        length, reachable_next, geometry_here, geometry_middle, geometry_there = step
        safe_length = jnp.where(length > 0, length, 1.0)
        here_interval = point_interval(plant, *geometry_here, x)
        brake_here, push_here = here_interval
        top = jnp.clip(x + 2.0 * length * push_here, 0.0, reachable_next)
        bottom = jnp.clip(x + 2.0 * length * brake_here, 0.0, top)

        def feasible(y):
            there_interval = point_interval(plant, *geometry_there, y)
            return step_feasible(plant, safe_length, geometry_middle, x, here_interval, y, there_interval)

        # The fastest arrival that keeps the whole step feasible: the top the start allows
        # where that is feasible (most steps: one evaluation), else the fastest feasible among
        # fractions of the range the start allows and the arrivals the backward pass verified
        # this point's x with. None feasible (a step the model cannot take at any speed): the
        # top.
        def search():
            candidates = jnp.concatenate([bottom + (top - bottom) * SEARCH_FRACTIONS,
                                          jnp.minimum(reachable_next * ARRIVAL_FRACTIONS, top)])
            best = fastest_feasible(feasible, candidates)
            return jnp.where(best >= 0, best, top)

        x_next = jax.lax.cond(feasible(top), lambda: top, search)
        x_next = jnp.where(length > 0, x_next, jnp.minimum(x, reachable_next))
        return x_next, x_next

    x0 = jnp.asarray(v0, dtype=ds.dtype) ** 2
    _, x_tail = jax.lax.scan(forward, x0, (step_length, controllable[1:], here, middle, there))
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
