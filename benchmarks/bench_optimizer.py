"""The optimizing planner against the trapezoid and against its bound (issue 6 section 5), on
this CPU, every ratio between figures measured in the same run.

Per machine (corexy_printer, cartesian_mill), both planners plan the same jobs through
`motion-control plan`'s own code (motion_planner.plan.plan_job: the node's schedule with the
job clock free-running), and every figure comes from plan_figures:
- dynamics-bound jobs (benchmarks/dynamics_jobs.py, feeds out of reach): optimizer job time /
  trapezoid job time (target <= 0.60), optimizer / bound (the time-optimal reference of the same
  constraints over the whole job, target <= 1.03), max_current_ratio judged from the sampled
  setpoints of both planners (target for the optimizer <= model_margin x 1.02), real-time
  factor (motion seconds per planning wall second, compile apart, target >= 200);
- real slicer files, feeds respected (pyGCodeDecode's bundled bee and triangle, whole, on the
  printer; cubhelix and benchy are laid out beyond its work volume): the ratio beside the
  feed-limited floor (sum over moves of length / feed);
- live-style cost: the optimizer asked for 0.1 s more motion per cycle, as the node's 10 Hz
  re-plan does: solve wall time per cycle (median, p99), Python heap peak (tracemalloc) and the
  process's peak RSS.
The comparison plots (plan_plots) are written for every dynamics job into
benchmarks/out/optimizer/<machine>_<job>/. JOBS picks the subset that keeps the run within
about ten minutes here. Prints a table, then one JSON line.
"""
from __future__ import annotations

import argparse
import importlib.resources
import json
import os
import resource
import sys
import tempfile
import time
import tracemalloc

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from dynamics_jobs import write_jobs  # noqa: E402
from machine_models.config import load_machine  # noqa: E402
from machine_models.inverse_model import plant_from_machine  # noqa: E402
from motion_planner import ingest, plan, plan_plots, planners  # noqa: E402

OUT = os.path.join(HERE, "out", "optimizer")
MACHINES = ("corexy_printer", "cartesian_mill")
JOBS = {"corexy_printer": ("short_segments", "sharp_corners", "shallow_corners", "small_arcs", "demo_fast"),
        "cartesian_mill": ("sharp_corners", "small_arcs", "demo_fast")}
DATA = importlib.resources.files("pyGCodeDecode").joinpath("examples/data")
SLICER_FILES = ("bee.gcode", "triangle.gcode")
LIVE_JOB = "demo_fast"
LIVE_CYCLE_S = 0.1
TARGETS = {"optimizer_over_trapezoid": 0.60, "optimizer_over_bound": 1.03, "realtime_factor": 200.0,
           "current_slack": 1.02}


def plan_args(path: str) -> argparse.Namespace:
    return plan.parse_args([path, "--homing", "start"])


def plan_both(machine, path: str, plots_dir: str | None) -> dict:
    """Both planners on one file: their reports, and the plots when plots_dir is given."""
    reports, plans = {}, []
    for name in ("trapezoid", "optimizer"):
        report, record = plan.plan_job(plan_args(path), machine, name, None)
        reports[name] = report
        if plots_dir:
            plans.append(record.sampled_plan(name))
    if plots_dir:
        plan_plots.write_comparison(plots_dir, machine, plant_from_machine(machine), plans,
                                    os.path.basename(path))
    return reports


def feed_floor_s(machine, path: str) -> float:
    """Sum over moves of length / feed (xyz length; |e| on extruder-only moves; rapids at the
    machine's rapid speed): no planner can be faster with the feeds respected."""
    total = 0.0
    for batch in ingest.iter_moves(path, machine, ingest.IngestOptions(homing="start")):
        delta = batch.end - batch.start
        length = np.linalg.norm(delta[:, :3], axis=1)
        length = np.where(length > 1e-12, length, np.abs(delta[:, 3]))
        feed = np.where(batch.rapid | ~np.isfinite(batch.feed), machine.limits.rapid_velocity_m_s, batch.feed)
        total += float(np.sum(length / feed)) + float(np.sum(batch.dwell))
    return total


