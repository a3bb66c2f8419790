"""Simulated machine speed: simulated seconds per wall second for the 4-motor CoreXY following
a realistic setpoint stream (random XY moves at 0.1-0.3 m/s and 2-4 m/s^2, extruding along the
way, Z holding the bed against gravity), streamed ahead in 100 ms blocks as a host would.

Prints the figures, then one JSON line. The machine is shared, so each run is timed three times:
the best is what the simulator can do on a free core, the median what it did here."""
from __future__ import annotations

import json
import statistics
import time

import numpy as np

from machine_models.config import load_machine
from motor_driver_bridge.simulation import MachineSimulator, SimulationOptions, streams

SIMULATED_S = 4.0
BLOCK_S = 0.1
REPEATS = 3


def job(machine, seed: int, interval_s: float) -> streams.Stream:
    """Random moves in the lower-left 100 mm of the bed, E extruding 0.05 mm per mm of XY."""
    rng = np.random.default_rng(seed)
    pieces, position = [], np.zeros(4)
    while sum(len(p.positions) for p in pieces) * interval_s < SIMULATED_S + 0.5:
        target = position.copy()
        target[:2] = rng.uniform(0.0, 0.1, 2)
        target[3] = position[3] + 0.05 * np.linalg.norm(target[:2] - position[:2])
        axes = streams.axis_moves([position, target], rng.uniform(0.1, 0.3), rng.uniform(2.0, 4.0), interval_s)
        pieces.append(streams.Stream(*(column[1:] for column in axes)))
        position = target
    axes = streams.Stream(*(np.concatenate(column) for column in zip(*pieces)))
    return streams.actuator_stream(machine, axes)


def run(machine, options: SimulationOptions) -> dict:
    sim = MachineSimulator(machine, options)
    stream = job(machine, 7, sim.period_s)
    for driver in range(sim.n_drivers):
        sim.enable(driver)
    sim.advance(0.05)                         # compiles; the bed settles on Z
    start = sim.truth()["actuator_angle"]
    block = round(BLOCK_S / sim.period_s)
    total = round(SIMULATED_S / sim.period_s)
    wall = time.perf_counter()
    cpu = time.process_time()
    errors = []
    for first in range(0, total, block):
        for driver in range(sim.n_drivers):
            sl = slice(first, first + block)
            sim.push_setpoints(driver, first, start[driver] + stream.positions[sl, driver] - stream.positions[0, driver],
                               stream.velocities[sl, driver], stream.accelerations[sl, driver])
        telemetry, truth = sim.advance_with_truth(BLOCK_S)
        errors.append(np.max(np.abs(telemetry.maxl_position - truth.actuator_angle)[:, :2]))
    wall = time.perf_counter() - wall
    cpu = time.process_time() - cpu
    return {"wall_s": wall, "cpu_s": cpu, "tracking_um": max(errors[1:]) / abs(machine.rads_per_m[0]) * 1e6}


def main() -> None:
    machine = load_machine("corexy_printer")
    figures = {}
    for chunk in (10, 20, 50):
        options = SimulationOptions(chunk_ticks=chunk)
        runs = [run(machine, options) for _ in range(REPEATS)]
        factors = [SIMULATED_S / r["wall_s"] for r in runs]
        cpu_factors = [SIMULATED_S / r["cpu_s"] for r in runs]
        figures[chunk] = (max(factors), statistics.median(factors), max(cpu_factors), runs[0]["tracking_um"])
        print(f"chunk {chunk:3d} ticks: {max(factors):5.1f}x real time best, {statistics.median(factors):5.1f}x median "
              f"(process CPU {max(cpu_factors):5.1f}x), {1e6 / max(factors) / options.position_loop_hz:6.1f} us "
              f"per position tick; tracking max {runs[0]['tracking_um']:.1f} um of belt", flush=True)
    default = SimulationOptions()
    best, median, cpu_best, tracking = figures[default.chunk_ticks]
    print(f"4 motors, current loop {default.current_loop_hz} Hz, position loop / observer / telemetry "
          f"{default.position_loop_hz} Hz, default chunk {default.chunk_ticks} ticks")
    print(json.dumps({"realtime_factor": round(best, 2), "realtime_factor_median": round(median, 2),
                      "realtime_factor_cpu": round(cpu_best, 2), "motors": 4,
                      "current_loop_hz": default.current_loop_hz, "position_loop_hz": default.position_loop_hz,
                      "chunk_ticks": default.chunk_ticks,
                      "realtime_factor_by_chunk": {str(k): round(v[0], 2) for k, v in figures.items()},
                      "tracking_error_um": round(tracking, 1)}))


if __name__ == "__main__":
    main()
