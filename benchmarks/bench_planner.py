"""Parse and parse+plan wall time of benchy.gcode (232,142 lines) against pyGCodeDecode's own
simulation of the same file (its prusa_mini preset from examples/data/printer_presets.yaml).

Ours: motion_planner.ingest.iter_moves (no machine, so no work-volume check: benchy is laid
out for a Prusa MINI; homing="start" for its G28/G29) then the trapezoid planner, with the
pyGCodeDecode-matched junction-deviation settings and, for the job time only, the default
corexy_printer limits. The best of REPEATS runs counts, after one small warm-up job (JAX's
first dispatch). Prints the figures and the ratios, then one JSON line.
"""
from __future__ import annotations

import importlib.resources
import json
import time

from machine_models.config import load_machine
from motion_planner import ingest
from motion_planner.trapezoid import PlannerSettings, plan_moves
from motion_planner.trapezoid.pygcd import matched_settings

DATA = importlib.resources.files("pyGCodeDecode").joinpath("examples/data")
BENCHY = str(DATA / "benchy.gcode")
OPTIONS = ingest.IngestOptions(homing="start")
REPEATS = 3


def timed(function):
    """(result, wall s, cpu s) of the best of REPEATS calls."""
    best = None
    for _ in range(REPEATS):
        wall, cpu = time.perf_counter(), time.process_time()
        result = function()
        run = (result, time.perf_counter() - wall, time.process_time() - cpu)
        best = run if best is None or run[1] < best[1] else best
    return best


def parse_only() -> int:
    return sum(len(batch) for batch in ingest.iter_moves(BENCHY, None, OPTIONS))


def parse_and_plan(machine, settings):
    return plan_moves(machine, ingest.iter_moves(BENCHY, None, OPTIONS), settings)


def pygcodedecode_simulation():
    """(job time s, wall s, cpu s) of one pyGCodeDecode simulation (about 40 s: run once)."""
    from pyGCodeDecode.gcode_interpreter import setup, simulation
    wall, cpu = time.perf_counter(), time.process_time()
    preset = setup(presets_file=DATA / "printer_presets.yaml", printer="prusa_mini", verbosity_level=0)
    result = simulation(gcode_path=BENCHY, initial_machine_setup=preset, verbosity_level=0)
    job_s = float(result.blocklist[-1].get_segments()[-1].t_end)
    return job_s, time.perf_counter() - wall, time.process_time() - cpu


def main() -> int:
    base = load_machine("corexy_printer")
    machine, settings = matched_settings(base, p_acc_mm_s2=1250.0, jerk_mm_s=8.0)
    plan_moves(base, ingest.iter_moves(str(DATA / "triangle.gcode"), None, OPTIONS))  # warm-up
    moves, parse_s, parse_cpu_s = timed(parse_only)
    blocks, plan_s, plan_cpu_s = timed(lambda: parse_and_plan(machine, settings))
    default_blocks = parse_and_plan(base, PlannerSettings())
    pygcd_job_s, pygcd_s, pygcd_cpu_s = pygcodedecode_simulation()
    figures = {
        "lines": 232142, "moves": moves,
        "parse_wall_s": parse_s, "parse_plan_wall_s": plan_s, "pygcodedecode_wall_s": pygcd_s,
        "parse_cpu_s": parse_cpu_s, "parse_plan_cpu_s": plan_cpu_s, "pygcodedecode_cpu_s": pygcd_cpu_s,
        "ratio_parse_plan_wall": pygcd_s / plan_s, "ratio_parse_only_wall": pygcd_s / parse_s,
        "ratio_parse_plan_cpu": pygcd_cpu_s / plan_cpu_s, "ratio_parse_only_cpu": pygcd_cpu_s / parse_cpu_s,
        "job_time_matched_s": float(blocks.duration.sum()),
        "job_time_corexy_printer_s": float(default_blocks.duration.sum()),
        "job_time_pygcodedecode_prusa_s": pygcd_job_s,
    }
    print(f"benchy.gcode: {moves} moves from {figures['lines']} lines (wall, and cpu of this process)")
    print(f"  parse only      {parse_s:8.3f} s wall {parse_cpu_s:8.3f} s cpu")
    print(f"  parse + plan    {plan_s:8.3f} s wall {plan_cpu_s:8.3f} s cpu")
    print(f"  pyGCodeDecode   {pygcd_s:8.3f} s wall {pygcd_cpu_s:8.3f} s cpu (prusa_mini preset)")
    print(f"  pyGCodeDecode / parse+plan: {figures['ratio_parse_plan_wall']:.1f}x wall, "
          f"{figures['ratio_parse_plan_cpu']:.1f}x cpu; / parse only: {figures['ratio_parse_only_wall']:.1f}x wall, "
          f"{figures['ratio_parse_only_cpu']:.1f}x cpu")
    print(f"  job time: matched {figures['job_time_matched_s']:.1f} s, corexy_printer "
          f"{figures['job_time_corexy_printer_s']:.1f} s, pyGCodeDecode (prusa jerk) {pygcd_job_s:.1f} s")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
