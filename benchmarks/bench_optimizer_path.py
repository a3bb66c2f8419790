"""The optimizing planner's path geometry and time sampling (motion_planner/optimizer/path.py,
timing.py), each against a baseline measured in the same run.

- benchy.gcode streamed into the blended path (head dropped as it goes) against the trapezoid
  planner's look-ahead over the same moves;
- horizon grids along benchy (2048 points, 0.5 m): wall per grid against the 100 ms re-plan cycle;
- sampling a whole job at 1 ms against the trapezoid's sampler on the same job (motion seconds
  sampled per wall second);
- corners: the peak acceleration in the second differences of the sampled positions over the
  peak analytic acceleration, for the blended path and for the trapezoid's polyline corners
  (junction deviation) on the same square.

Speeds along the blended path come from a plain forward-backward pass (path and centripetal
acceleration bounds), a stand-in for the solver, which is not part of this measurement.
Writes benchmarks/out/optimizer_path.png. Prints the figures, then one JSON line.
"""
from __future__ import annotations

import importlib.resources
import json
import math
import os
import time

import jax
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from machine_models.config import load_machine  # noqa: E402
from machine_models.kinematics import forward_kinematics  # noqa: E402
from motion_planner import ingest  # noqa: E402
from motion_planner.ingest.moves import MoveBatch  # noqa: E402
from motion_planner.optimizer.path import BlendedPath, GridSettings  # noqa: E402
from motion_planner.optimizer.timing import PathSampler  # noqa: E402
from motion_planner.trapezoid import plan_moves  # noqa: E402
from motion_planner.trapezoid.sampler import sample_blocks  # noqa: E402

DATA = importlib.resources.files("pyGCodeDecode").joinpath("examples/data")
BENCHY = str(DATA / "benchy.gcode")
OPTIONS = ingest.IngestOptions(homing="start")
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out")
ACCEL = 3.0  # m/s^2, along the path and centripetal, for the stand-in speeds
N_POINTS = 2048


def stand_in_speeds(horizon) -> tuple[np.ndarray, np.ndarray]:
    """Fastest speeds at the grid points within the speed limits, v^2 |curvature| <= ACCEL and
    |path acceleration| <= ACCEL, from rest to rest."""
    grid, count = horizon.grid, horizon.grid.count
    ds = grid.ds[:count]
    curvature = np.linalg.norm(grid.curvature[:count, :3], axis=1)
    v2 = np.minimum(grid.speed_limit[:count] ** 2,
                    np.divide(ACCEL, curvature, out=np.full(count, np.inf), where=curvature > 0))
    v2[0] = v2[-1] = 0.0
    for i in range(count - 1):
        v2[i + 1] = min(v2[i + 1], v2[i] + 2 * ACCEL * ds[i])
    for i in range(count - 2, -1, -1):
        v2[i] = min(v2[i], v2[i + 1] + 2 * ACCEL * ds[i])
    return horizon.s[:count], np.sqrt(v2)


def whole_path(machine, batches) -> BlendedPath:
    path = BlendedPath(machine)
    for batch in batches:
        path.add(batch)
    path.finish()
    return path


def streaming_build(machine, batches) -> tuple[float, int]:
    """(wall s, most pieces held) of streaming the moves into a path, dropping as it goes."""
    start, held = time.perf_counter(), 0
    path = BlendedPath(machine)
    for batch in batches:
        path.add(batch)
        path.drop_before(max(path.start_s, path.final_s - 0.5))
        held = max(held, len(path.pieces))
    path.finish()
    return time.perf_counter() - start, held


