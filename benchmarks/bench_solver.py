"""The optimizing planner's solver on one default horizon per machine (printer 500 mm, mill
300 mm, ds 0.5 mm): compile time, repaired reference and Adam wall time per solve, optimality
(Adam's horizon time / the repaired time-optimal reference's), peak hard-model current use judged from 1 ms
setpoints sampled from the speeds (motion_planner.setpoint_judge), and the real-time factor.

The horizons are acceleration-bound: a zigzag of short segments (2 to 12 mm) with sharp and
shallow corners blended at 1 mm radius (at most 0.25 rad per step on a blend), feeds out of reach (the actuator speed limits bind).
Real-time factor = (horizon motion time / 2) / solve wall time: the planner commits about half
a horizon per solve. The CPU is shared (2 cores): the figures are printed beside a baseline
measured in the same run (one jitted evaluation of the inverse model over the horizon), so
load from others shows as a larger baseline. Prints figures, then one JSON line.
"""
from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.interpolate import CubicHermiteSpline

from machine_models.config import load_machine
from machine_models.inverse_model import plant_from_machine, required_currents
from motion_planner.optimizer import sample_grids
from motion_planner.optimizer.reference import path_time
from motion_planner.optimizer.settings import SolverSettings
from motion_planner.optimizer.solver import Solver
from motion_planner.setpoint_judge import judge_setpoints

DS = 0.0005
HORIZONS = {"corexy_printer": 0.5, "cartesian_mill": 0.3}
N_POINTS = {"corexy_printer": 2048, "cartesian_mill": 1280}   # lines at DS, blends finer
CORNER_RADIUS = 0.001
MAX_TURN_RAD = 0.25
SAMPLE_S = 0.001
REPEATS = 5


def zigzag(length, seed=1):
    """Corner points (k, 2) of a path of about `length` m: segments of 2 - 12 mm turning by
    20 - 150 degrees, alternately left and right."""
    rng = np.random.default_rng(seed)
    points, heading, total, side = [np.zeros(2)], 0.0, 0.0, 1.0
    while total < length:
        step = min(rng.uniform(0.002, 0.012), length - total + 1e-4)
        points.append(points[-1] + step * np.array([np.cos(heading), np.sin(heading)]))
        total += step
        heading += side * np.radians(rng.uniform(20.0, 150.0))
        side = -side
    return np.array(points)


def horizon_grid(machine, length, n_points):
    """The zigzag's grid with the machine's actuator speed limits through the tangent."""
    grid = sample_grids.grid_from_pieces(sample_grids.rounded_polyline(zigzag(length), CORNER_RADIUS), DS,
                                         n_points, machine.n_axes, 10.0, max_turn_rad=MAX_TURN_RAD)
    rotor_per_path = np.abs(grid.tangent @ np.asarray(machine.kinematic_params.matrix).T)
    actuator_limit = np.asarray(machine.limits.actuator_max_velocity_rad_s, float)
    with np.errstate(divide="ignore"):
        limited = (rotor_per_path > 1e-9) & (actuator_limit > 0)   # 0 in the config: no actuator limit
        limit = np.where(limited, actuator_limit / rotor_per_path, np.inf).min(axis=1)
    return grid._replace(speed_limit=np.where(grid.speed_limit > 0, np.minimum(grid.speed_limit, limit), 0.0))


def sampled_actuator_positions(machine, grid, v):
    """Actuator setpoints every SAMPLE_S from speeds v at the grid points: constant path
    acceleration per step, positions on a cubic Hermite spline through the points (tangents
    dx/ds), so a sample between points lies on the curved path."""
    count = grid.count
    ds, v = grid.ds[:count - 1], v[:count]
    s = np.concatenate([[0.0], np.cumsum(ds)])
    step_time = 2 * ds / (v[:-1] + v[1:])
    t = np.concatenate([[0.0], np.cumsum(step_time)])
    accel = (v[1:] ** 2 - v[:-1] ** 2) / (2 * ds)
    samples = np.arange(0.0, t[-1], SAMPLE_S)
    step = np.minimum(np.searchsorted(t, samples, side="right") - 1, count - 2)
    tau = samples - t[step]
    along = np.minimum(s[step] + v[:-1][step] * tau + 0.5 * accel[step] * tau ** 2, s[-1])
    path = CubicHermiteSpline(s, grid.position[:count], grid.tangent[:count])
    return np.vstack([path(along), grid.position[count - 1]]) @ np.asarray(machine.kinematic_params.matrix).T


