"""Simulated machine speed: simulated seconds per wall second for the 4-motor CoreXY following
a realistic setpoint stream (random XY moves at 0.1-0.3 m/s and 2-4 m/s^2, extruding along the
way, Z holding the bed against gravity), streamed ahead in 100 ms blocks as a host would.

The process pins itself to one core before JAX starts (JAX sizes its thread pools from the
affinity): the budget is one core, and on a shared two-core machine XLA would otherwise spread
each tick's small kernels over both. Prints the figures, then one JSON line. Each chunk size is
timed in several short runs: the best is what the simulator does with the core to itself, the
median what it did under the load at the time (printed).

Last measured (2-core shared machine, best of 6, chunk 10 / 20 / 50 ticks; compare runs of one
session, the load moves these by up to two times): 28.5x / 32.2x / 36.4x (median at chunk 10:
27.7x) at load 1.2, where the code before this branch's speed work (4af2983) made 18.9x / 20.6x /
20.1x (median 18.6x) just before; at load 2.4-2.7 the default chunk made 14-16x (4af2983: 6-10x).
Unpinned, the same process runs at about half that: XLA spreads each tick's kernels over both
cores (XLA_FLAGS do not change that; pinning does)."""
from __future__ import annotations

import json
import os
import statistics
import time

CORE = max(os.sched_getaffinity(0))
os.sched_setaffinity(0, {CORE})

import numpy as np  # noqa: E402  (after pinning: JAX's threads follow the affinity)

from machine_models.config import load_machine  # noqa: E402
from motor_driver_bridge.simulation import MachineSimulator, SimulationOptions, streams  # noqa: E402

SIMULATED_S = 1.0
BLOCK_S = 0.1
REPEATS = 6


def job(machine, seed: int, interval_s: float) -> streams.Stream:
    """Random moves in the lower-left 100 mm of the bed, E extruding 0.05 mm per mm of XY."""
    rng = np.random.default_rng(seed)
    pieces, position = [], np.zeros(4)
    while sum(len(p.positions) for p in pieces) * interval_s < SIMULATED_S * REPEATS + 0.5:
        target = position.copy()
        target[:2] = rng.uniform(0.0, 0.1, 2)
        target[3] = position[3] + 0.05 * np.linalg.norm(target[:2] - position[:2])
        axes = streams.axis_moves([position, target], rng.uniform(0.1, 0.3), rng.uniform(2.0, 4.0), interval_s)
        pieces.append(streams.Stream(*(column[1:] for column in axes)))
        position = target
    axes = streams.Stream(*(np.concatenate(column) for column in zip(*pieces)))
    return streams.actuator_stream(machine, axes)


def run(machine, options: SimulationOptions, repeats: int) -> list[dict]:
    """Stream the job for SIMULATED_S, repeats times in a row on one simulator (compiled once)."""
    sim = MachineSimulator(machine, options)
    stream = job(machine, 7, sim.period_s)
    for driver in range(sim.n_drivers):
        sim.enable(driver)
    sim.advance(0.05)                         # compiles; the bed settles on Z
    start = sim.truth()["actuator_angle"]
    block = round(BLOCK_S / sim.period_s)
    total = round(SIMULATED_S / sim.period_s)
    results, first = [], 0
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        errors = []
        for _ in range(0, total, block):
            for driver in range(sim.n_drivers):
                sl = slice(first, first + block)
                positions = start[driver] + stream.positions[sl, driver] - stream.positions[0, driver]
                sim.push_setpoints(driver, first, positions, stream.velocities[sl, driver],
                                   stream.accelerations[sl, driver])
            telemetry, truth = sim.advance_with_truth(BLOCK_S)
            errors.append(np.max(np.abs(telemetry.maxl_position - truth.actuator_angle)[:, :2]))
            first += block
        results.append({"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu,
                        "tracking_um": max(errors) / abs(machine.rads_per_m[0]) * 1e6})
    return results


def main() -> None:
    machine = load_machine("corexy_printer")
    figures = {}
    print(f"pinned to core {CORE}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    for chunk in (10, 20, 50):
        options = SimulationOptions(chunk_ticks=chunk)
        runs = run(machine, options, REPEATS)
        factors = [SIMULATED_S / r["wall_s"] for r in runs]
        cpu_factors = [SIMULATED_S / r["cpu_s"] for r in runs]
        figures[chunk] = (max(factors), statistics.median(factors), max(cpu_factors),
                          max(r["tracking_um"] for r in runs))
        print(f"chunk {chunk:3d} ticks: {max(factors):5.1f}x real time best, {statistics.median(factors):5.1f}x median "
              f"(process CPU {max(cpu_factors):5.1f}x), {1e6 / max(factors) / options.position_loop_hz:6.1f} us "
              f"per position tick; tracking max {figures[chunk][3]:.1f} um of belt", flush=True)
    default = SimulationOptions()
    best, median, cpu_best, tracking = figures[default.chunk_ticks]
    print(f"4 motors, current loop {default.current_loop_hz} Hz, position loop / observer / telemetry "
          f"{default.position_loop_hz} Hz, default chunk {default.chunk_ticks} ticks; "
          f"load average {os.getloadavg()[0]:.1f}")
    print(json.dumps({"realtime_factor": round(best, 2), "realtime_factor_median": round(median, 2),
                      "realtime_factor_cpu": round(cpu_best, 2), "motors": 4,
                      "current_loop_hz": default.current_loop_hz, "position_loop_hz": default.position_loop_hz,
                      "chunk_ticks": default.chunk_ticks,
                      "realtime_factor_by_chunk": {str(k): round(v[0], 2) for k, v in figures.items()},
                      "tracking_error_um": round(tracking, 1)}))


if __name__ == "__main__":
    main()