def live_cost(machine, path: str) -> dict:
    """The optimizer asked for LIVE_CYCLE_S more motion per step, the whole job known (the
    node's steady state: the path is ahead of the horizon)."""
    planner, _ = planners.load_planner("optimizer", machine, {"sample_interval_s": 0.001})
    planner.warm_up()
    for batch in ingest.iter_moves(path, machine, ingest.IngestOptions(homing="start")):
        planner.add(batch)
    planner.finish()
    tracemalloc.start()
    walls, need = [], 0.0
    while True:
        need += LIVE_CYCLE_S
        started = time.perf_counter()
        stretch = planner.step(need)
        walls.append(time.perf_counter() - started)
        if stretch.end_of_job or len(walls) > 100_000:
            break
    _, heap_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    walls_ms = np.asarray(walls) * 1e3
    return {"cycles": len(walls), "solve_median_ms": float(np.median(walls_ms)),
            "solve_p99_ms": float(np.percentile(walls_ms, 99)), "solve_max_ms": float(walls_ms.max()),
            "cycle_budget_ms": LIVE_CYCLE_S * 1e3, "python_heap_peak_mb": heap_peak / 1e6,
            "fallbacks": planner.fallbacks}


def dynamics_row(machine_name: str, job: str, reports: dict) -> dict:
    trapezoid, optimizer = reports["trapezoid"], reports["optimizer"]
    return {"machine": machine_name, "job": job,
            "trapezoid_s": trapezoid["job_time_s"], "optimizer_s": optimizer["job_time_s"],
            "bound_s": optimizer["bound_time_s"],
            "optimizer_over_trapezoid": optimizer["job_time_s"] / trapezoid["job_time_s"],
            "optimizer_over_bound": optimizer["job_over_bound"],
            "trapezoid_current_ratio": trapezoid["max_current_ratio"],
            "optimizer_current_ratio": optimizer["max_current_ratio"],
            "optimizer_didt_ratio": optimizer["max_didt_ratio"],
            "current_margin": optimizer["current_margin"],
            "realtime_factor": optimizer["realtime_factor"],
            "trapezoid_realtime_factor": trapezoid["realtime_factor"],
            "compile_s": optimizer["compile_s"],
            "solves": optimizer["solves"], "fallbacks": optimizer["fallbacks"],
            "last_fallback": optimizer["last_fallback"]}


def print_dynamics(rows: list[dict]) -> None:
    print(f"{'machine':15s} {'job':16s} {'trap s':>7s} {'opt s':>7s} {'bound s':>7s} {'opt/trap':>8s} "
          f"{'opt/bnd':>7s} {'I trap':>6s} {'I opt':>6s} {'dI/dt opt':>9s} {'RTF opt':>8s} {'RTF trap':>8s} "
          f"{'fallbacks':>10s}")
    for r in rows:
        print(f"{r['machine']:15s} {r['job']:16s} {r['trapezoid_s']:7.3f} {r['optimizer_s']:7.3f} "
              f"{r['bound_s']:7.3f} {r['optimizer_over_trapezoid']:8.3f} {r['optimizer_over_bound']:7.3f} "
              f"{r['trapezoid_current_ratio']:6.3f} {r['optimizer_current_ratio']:6.3f} "
              f"{r['optimizer_didt_ratio']:9.3f} {r['realtime_factor']:8.1f} {r['trapezoid_realtime_factor']:8.1f} "
              f"{r['fallbacks']:4d}/{r['solves']:<5d}")
    print(f"targets: opt/trap <= {TARGETS['optimizer_over_trapezoid']}, opt/bound <= "
          f"{TARGETS['optimizer_over_bound']}, I opt <= margin x {TARGETS['current_slack']}, "
          f"RTF >= {TARGETS['realtime_factor']:.0f} (I: peak required / available current from the "
          "sampled setpoints; RTF: motion s per planning wall s, compile apart)")