def best_wall(function):
    best = np.inf
    for _ in range(REPEATS):
        started = time.perf_counter()
        jax.block_until_ready(function())
        best = min(best, time.perf_counter() - started)
    return best


def bench_machine(name, settings):
    machine = load_machine(name)
    plant = plant_from_machine(machine)
    margin = machine.limits.model_margin
    n_points = N_POINTS[name]
    grid = horizon_grid(machine, HORIZONS[name], n_points)
    solver = Solver(settings, n_points, machine.n_axes)
    # The planner's warm start: the reference repaired where a step breaks the hard model.
    reference, grid, _ = solver.feasible_reference(grid, 0.0, plant, margin)
    result = solver.solve(grid, 0.0, plant, margin, reference)
    reference_s = best_wall(lambda: solver.feasible_reference(grid, 0.0, plant, margin)[0])
    solve_s = best_wall(lambda: solver.solve(grid, 0.0, plant, margin, reference).v)
    velocity = jnp.asarray(grid.tangent)
    baseline = jax.jit(lambda p, x: required_currents(p, x, x))
    baseline_s = best_wall(lambda: baseline(plant, velocity))
    reference_time = float(path_time(jnp.asarray(grid.ds), jnp.asarray(reference), jnp.asarray(grid.valid)))
    judged = judge_setpoints(plant, sampled_actuator_positions(machine, grid, result.v), SAMPLE_S)
    judged_reference = judge_setpoints(plant, sampled_actuator_positions(machine, grid, reference), SAMPLE_S)
    return {
        "machine": name, "n_points": n_points, "valid_points": grid.count, "iterations": settings.iterations,
        "compile_s": solver.compile_s, "reference_wall_s": reference_s, "solve_wall_s": solve_s,
        "baseline_wall_s": baseline_s, "solve_per_baseline": solve_s / baseline_s,
        "horizon_time_s": result.time_s, "reference_time_s": reference_time,
        "optimality": result.time_s / reference_time, "ok": result.ok, "converged": result.converged,
        "solver_current_use": result.current_use, "margin": margin,
        "peak_current_ratio": judged.peak_current_use, "peak_didt_ratio": judged.peak_didt_use,
        "reference_peak_current_ratio": judged_reference.peak_current_use,
        "realtime_factor": 0.5 * result.time_s / solve_s,
        "realtime_factor_with_reference": 0.5 * result.time_s / (solve_s + reference_s),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, nargs="*", default=[SolverSettings().iterations])
    args = parser.parse_args()
    rows = []
    for iterations in args.iterations:
        settings = SolverSettings(iterations=iterations)
        for name in HORIZONS:
            row = bench_machine(name, settings)
            rows.append(row)
            print(f"{name}: {row['valid_points']} points, {iterations} iterations: compile {row['compile_s']:.1f} s; "
                  f"solve {1e3 * row['solve_wall_s']:.1f} ms ({row['solve_per_baseline']:.0f} x baseline "
                  f"{1e3 * row['baseline_wall_s']:.2f} ms), reference {1e3 * row['reference_wall_s']:.1f} ms; "
                  f"horizon {row['horizon_time_s']:.3f} s, optimality {row['optimality']:.4f} (target <= 1.03); "
                  f"peak current {row['peak_current_ratio']:.3f} of available (target <= "
                  f"{1.02 * row['margin']:.3f}; reference {row['reference_peak_current_ratio']:.3f}), "
                  f"dI/dt {row['peak_didt_ratio']:.3f}; real-time x{row['realtime_factor']:.0f} "
                  f"(x{row['realtime_factor_with_reference']:.0f} with the reference), ok {row['ok']}", flush=True)
    print(json.dumps({"bench": "solver", "rows": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
