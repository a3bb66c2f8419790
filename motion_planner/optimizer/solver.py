"""The optimizing planner's numerical core: path speeds along one horizon, by Adam (seed 5.6.1).

Per iteration, for the speeds V at the grid points (seed 5.6.1.1 - 5.6.1.5, corrected):
- dt per step from the kinematic equation dt = 2 ds / (v[i] + v[i+1]), soft-clamped (in log
  space, so it stays positive) into [dt_min_s, dt_max_s]; path acceleration (v[i+1] - v[i]) / dt;
- axis velocity tangent * v and acceleration tangent * a + curvature * v^2 at both ends and the
  middle of every step (the setpoints are sampled all along it), each end with the geometry of
  the step's own piece (grid.py); required currents through the shared inverse model; dI/dt by
  numerical difference of the currents over one setpoint interval of time (didt_interval_s), as
  the drivers see it, not over a grid step (often far shorter);
- available current from the smooth dq bounds (machine_models.motor.smooth_dq_current_bounds),
  available dI/dt from the back-EMF-aware dq_current_rate_bounds, both times margin and the
  point's effort scalar (current_scale, didt_scale);
- cost = time / time_scale + weighted means of softplus-blended, normalised violations (the
  seed's soft_err_over, violations in units of the current limit and of V / L).

Parametrisation: v = speed_limit * sigmoid(theta) at the free points, so feed limits and stops
(speed_limit 0) hold by construction; point 0 is v0 (continuity with what was already sent),
the last valid point and padding are at rest. All iterations run inside one jax.lax.scan of one
jit-compiled program, compiled once per (n_points, n_axes, n_actuators); the plant, margin,
grid and numeric settings are arguments, so a new model or a new horizon never recompiles.

The best iterate (lowest cost) is returned, judged against the hard dq bounds; speeds are
always finite (a non-finite solve returns rest after v0, and says so).
"""
from __future__ import annotations

import math
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

import machine_models
from machine_models import kinematics
from machine_models.inverse_model import Plant, required_currents
from machine_models.params import AxisParams, KinematicParams, MotorParams
from machine_models.motor import (apply_margin, current_use, dq_current_bounds, dq_current_rate_bounds,
                                  smooth_dq_current_bounds, soft_clip)
from motion_planner.optimizer import program_cache
from motion_planner.optimizer.grid import PathGrid
from motion_planner.optimizer.reference import Geometry, step_geometry, time_optimal_speeds
from motion_planner.optimizer.settings import SolverKnobs, SolverSettings

LOGIT_EDGE = 1e-3     # warm starts are held within [LOGIT_EDGE, 1 - LOGIT_EDGE] of the speed limit
# Adam's speeds never reach the limit (sigmoid < 1; from the edge its steps move a logit by about
# learning_rate each): a point Adam left within this fraction of its speed limit is taken at the
# limit (at_speed_limit), else every cruise at the feed would run 0.1% slow.
AT_LIMIT_FRACTION = 2 * LOGIT_EDGE
DT_SOFTNESS = 0.05    # width of the dt clamp's corners, in ln units (5%)
# Repair of a reference that breaks the hard model at some steps (repaired_reference): passes
# at most, the least cut of the speed limit there (a fraction of the profile's speed), the use
# a cut aims at, and what counts as broken (use above 1 + this).
REPAIRS, REPAIR_FACTOR, REPAIR_AIM, REPAIR_TOLERANCE = 6, 0.85, 0.97, 0.01
PROJECTIONS = 8   # most rounds of lowering Adam's speeds onto the warm start where a step breaks the model


class Horizon(NamedTuple):
    """The PathGrid fields the solver reads, as device arrays (a pytree)."""
    ds: jax.Array
    tangent: jax.Array
    curvature: jax.Array
    arriving_tangent: jax.Array
    arriving_curvature: jax.Array
    speed_limit: jax.Array
    current_scale: jax.Array
    didt_scale: jax.Array
    valid: jax.Array

    @property
    def geometry(self) -> Geometry:
        return Geometry(self.tangent, self.curvature, self.arriving_tangent, self.arriving_curvature)