def horizon_walls(machine, batches, count=60) -> np.ndarray:
    """Wall s of `count` grids along the first part of benchy, each from a quarter into the last."""
    path = whole_path(machine, batches[:4])
    path.horizon(0.0, N_POINTS)  # warm-up: JAX compiles the actuator map for this size
    walls, s0 = [], 0.0
    for _ in range(count):
        begin = time.perf_counter()
        horizon = path.horizon(s0, N_POINTS)
        walls.append(time.perf_counter() - begin)
        s0 = float(horizon.s[horizon.grid.count // 4])
    return np.array(walls)


def square(size=0.03, feed=0.3, laps=20) -> MoveBatch:
    corners = np.array([[0, 0]] + [[size, 0], [size, size], [0, size], [0, 0]] * laps, float)
    points = np.hstack([corners + 0.05, np.zeros((len(corners), 2))])
    return MoveBatch.from_arrays(points[:-1], points[1:], np.full(len(corners) - 1, feed),
                                 line=np.arange(1, len(corners)))


def sampled_optimizer(machine, path):
    horizon = path.horizon(0.0, 200_000, GridSettings(horizon_m=1e9))
    s, v = stand_in_speeds(horizon)
    sampler = PathSampler(machine, path)
    begin = time.perf_counter()
    sampler.add(s, v, end_of_job=True)
    chunks = []
    while (chunk := sampler.take(100)) is not None:
        chunks.append(chunk)
    return chunks, time.perf_counter() - begin, sampler.planned_time_s


def spike_ratio(machine, chunks) -> float:
    """Peak |second difference of the sampled axis positions| / peak |analytic axis
    acceleration| (the chunks' actuator accelerations mapped back by the kinematics)."""
    x = np.concatenate([c.axis_positions for c in chunks])[:, :3]
    with jax.enable_x64(True):
        analytic = np.asarray(forward_kinematics(machine.kinematic_params,
                                                 np.concatenate([c.accelerations for c in chunks])))
    differences = np.diff(x, 2, axis=0) / chunks[0].interval_s ** 2
    return float(np.abs(differences).max() / np.abs(analytic[:, :3]).max())


def plot(path, chunks, trapezoid_chunks, filename) -> None:
    figure, (corner, speed) = plt.subplots(1, 2, figsize=(12, 5))
    pieces = path.pieces
    s = np.linspace(0, path.end_s, 20_000)
    xy = path.evaluate(s).position[:, :2] * 1e3
    horizon = path.horizon(0.0, 20_000, GridSettings(horizon_m=1e9))
    grid_xy = horizon.grid.position[:horizon.grid.count, :2] * 1e3
    polyline = np.array([[0, 0], [30, 0], [30, 30]]) + 50.0
    corner.plot(polyline[:, 0], polyline[:, 1], "k--", lw=1, label="G-code polyline")
    corner.plot(xy[:, 0], xy[:, 1], "C0", lw=1, label="blended path")
    corner.plot(grid_xy[:, 0], grid_xy[:, 1], "C1.", ms=4, label="grid points")
    corner.set_xlim(79.75, 80.1)
    corner.set_ylim(49.95, 50.3)
    corner.set_aspect("equal")
    corner.set_title(f"corner blend, tolerance {path.tolerance * 1e3:.3f} mm "
                     f"(radius {pieces.radius.max() * 1e3:.3f} mm)")
    corner.set_xlabel("x (mm)")
    corner.set_ylabel("y (mm)")
    corner.legend(loc="upper left")
    for label, run in (("blended, stand-in speeds", chunks), ("trapezoid", trapezoid_chunks)):
        x = np.concatenate([c.axis_positions for c in run])[:, :2]
        t = np.concatenate([c.times for c in run])
        v = np.linalg.norm(np.diff(x, axis=0), axis=1) / run[0].interval_s
        first = t[1:] < 2.0
        speed.plot(t[1:][first], v[first] * 1e3, label=label)
    speed.set_xlabel("time (s)")
    speed.set_ylabel("speed from sampled positions (mm/s)")
    speed.set_title("30 mm square at 300 mm/s (first laps)")
    speed.legend()
    figure.tight_layout()
    figure.savefig(filename, dpi=110)
    plt.close(figure)


def main() -> int:
    machine = load_machine("corexy_printer")
    batches = list(ingest.iter_moves(BENCHY, None, OPTIONS))
    moves = sum(len(b) for b in batches)
    plan_moves(machine, batches[:1])  # warm-up (JAX's first dispatch)
    begin = time.perf_counter()
    plan_moves(machine, iter(batches))
    trapezoid_s = time.perf_counter() - begin
    build_s, held = streaming_build(machine, batches)
    walls = horizon_walls(machine, batches)

    job = square()
    path = whole_path(machine, [job])
    chunks, sample_wall_s, motion_s = sampled_optimizer(machine, path)
    blocks = plan_moves(machine, [job])
    begin = time.perf_counter()
    trapezoid_chunks = list(sample_blocks(machine, blocks, chunk_samples=100))
    trapezoid_sample_s = time.perf_counter() - begin
    trapezoid_motion_s = float(blocks.duration.sum())

    figures = {
        "benchy_moves": moves,
        "path_build_s": build_s,
        "trapezoid_plan_s": trapezoid_s,
        "ratio_path_build_to_trapezoid_plan": build_s / trapezoid_s,
        "most_pieces_held": held,
        "horizon_median_ms": float(np.median(walls) * 1e3),
        "horizon_p99_ms": float(np.percentile(walls, 99) * 1e3),
        "horizon_fraction_of_cycle_p99": float(np.percentile(walls, 99) / 0.1),
        "sampling_motion_s_per_wall_s": motion_s / sample_wall_s,
        "trapezoid_sampling_motion_s_per_wall_s": trapezoid_motion_s / trapezoid_sample_s,
        "ratio_sampling_rate_to_trapezoid": (motion_s / sample_wall_s) / (trapezoid_motion_s / trapezoid_sample_s),
        "corner_spike_blended": spike_ratio(machine, chunks),
        "corner_spike_trapezoid": spike_ratio(machine, trapezoid_chunks),
    }
    os.makedirs(OUT, exist_ok=True)
    png = os.path.join(OUT, "optimizer_path.png")
    plot(path, chunks, trapezoid_chunks, png)
    print(f"benchy.gcode, {moves} moves")
    print(f"  blended path, streamed   {build_s:7.3f} s wall (most pieces held {held})")
    print(f"  trapezoid look-ahead     {trapezoid_s:7.3f} s wall   ratio {figures['ratio_path_build_to_trapezoid_plan']:.2f}")
    print(f"  horizon grid ({N_POINTS} points, 0.5 m): median {figures['horizon_median_ms']:.1f} ms, "
          f"p99 {figures['horizon_p99_ms']:.1f} ms = {figures['horizon_fraction_of_cycle_p99']:.1%} of a 100 ms cycle")
    print("30 mm square at 300 mm/s, 20 laps, 1 ms samples in chunks of 100")
    print(f"  sampling: {figures['sampling_motion_s_per_wall_s']:.0f} motion s per wall s "
          f"(trapezoid {figures['trapezoid_sampling_motion_s_per_wall_s']:.0f}, "
          f"ratio {figures['ratio_sampling_rate_to_trapezoid']:.2f})")
    print(f"  peak sampled / analytic acceleration: blended {figures['corner_spike_blended']:.3f}, "
          f"trapezoid polyline {figures['corner_spike_trapezoid']:.1f}")
    print(f"  plot: {png}")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
