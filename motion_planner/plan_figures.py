"""The figures a plan is judged by, whichever planner made it (issue 6 sections 5 and 6).

- bound time: the time-optimal traversal of the whole job under the hard model at the machine's
  model_margin, the optimizer's constraints (reference.py, TOPP-RA style). The job's blended path
  is swept in horizons of the optimizer's size; each horizon's reference ends at rest, and only
  the part before the middle of the path the horizon covers is kept (its grid's points can run
  out before horizon_m on dense geometry; all of it on the last horizon), so what is kept
  equals the whole-job optimum wherever the stopping distance from full speed is shorter than
  half a horizon (millimetres against the 150-250 mm half horizons of both machines). It is the
  same bound for both planners: the trapezoid's plan is measured against the optimizer's bound.
- max current ratio: the peak of required / available current of any actuator, judged by
  motion_planner.setpoint_judge from the published positions alone (finite differences through
  the inverse model, the exact dq bounds), never from a planner's own variables.
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from machine_models.config import MachineConfig
from machine_models.inverse_model import Plant
from motion_planner.optimizer.grid import PathGrid
from motion_planner.optimizer.path import BlendedPath, GridSettings
from motion_planner.optimizer.planner import OptimizerOptions, options_from
from motion_planner.optimizer.reference import Geometry, path_time, time_optimal_speeds
from motion_planner.setpoint_judge import judge_setpoints

# Samples judged per call: few shapes (powers of two up to this), few compiles, bounded memory
# on hour-long jobs.
JUDGE_WINDOW = 65536
SMALLEST_WINDOW = 4096
EPSILON_M = 1e-9

Reference = Callable[[PathGrid, float], np.ndarray]
_REFERENCE = jax.jit(time_optimal_speeds)


class CurrentFigures(NamedTuple):
    max_current_ratio: float   # peak required / available, any actuator, any sample
    worst_time_s: float        # when it happened
    worst_actuator: str
    max_didt_ratio: float      # the same for dI/dt against the back-EMF-aware rate bounds


def judge_positions(plant: Plant, positions: np.ndarray, interval_s: float, actuator_names) -> CurrentFigures:
    """Judge all sampled actuator positions (n, k) in overlapping windows of one shape; the
    last window is padded with the final position (a job ends at rest, so the padding adds no
    demand) and only its real samples count."""
    positions = np.asarray(positions, float)
    n = len(positions)
    if n < 4:
        raise ValueError(f"a plan needs at least 4 samples to be judged, got {n}")
    window = min(JUDGE_WINDOW, max(SMALLEST_WINDOW, 1 << (n - 1).bit_length()))
    peak, worst, rate_peak = -1.0, (0, 0), 0.0
    start = 0
    while start + 2 < n:
        piece = positions[start:start + window]
        real = len(piece)
        if real < window:
            piece = np.vstack([piece, np.repeat(piece[-1:], window - real, axis=0)])
        judged = judge_setpoints(plant, piece, interval_s)
        use = judged.current_use[:real - 2]          # samples start+1 .. start+real-2
        rate = judged.didt_use[:max(0, real - 3)]
        index = np.unravel_index(int(np.argmax(use)), use.shape)
        if use[index] > peak:
            peak, worst = float(use[index]), (start + 1 + int(index[0]), int(index[1]))
        rate_peak = max(rate_peak, float(rate.max()) if rate.size else 0.0)
        start += window - 3                          # every interior sample and dI/dt pair once
    return CurrentFigures(peak, worst[0] * interval_s, str(actuator_names[worst[1]]), rate_peak)


def optimizer_options(machine: MachineConfig, options: dict | None = None) -> OptimizerOptions:
    """The optimizer's settings the bound is computed with (the planner's own when it planned)."""
    return options_from(machine, options or {})


def standalone_reference(plant: Plant, margin: float) -> Reference:
    """The reference alone, compiled at first use per grid shape (the trapezoid's runs need no
    Adam solver)."""
    def reference(grid: PathGrid, v0: float) -> np.ndarray:
        cast = lambda value: jnp.asarray(value, jnp.zeros(()).dtype)
        geometry = Geometry(cast(grid.tangent), cast(grid.curvature), cast(grid.arriving_tangent),
                            cast(grid.arriving_curvature))
        return np.asarray(_REFERENCE(plant, cast(grid.ds), geometry,
                                   cast(grid.speed_limit), cast(grid.current_scale),
                                   jnp.asarray(grid.valid, bool), cast(v0), cast(margin)), float)
    return reference


def planner_reference(planner) -> Reference:
    """The optimizing planner's own compiled reference, with its plant and margin."""
    return lambda grid, v0: planner.solver.reference(grid, v0, planner.plant, planner.margin)


def bound_time(path: BlendedPath, options: OptimizerOptions, reference: Reference) -> float:
    """Time-optimal job time (s) over a finished path, dwells included (see the module doc)."""
    if not path.finished:
        raise ValueError("the bound needs the whole job: the path is not finished")
    settings = GridSettings(options.max_ds_m, options.max_turn_deg, options.horizon_m)
    s0, v0, total = path.start_s, 0.0, 0.0
    final = path.final_s
    while final - s0 > EPSILON_M:
        horizon = path.horizon(s0, options.n_points, settings)
        grid, s = horizon.grid, horizon.s
        count = grid.count
        if count < 2:
            raise RuntimeError(f"bound: the path yields no grid step at s = {s0:.6f} m")
        v = reference(grid, v0)
        if not np.all(np.isfinite(v[:count])):
            raise RuntimeError(f"bound: non-finite reference speeds at s = {s0:.6f} m")
        last = count - 1
        if s[last] < final - EPSILON_M:   # keep up to the covered horizon's middle, never less than a step
            middle = s0 + 0.5 * min(options.horizon_m, float(s[last]) - s0)
            last = max(1, int(np.searchsorted(s[:count], middle, side="right")) - 1)
        valid = np.arange(len(s)) <= last
        total += float(path_time(jnp.asarray(np.where(valid, grid.ds, 0.0)), jnp.asarray(v),
                                 jnp.asarray(valid)))
        total += float(path.dwell_at(s[1:last + 1]).sum())
        s0, v0 = float(s[last]), float(v[last])
    if not math.isfinite(total):
        raise RuntimeError("bound: a step of the path would be taken at rest (infinite time)")
    return total