program_cache.register(Horizon, SolverKnobs, Plant, MotorParams, AxisParams, KinematicParams)

# The packages a solver's trace runs through (its kept lowering is traced again when they change).
TRACED_SOURCES = [os.path.dirname(machine_models.__file__), os.path.dirname(os.path.abspath(__file__))]


class StepCurrents(NamedTuple):
    dt: jax.Array            # (n - 1,) s, 0 on masked steps
    mask: jax.Array          # (n - 1,) step joins two valid points and has length
    start: jax.Array         # (n - 1, n_actuators) A required at the step's start
    end: jax.Array           # (n - 1, n_actuators) A required at its end
    rotor_start: jax.Array   # (n - 1, n_actuators) rad/s
    rotor_end: jax.Array


class SolveResult(NamedTuple):
    v: np.ndarray            # (n_points,) m/s, always finite
    cost: float              # cost of v
    costs: np.ndarray        # (iterations,) cost before each Adam step
    ok: bool                 # finite and converged and within_limits
    finite: bool
    converged: bool
    within_limits: bool      # currents within (1 + tolerance) x margin x scale x hard bound, dI/dt too or no worse than the warm start's
    current_use: float       # peak required / (margin x current_scale x hard available)
    didt_use: float          # peak required / (margin x didt_scale x available) dI/dt
    time_s: float            # time of v over the horizon


def free_points(horizon: Horizon):
    """Points whose speed the solver chooses: valid, not point 0, not the last valid one."""
    index = jnp.arange(horizon.ds.shape[0])
    last = jnp.sum(horizon.valid) - 1
    return horizon.valid & (index > 0) & (index < last) & (horizon.speed_limit > 0)


def speeds_from_logits(theta, horizon: Horizon, v0):
    v = jnp.maximum(horizon.speed_limit, 0.0) * jax.nn.sigmoid(theta)
    v = jnp.where(free_points(horizon), v, 0.0)
    return v.at[0].set(jnp.where(horizon.valid[0], v0, 0.0))


def at_speed_limit(v, horizon: Horizon, plant: Plant, margin, knobs: SolverKnobs):
    """v with the free points within AT_LIMIT_FRACTION of their speed limit set to it, except
    where that breaks a step beside the point under the hard model (there v stands)."""
    near = free_points(horizon) & (v >= (1.0 - AT_LIMIT_FRACTION) * horizon.speed_limit)
    raised = jnp.where(near, horizon.speed_limit, v)
    bad = step_use(raised, horizon, plant, margin, knobs) > 1.0
    beside = jnp.concatenate([bad, jnp.zeros(1, bool)]) | jnp.concatenate([jnp.zeros(1, bool), bad])
    return jnp.where(beside, v, raised)


def logits_from_speeds(v, horizon: Horizon):
    limit = jnp.where(horizon.speed_limit > 0, horizon.speed_limit, 1.0)
    fraction = jnp.clip(jnp.nan_to_num(v) / limit, LOGIT_EDGE, 1.0 - LOGIT_EDGE)
    return jnp.log(fraction) - jnp.log1p(-fraction)


