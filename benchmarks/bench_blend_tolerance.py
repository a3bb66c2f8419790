"""How much job time the corner tolerance costs: the time-optimal bound (the optimizer's own
reference under the hard model at model_margin, feasible at the setpoints; plan_figures.bound_time)
of one dynamics job at several `limits.blend_tolerance_m`, beside the trapezoid's plan of the same
job (its junction deviation does not depend on the tolerance). The optimizer plans within 1% of
this bound, so the bound / trapezoid column is what the optimizer can gain at each tolerance.

    .venv/bin/python benchmarks/bench_blend_tolerance.py [--machine M] [--job short_segments] [--mm 0.05,0.2,1]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import dynamics_jobs  # noqa: E402
from machine_models.config import load_machine  # noqa: E402
from machine_models.inverse_model import plant_from_machine  # noqa: E402
from motion_planner import ingest, plan, plan_figures  # noqa: E402
from motion_planner.optimizer.path import BlendedPath  # noqa: E402
from motion_planner.trapezoid.limits import junction_velocity_steps  # noqa: E402


def bound_s(machine, job_path: str, interval_s: float) -> float:
    path = BlendedPath(machine, junction_velocity_steps(machine, interval_s))
    for batch in ingest.iter_moves(job_path, machine, ingest.IngestOptions(homing="start")):
        path.add(batch)
    path.finish()
    reference = plan_figures.standalone_reference(plant_from_machine(machine), machine.limits.model_margin)
    return plan_figures.bound_time(path, plan_figures.optimizer_options(machine, {}), reference)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--machine", default="corexy_printer")
    parser.add_argument("--job", default="short_segments", choices=("short_segments", "sharp_corners",
                                                                   "shallow_corners", "small_arcs"))
    parser.add_argument("--mm", default="0.02,0.05,0.1,0.2,0.5,1", help="tolerances to try, mm")
    args = parser.parse_args()
    machine = load_machine(args.machine)
    with tempfile.TemporaryDirectory() as folder:
        job_path = os.path.join(folder, f"{args.job}.gcode")
        with open(job_path, "w") as handle:
            handle.write(getattr(dynamics_jobs, args.job)(machine))
        plan_args = plan.parse_args([job_path, "--homing", "start"])
        trapezoid, _ = plan.plan_job(plan_args, machine, "trapezoid", None)
        trapezoid_s = trapezoid["job_time_s"]
        rows = []
        print(f"{args.machine} {args.job}: trapezoid {trapezoid_s:.3f} s "
              f"(machine's tolerance {machine.limits.blend_tolerance_m * 1e3:g} mm)")
        print(f"{'tolerance mm':>12s} {'bound s':>8s} {'bound/trap':>10s}")
        for mm in (float(text) for text in args.mm.split(",")):
            limits = dataclasses.replace(machine.limits, blend_tolerance_m=mm * 1e-3)
            bound = bound_s(dataclasses.replace(machine, limits=limits), job_path, plan_args.sample_interval)
            rows.append({"tolerance_mm": mm, "bound_s": bound, "bound_over_trapezoid": bound / trapezoid_s})
            print(f"{mm:12g} {bound:8.3f} {bound / trapezoid_s:10.3f}", flush=True)
    print(json.dumps({"machine": args.machine, "job": args.job, "trapezoid_s": trapezoid_s, "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