def verdicts(rows: list[dict]) -> dict:
    if not rows:
        return {}
    worst = lambda key, pick: pick(r[key] for r in rows)
    current_limit = max(r["current_margin"] for r in rows) * TARGETS["current_slack"]
    return {"worst_optimizer_over_trapezoid": worst("optimizer_over_trapezoid", max),
            "worst_optimizer_over_bound": worst("optimizer_over_bound", max),
            "worst_optimizer_current_ratio": worst("optimizer_current_ratio", max),
            "lowest_realtime_factor": worst("realtime_factor", min),
            "meets_time_target": worst("optimizer_over_trapezoid", max) <= TARGETS["optimizer_over_trapezoid"],
            "meets_bound_target": worst("optimizer_over_bound", max) <= TARGETS["optimizer_over_bound"],
            "meets_current_target": worst("optimizer_current_ratio", max) <= current_limit,
            "meets_realtime_target": worst("realtime_factor", min) >= TARGETS["realtime_factor"]}


def main() -> int:
    started = time.perf_counter()
    rows, slicer, live, compile_s = [], [], {}, {}
    with tempfile.TemporaryDirectory() as scratch:
        for machine_name in MACHINES:
            machine = load_machine(machine_name)
            for job, path in write_jobs(machine, scratch, JOBS[machine_name]).items():
                reports = plan_both(machine, path, os.path.join(OUT, f"{machine_name}_{job}"))
                rows.append(dynamics_row(machine_name, job, reports))
                print(f"  planned {machine_name} {job} ({time.perf_counter() - started:.0f} s): "
                      f"{json.dumps(rows[-1])}", flush=True)
            compile_s[machine_name] = max(r["compile_s"] for r in rows if r["machine"] == machine_name)
            if machine_name == "corexy_printer":
                for name in SLICER_FILES:
                    path = str(DATA / name)
                    reports = plan_both(machine, path, None)
                    slicer.append({"file": name, "floor_s": feed_floor_s(machine, path),
                                   "trapezoid_s": reports["trapezoid"]["job_time_s"],
                                   "optimizer_s": reports["optimizer"]["job_time_s"],
                                   "optimizer_current_ratio": reports["optimizer"]["max_current_ratio"],
                                   "realtime_factor": reports["optimizer"]["realtime_factor"]})
                live_path = write_jobs(machine, scratch, [LIVE_JOB])[LIVE_JOB]
                live = {"machine": machine_name, "job": LIVE_JOB, **live_cost(machine, live_path)}
    print_dynamics(rows)
    print(f"\n{'slicer file':15s} {'floor s':>8s} {'trap s':>8s} {'opt s':>8s} {'opt/trap':>8s} "
          f"{'trap/floor':>10s} {'opt/floor':>9s} {'I opt':>6s}")
    for r in slicer:
        r["optimizer_over_trapezoid"] = r["optimizer_s"] / r["trapezoid_s"]
        print(f"{r['file']:15s} {r['floor_s']:8.3f} {r['trapezoid_s']:8.3f} {r['optimizer_s']:8.3f} "
              f"{r['optimizer_over_trapezoid']:8.3f} {r['trapezoid_s'] / r['floor_s']:10.3f} "
              f"{r['optimizer_s'] / r['floor_s']:9.3f} {r['optimizer_current_ratio']:6.3f}")
    print(f"optimizer compile: {', '.join(f'{m} {c:.1f} s' for m, c in compile_s.items())} (once per machine)")
    live["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3
    print(f"\nlive-style ({live['machine']} {live['job']}, {LIVE_CYCLE_S:.1f} s committed per cycle): "
          f"{live['cycles']} cycles, solve median {live['solve_median_ms']:.1f} ms, p99 "
          f"{live['solve_p99_ms']:.1f} ms (budget {live['cycle_budget_ms']:.0f} ms), Python heap peak "
          f"{live['python_heap_peak_mb']:.1f} MB, process peak RSS {live['peak_rss_mb']:.0f} MB, "
          f"{live['fallbacks']} fallbacks")
    total_s = time.perf_counter() - started
    print(f"bench wall {total_s:.0f} s; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    figures = {"dynamics": rows, "slicer": slicer, "live": live, "compile_s": compile_s, "verdicts": verdicts(rows),
               "bench_wall_s": total_s}
    print(json.dumps(figures, allow_nan=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