def step_currents(v, horizon: Horizon, plant: Plant, knobs: SolverKnobs) -> StepCurrents:
    """Durations and the currents required at both ends of every step (seed 5.6.1.1 - 5.6.1.2)."""
    v_start, v_end = v[:-1], v[1:]
    mask = horizon.valid[:-1] & horizon.valid[1:] & (horizon.ds[:-1] > 0)
    length = jnp.where(mask, horizon.ds[:-1], 1.0)
    mean_speed = jnp.maximum(0.5 * (v_start + v_end), 1e-12)
    log_dt = soft_clip(jnp.log(length) - jnp.log(mean_speed), jnp.log(knobs.dt_min_s),
                       jnp.log(knobs.dt_max_s), DT_SOFTNESS)
    dt = jnp.where(mask, jnp.exp(log_dt), 0.0)
    accel = jnp.where(mask, (v_end - v_start) / jnp.where(mask, dt, 1.0), 0.0)[:, None]
    # Both ends on the step's own piece, as the reference judges them (step_geometry).
    (tangent_start, curvature_start, _), _, (tangent_end, curvature_end, _) = step_geometry(
        horizon.geometry, horizon.current_scale)
    velocity_start = tangent_start * v_start[:, None]
    velocity_end = tangent_end * v_end[:, None]
    accel_start = tangent_start * accel + curvature_start * (v_start ** 2)[:, None]
    accel_end = tangent_end * accel + curvature_end * (v_end ** 2)[:, None]
    return StepCurrents(
        dt=dt, mask=mask,
        start=required_currents(plant, velocity_start, accel_start),
        end=required_currents(plant, velocity_end, accel_end),
        rotor_start=kinematics.inverse_kinematics(plant.kinematics, velocity_start),
        rotor_end=kinematics.inverse_kinematics(plant.kinematics, velocity_end))


def point_currents(currents: StepCurrents):
    """(n, n_actuators) A required at every point: where its step starts, or, on the last valid
    point, where the step before it ends."""
    zero = jnp.zeros_like(currents.start[:1])
    starts = jnp.concatenate([currents.start, zero])
    ends = jnp.concatenate([zero, currents.end])
    has_step = jnp.concatenate([currents.mask, jnp.zeros(1, bool)])
    return jnp.where(has_step[:, None], starts, ends)


def current_rates(currents: StepCurrents, plant: Plant, horizon: Horizon, margin, interval_s):
    """(required dI/dt, lower, upper, mask), each (n - 1, n_actuators): from the start of every
    step, the change of the required current over the next interval_s of time (the current
    taken linear in time between points) divided by it, against the margined, scaled dq rate
    bounds there. interval_s is the setpoint interval: the drivers are asked for a new current
    once per sample, so a grid step far shorter than that is no faster change, while several
    such steps in a row add up within one sample."""
    n = currents.dt.shape[0] + 1
    t = jnp.concatenate([jnp.zeros(1, currents.dt.dtype), jnp.cumsum(currents.dt)])   # flat past the last valid point
    current = point_currents(currents)
    target = jnp.minimum(t[:-1] + interval_s, t[-1])
    j = jnp.clip(jnp.searchsorted(t, target, side="left") - 1, 0, n - 2)   # t[j] < target <= t[j + 1]
    span = t[j + 1] - t[j]
    weight = jnp.where(span > 0, (target - t[j]) / jnp.where(span > 0, span, 1.0), 0.0)[:, None]
    later = (1.0 - weight) * current[j] + weight * current[j + 1]
    window = target - t[:-1]
    mask = currents.mask & (window > 0)
    rate = (later - current[:-1]) / jnp.where(mask, window, 1.0)[:, None]
    lower, upper = dq_current_rate_bounds(plant.motors, currents.rotor_start, currents.start)
    lower, upper = apply_margin(lower, upper, (margin * horizon.didt_scale[:-1])[:, None])
    return rate, lower, upper, mask[:, None]


def _masked_mean(values, mask):
    mask = jnp.broadcast_to(mask, values.shape)
    return jnp.sum(jnp.where(mask, values, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def _soft_excess(value, lower, upper, norm, blend):
    """The seed's soft_err_over_under, summed: softplus-blended overshoot beyond either bound,
    in units of norm."""
    over = (value - upper) / norm
    under = (lower - value) / norm
    return blend * (jax.nn.softplus(over / blend) + jax.nn.softplus(under / blend))


def cost(theta, horizon: Horizon, v0, plant: Plant, margin, knobs: SolverKnobs, time_scale,
         saturation="softplus"):
    """Scalar cost of the speeds sigmoid(theta) (seed 5.6.1.4)."""
    v = speeds_from_logits(theta, horizon, v0)
    currents = step_currents(v, horizon, plant, knobs)
    motors = plant.motors
    scale = margin * horizon.current_scale
    limit = motors.current_limit_a
    current_terms = []
    # Each end at its own rotor speeds: where the e column's de/ds steps, a point's extruder
    # speed differs between the step arriving there and the step leaving it.
    for required, rotor, rows in ((currents.start, currents.rotor_start, slice(None, -1)),
                                  (currents.end, currents.rotor_end, slice(1, None))):
        lower, upper = smooth_dq_current_bounds(motors, rotor, scale[rows, None], saturation, knobs.bound_width_a)
        current_terms.append(_masked_mean(_soft_excess(required, lower, upper, limit, knobs.violation_blend),
                                          currents.mask[:, None]))
    # The middle of every step too, as the hard check judges it (step_use).
    required, rotor, middle_scale = middle_currents(v, currents, horizon, plant, margin)
    lower, upper = smooth_dq_current_bounds(motors, rotor, middle_scale[:, None],
                                            saturation, knobs.bound_width_a)
    current_terms.append(_masked_mean(_soft_excess(required, lower, upper, limit, knobs.violation_blend),
                                      currents.mask[:, None]))
    rate, rate_lower, rate_upper, rate_mask = current_rates(currents, plant, horizon, margin,
                                                             knobs.didt_interval_s)
    standstill_rate = motors.supply_voltage_v / motors.inductance_h
    rate_term = _masked_mean(_soft_excess(rate, rate_lower, rate_upper, standstill_rate, knobs.violation_blend),
                             rate_mask)
    travel = jnp.sum(currents.dt) / time_scale
    return travel + knobs.current_weight * sum(current_terms) / len(current_terms) + knobs.didt_weight * rate_term


def hard_use(v, horizon: Horizon, plant: Plant, margin, knobs: SolverKnobs):
    """(peak current use, peak dI/dt use) of speeds v against margin x scale x the hard dq
    bounds: the current at both ends and the middle of every step (step_use), dI/dt over the
    setpoint interval."""
    return jnp.max(step_use(v, horizon, plant, margin, knobs)), rate_use_of(v, horizon, plant, margin, knobs)


def rate_use_of(v, horizon: Horizon, plant: Plant, margin, knobs: SolverKnobs):
    """Peak dI/dt use of speeds v over the setpoint interval (hard_use's second figure)."""
    currents = step_currents(v, horizon, plant, knobs)
    rate, lower, upper, mask = current_rates(currents, plant, horizon, margin, knobs.didt_interval_s)
    return jnp.max(jnp.where(mask, current_use(rate, lower, upper), 0.0))


def _end_use(currents: StepCurrents, plant: Plant, scale):
    """(n - 1,) worst current use at either end of every step, any actuator, against scale x
    the hard dq bounds (scale per point: margin x current_scale)."""
    worst = jnp.zeros(currents.dt.shape)
    for required, rotor, rows in ((currents.start, currents.rotor_start, slice(None, -1)),
                                  (currents.end, currents.rotor_end, slice(1, None))):
        lower, upper = dq_current_bounds(plant.motors, rotor, margin=scale[rows, None])
        worst = jnp.maximum(worst, jnp.max(current_use(required, lower, upper), axis=1))
    return worst


@jax.jit
def step_use(v, horizon: Horizon, plant: Plant, margin, knobs: SolverKnobs):
    """(n - 1,) worst current use of every step (its ends and its middle, any actuator) against
    margin x scale x the hard dq bounds; 0 on masked steps. What the planner repairs a profile
    by: the setpoints are sampled all along a step, and within it the speed, and so the bound,
    moves (the middle is where a step that is feasible at both ends is most often not)."""
    currents = step_currents(v, horizon, plant, knobs)
    scale = margin * horizon.current_scale
    worst = _end_use(currents, plant, scale)
    required, rotor, middle_scale = middle_currents(v, currents, horizon, plant, margin)
    lower, upper = dq_current_bounds(plant.motors, rotor, margin=middle_scale[:, None])
    worst = jnp.maximum(worst, jnp.max(current_use(required, lower, upper), axis=1))
    return jnp.where(currents.mask, worst, 0.0)


def middle_currents(v, currents: StepCurrents, horizon: Horizon, plant: Plant, margin):
    """(required current, rotor speed, bound scale), the first two (n - 1, n_actuators), in the
    middle of every step: the speed where half the step's v^2 change is done, the geometry and
    scale of reference.step_geometry (the passes judge the same middle)."""
    v_mid = jnp.sqrt(0.5 * (v[:-1] ** 2 + v[1:] ** 2))
    accel = jnp.where(currents.mask, (v[1:] - v[:-1]) / jnp.where(currents.mask, currents.dt, 1.0), 0.0)
    _, (tangent, curvature, scale), _ = step_geometry(horizon.geometry, margin * horizon.current_scale)
    velocity = tangent * v_mid[:, None]
    required = required_currents(plant, velocity, tangent * accel[:, None] + curvature * (v_mid ** 2)[:, None])
    return required, kinematics.inverse_kinematics(plant.kinematics, velocity), scale


def time_scale_of(horizon: Horizon):
    """Normaliser of the time term: the horizon at its top speed limit (finite, > 0)."""
    length = jnp.sum(jnp.where(horizon.valid[:-1] & horizon.valid[1:], horizon.ds[:-1], 0.0))
    return jnp.maximum(length / jnp.maximum(jnp.max(horizon.speed_limit), 1e-6), 1e-6)


def repaired_reference(horizon: Horizon, v0, plant: Plant, margin, knobs: SolverKnobs, rounds):
    """(speeds, speed limits, still broken) of the time-optimal reference (reference.py),
    repaired where it breaks the hard model, all in one compiled loop.

    The reachability passes judge every step at its ends and middle as step_use does, but they
    search a few candidates per step and fall back to the start's limit where none is feasible;
    so this guards them: where a step still asks more than the motors give (beyond
    REPAIR_TOLERANCE), the speed limit at both its ends is cut below what the profile had there
    and the passes run again, at most `rounds` passes in all (1: the plain reference). The
    cut follows the excess: where the demand grows with v^2 (centripetal, or braking over a
    fixed step), a use u asks for v / sqrt(u), and REPAIR_FACTOR at least, so a horizon is
    repaired in one or two passes. Point 0 is never cut: it is where the committed plan is."""
    def reference(limit):
        return time_optimal_speeds(plant, horizon.ds, horizon.geometry, limit,
                                   horizon.current_scale, horizon.valid, v0, margin)

    def use_of(v, limit):
        return step_use(v, horizon._replace(speed_limit=limit), plant, margin, knobs)

    def repair(state):
        done, limit, v, use = state
        bad = use > 1.0 + REPAIR_TOLERANCE
        step_cut = jnp.where(bad, jnp.minimum(REPAIR_FACTOR, REPAIR_AIM / jnp.sqrt(jnp.maximum(use, 1.0))), 1.0)
        cut = jnp.minimum(jnp.concatenate([step_cut, jnp.ones(1)]), jnp.concatenate([jnp.ones(1), step_cut]))
        cut = cut.at[0].set(1.0)
        limit = jnp.where(cut < 1.0, jnp.minimum(limit, cut * v), limit)
        v = reference(limit)
        return done + 1, limit, v, use_of(v, limit)

    v = reference(horizon.speed_limit)
    state = (jnp.asarray(1), horizon.speed_limit, v, use_of(v, horizon.speed_limit))
    broken = lambda use: jnp.any(use > 1.0 + REPAIR_TOLERANCE)
    _, limit, v, use = jax.lax.while_loop(lambda s: (s[0] < rounds) & broken(s[3]), repair, state)
    return v, limit, broken(use)


def adam_solve(horizon: Horizon, v0, plant: Plant, margin, v_init, knobs: SolverKnobs,
               iterations: int, saturation: str):
    """(v, cost, costs, current use, dI/dt use, the warm start's dI/dt use) after `iterations`
    Adam steps from v_init."""
    time_scale = time_scale_of(horizon)

    def loss(theta):
        return cost(theta, horizon, v0, plant, margin, knobs, time_scale, saturation)

    optimizer = optax.adam(knobs.learning_rate)
    value_and_grad = jax.value_and_grad(loss)

    def step(carry, _):
        theta, state, best_theta, best_cost = carry
        value, grad = value_and_grad(theta)
        better = value < best_cost          # False for NaN: a NaN iterate is never kept
        best_theta = jnp.where(better, theta, best_theta)
        best_cost = jnp.where(better, value, best_cost)
        updates, state = optimizer.update(jnp.nan_to_num(grad, nan=0.0, posinf=0.0, neginf=0.0), state)
        return (optax.apply_updates(theta, updates), state, best_theta, best_cost), value

    theta0 = logits_from_speeds(v_init, horizon)
    carry = (theta0, optimizer.init(theta0), theta0, jnp.asarray(jnp.inf, theta0.dtype))
    (theta, _, best_theta, best_cost), costs = jax.lax.scan(step, carry, None, length=iterations)
    last_cost = loss(theta)
    better = last_cost < best_cost
    best_theta = jnp.where(better, theta, best_theta)
    best_cost = jnp.where(better, last_cost, best_cost)
    v = at_speed_limit(speeds_from_logits(best_theta, horizon, v0), horizon, plant, margin, knobs)
    v, broken = project_onto(v, v_init, horizon, plant, margin, knobs)
    # Still broken (lowering onto the warm start is stuck where Adam's slower end is already
    # below it): the fastest feasible profile under Adam's speeds, by the reference's passes.
    v = jax.lax.cond(broken,
                     lambda: time_optimal_speeds(plant, horizon.ds, horizon.geometry,
                                                 jnp.minimum(horizon.speed_limit, v), horizon.current_scale,
                                                 horizon.valid, v0, margin),
                     lambda: v)
    use, rate_use = hard_use(v, horizon, plant, margin, knobs)
    return v, best_cost, costs, use, rate_use, rate_use_of(v_init, horizon, plant, margin, knobs)


def project_onto(v, v_safe, horizon: Horizon, plant: Plant, margin, knobs: SolverKnobs):
    """Adam's speeds with the points of every step that breaks the hard model (step_use: the
    soft cost lets a violation of about its blend width through, and Adam's last steps
    oscillate about the bound) lowered onto the warm start's speeds there, v_safe (the
    reference, hard-model feasible). A lowered point can break the step beside it, so rounds
    repeat, PROJECTIONS at most, until no step breaks. Everywhere else Adam's speeds stand.
    Returns (speeds, whether a step still breaks)."""
    def broken(v):
        return step_use(v, horizon, plant, margin, knobs) > 1.0

    def lower(state):
        rounds, v, bad = state
        points = jnp.concatenate([bad, jnp.zeros(1, bool)]) | jnp.concatenate([jnp.zeros(1, bool), bad])
        v = jnp.where(points.at[0].set(False), jnp.minimum(v, v_safe), v)
        return rounds + 1, v, broken(v)

    state = (jnp.asarray(0), v, broken(v))
    _, v, bad = jax.lax.while_loop(lambda s: (s[0] < PROJECTIONS) & jnp.any(s[2]), lower, state)
    return v, jnp.any(bad)


class Solver:
    """One compiled solver for horizons of n_points on a machine of n_axes and n_actuators.

    Compiles both programs (reference and Adam) at construction; compile_s says how long that
    took. Every call afterwards reuses them whatever the plant, margin, grid or numeric settings."""

    def __init__(self, settings: SolverSettings, n_points: int, n_axes: int, n_actuators: int | None = None):
        if n_points < 3:
            raise ValueError(f"n_points must be at least 3, got {n_points}")
        self.settings = settings
        self.n_points, self.n_axes = int(n_points), int(n_axes)
        self.n_actuators = self.n_axes if n_actuators is None else int(n_actuators)
        self.trace_count = 0
        self._dtype = jnp.zeros(()).dtype
        self._knobs = jax.tree.map(self._scalar, settings.knobs())
        self._cast_plant: tuple[Plant, Plant] | None = None
        started = time.perf_counter()
        self._solve = self._compile(self._traced_solve, with_v_init=True)
        self._reference = self._compile(self._traced_reference, with_v_init=False)
        self.compile_s = time.perf_counter() - started

    def _traced_solve(self, horizon, v0, plant, margin, v_init, knobs):
        self.trace_count += 1
        return adam_solve(horizon, v0, plant, margin, v_init, knobs, self.settings.iterations,
                          self.settings.saturation)

    def _traced_reference(self, horizon, v0, plant, margin, knobs, rounds):
        self.trace_count += 1
        return repaired_reference(horizon, v0, plant, margin, knobs, rounds)

    def _compile(self, function, with_v_init):
        n, dtype = self.n_points, self._dtype
        shape = lambda *dims: jax.ShapeDtypeStruct(dims, dtype)
        axes = shape(n, self.n_axes)
        horizon = Horizon(ds=shape(n), tangent=axes, curvature=axes, arriving_tangent=axes, arriving_curvature=axes,
                          speed_limit=shape(n), current_scale=shape(n), didt_scale=shape(n),
                          valid=jax.ShapeDtypeStruct((n,), jnp.bool_))
        knobs = SolverKnobs(*(shape() for _ in SolverKnobs._fields))
        arguments = [horizon, shape(), self._plant_shapes(), shape()]
        arguments += [shape(n), knobs] if with_v_init else [knobs, jax.ShapeDtypeStruct((), jnp.int32)]
        return program_cache.compiled(function.__name__.lstrip("_"), function, arguments, repr(self.settings),
                                      TRACED_SOURCES)

    def _plant_shapes(self):
        act = jax.ShapeDtypeStruct((self.n_actuators,), self._dtype)
        axis = jax.ShapeDtypeStruct((self.n_axes,), self._dtype)
        return Plant(MotorParams(*(act for _ in MotorParams._fields)), AxisParams(*(axis for _ in AxisParams._fields)),
                     KinematicParams(jax.ShapeDtypeStruct((self.n_actuators, self.n_axes), self._dtype)))

    def _horizon(self, grid: PathGrid) -> Horizon:
        axes = (self.n_points, self.n_axes)
        expected = {"ds": (self.n_points,), "tangent": axes, "curvature": axes, "arriving_tangent": axes,
                    "arriving_curvature": axes, "speed_limit": (self.n_points,),
                    "current_scale": (self.n_points,), "didt_scale": (self.n_points,), "valid": (self.n_points,)}
        for name, shape in expected.items():
            got = np.shape(getattr(grid, name))
            if got != shape:
                raise ValueError(f"grid.{name} has shape {got}, the solver was compiled for {shape}")
        values = {name: jnp.asarray(getattr(grid, name), self._dtype) for name in expected if name != "valid"}
        return Horizon(valid=jnp.asarray(grid.valid, bool), **values)

    def _plant(self, plant: Plant) -> Plant:
        # The same plant comes with every call of a planner: cast and checked once (a cast per
        # leaf per call is dozens of eager jax dispatches).
        if self._cast_plant is not None and self._cast_plant[0] is plant:
            return self._cast_plant[1]
        cast = jax.tree.map(lambda value: jnp.asarray(value, self._dtype), plant)
        for given, wanted in zip(jax.tree.leaves(cast), jax.tree.leaves(self._plant_shapes())):
            if given.shape != wanted.shape:
                raise ValueError(f"plant parameter of shape {given.shape} where the solver was compiled "
                                 f"for {wanted.shape} ({self.n_axes} axes, {self.n_actuators} actuators)")
        self._cast_plant = (plant, cast)
        return cast

    def _scalar(self, value):
        return jnp.asarray(value, self._dtype)

    def reference(self, grid: PathGrid, v0, plant: Plant, margin) -> np.ndarray:
        """The time-optimal speeds (n_points,) under the hard model (reference.py); finite:
        a non-finite grid or plant gives rest after v0."""
        return self.feasible_reference(grid, v0, plant, margin, rounds=1)[0]

    def feasible_reference(self, grid: PathGrid, v0, plant: Plant, margin, rounds: int = REPAIRS):
        """(speeds, grid with the repaired speed limits, repaired): the reference repaired where
        a step breaks the hard model (repaired_reference), in one call. Finite: a non-finite grid
        or plant gives rest after v0 (and repaired False)."""
        v, limit, broken = self._reference(self._horizon(grid), self._scalar(v0), self._plant(plant),
                                           self._scalar(margin), self._knobs, jnp.asarray(rounds, jnp.int32))
        v, limit = np.asarray(v, float), np.asarray(limit, float)
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(limit))):
            return self._at_rest(grid, v0), grid, False
        return v, grid._replace(speed_limit=limit), not bool(broken)

    def step_use(self, grid: PathGrid, v, plant: Plant, margin) -> np.ndarray:
        """Worst hard-model current use of every step of speeds v (n_points - 1,)."""
        return np.asarray(step_use(jnp.asarray(v, self._dtype), self._horizon(grid), self._plant(plant),
                                   self._scalar(margin), self._knobs))

    def solve(self, grid: PathGrid, v0, plant: Plant, margin, v_init) -> SolveResult:
        """Adam from v_init (the previous solution rolled forward, or the reference)."""
        v_init = np.asarray(v_init, float)
        if v_init.shape != (self.n_points,):
            raise ValueError(f"v_init has shape {v_init.shape}, the solver was compiled for ({self.n_points},)")
        v, best_cost, costs, use, rate_use, warm_rate_use = self._solve(
            self._horizon(grid), self._scalar(v0), self._plant(plant), self._scalar(margin),
            jnp.asarray(v_init, self._dtype), self._knobs)
        v, costs = np.asarray(v, float), np.asarray(costs, float)
        best_cost, use, rate_use, warm_rate_use = float(best_cost), float(use), float(rate_use), float(warm_rate_use)
        finite = bool(np.all(np.isfinite(v)) and np.isfinite(best_cost) and np.isfinite(use)
                      and np.isfinite(rate_use))
        if not np.all(np.isfinite(v)):
            v = self._at_rest(grid, v0)
        converged = finite and self._converged(costs)
        tolerance = 1.0 + self.settings.violation_tolerance
        # dI/dt against the warm start's too: where the blended path's curvature steps (a line
        # meeting an arc) the reference itself asks a current step faster than the drivers
        # slew, and a fallback to it would be no better there.
        rate_allowed = max(tolerance, tolerance * warm_rate_use) if np.isfinite(warm_rate_use) else tolerance
        within = finite and use <= tolerance and rate_use <= rate_allowed
        travel = horizon_time(grid, v)
        return SolveResult(v=v, cost=best_cost, costs=costs, ok=finite and converged and within, finite=finite,
                           converged=converged, within_limits=within, current_use=use, didt_use=rate_use,
                           time_s=travel)

    def _converged(self, costs) -> bool:
        tail = costs[-max(2, len(costs) // 10):]
        if not np.all(np.isfinite(tail)):
            return False
        return bool((tail.max() - tail.min()) <= self.settings.convergence_tolerance * abs(tail[-1]))

    def _at_rest(self, grid: PathGrid, v0) -> np.ndarray:
        v = np.zeros(self.n_points)
        if np.isfinite(v0) and bool(np.asarray(grid.valid)[0]):
            v[0] = float(v0)
        return v


def horizon_time(grid: PathGrid, v) -> float:
    """Time (s) of speeds v over the grid's valid steps, constant path acceleration per step
    (reference.path_time in numpy: once per solve, not worth a dispatch per operation)."""
    valid = np.asarray(grid.valid, bool)
    length = np.where(valid[:-1] & valid[1:], np.asarray(grid.ds, float)[:-1], 0.0)
    pair = np.asarray(v, float)[:-1] + np.asarray(v, float)[1:]
    moving = pair > 0
    if np.any((length > 0) & ~moving):
        return math.inf
    return float(np.sum(np.divide(2.0 * length, pair, out=np.zeros_like(length), where=moving)))
