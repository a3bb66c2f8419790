"""Both planners executed on the simulated machine (issue 6 section 5), whose true parameters
differ from the nominal model the planners use: for each job, each planner's job as the drivers
ran it through `motion-control run` (the whole graph), judged from its recording: job time, the
trapezoid's planned time for the same job, tracking error (RMS and max, worst axis), the peak
measured current command against the exact dq bound at the measured speed, and how many
samples sat at that limit.

    .venv/bin/python benchmarks/bench_executed.py [--jobs printer:builtin,printer:sharp_corners,...]

Each run is a full graph start-up plus the job (about 1-2 minutes here). Prints a table, then one
JSON line.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from dynamics_jobs import write_jobs  # noqa: E402
from machine_models.config import load_machine  # noqa: E402
from motion_control import paths  # noqa: E402

MACHINES = {"printer": "corexy_printer", "mill": "cartesian_mill"}
DEFAULT_JOBS = "printer:builtin,printer:demo_fast,printer:sharp_corners,mill:builtin"
PLANNERS = ("trapezoid", "optimizer")
TRACKING_TARGET_M = (0.1e-3, 0.5e-3)   # RMS, max (issue 6 section 5)


def job_file(machine_key: str, job: str, folder: str) -> str:
    machine = load_machine(MACHINES[machine_key])
    if job == "builtin":
        return paths.builtin_job(machine)
    return write_jobs(machine, folder, [job])[job]


def run_once(machine_key: str, job_path: str, planner: str, out: str, domain: int) -> dict:
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    completed = subprocess.run([sys.executable, "-m", "motion_control.cli", "run", "--machine", MACHINES[machine_key],
                                "--planner", planner, "--job", job_path, "--out", out],
                               env=env, capture_output=True, text=True, timeout=1200)
    summary_path = os.path.join(out, "summary.json")
    if not os.path.isfile(summary_path):
        return {"done": False, "outcome": (completed.stderr or completed.stdout).strip()[-300:]}
    with open(summary_path, encoding="utf-8") as stream:
        return json.load(stream)


def row_of(machine_key: str, job: str, planner: str, summary: dict) -> dict:
    row = {"machine": machine_key, "job": job, "planner": planner, "done": bool(summary.get("done")),
           "outcome": summary.get("outcome", "")}
    if "job_time_s" not in summary:
        return row
    peaks = summary.get("motor_current_peak", {})
    rms, worst = summary.get("tracking_error_rms_m", {}), summary.get("tracking_error_max_m", {})
    row.update(job_time_s=summary["job_time_s"], trapezoid_plan_s=summary.get("trapezoid_job_time_s"),
               tracking_rms_m=max(rms.values(), default=None), tracking_max_m=max(worst.values(), default=None),
               current_ratio_max=max((p["ratio_max"] for p in peaks.values() if p.get("ratio_max") is not None),
                                     default=None),
               samples_at_limit=sum(p.get("samples_at_limit", 0) for p in peaks.values()),
               samples=sum(p.get("samples", 0) for p in peaks.values()),
               faults=len([f for f in summary.get("faults", []) if f.get("kind") != "recovered"]))
    return row


def _figure(value, scale=1.0, digits=3) -> str:
    return "-" if value is None else f"{value * scale:.{digits}f}"


HEADER = (f"{'machine':<8}{'job':<16}{'planner':<10}{'done':<6}{'job s':>9}{'trap. plan s':>13}{'rms mm':>8}"
          f"{'max mm':>8}{'I/avail':>8}{'at limit':>10}{'faults':>7}")


def format_row(row: dict) -> str:
    trap = row.get("job_time_s") if row["planner"] == "trapezoid" else row.get("trapezoid_plan_s")
    at_limit = "-" if "samples" not in row else f"{row['samples_at_limit']}/{row['samples']}"
    return (f"{row['machine']:<8}{row['job']:<16}{row['planner']:<10}{'yes' if row['done'] else 'NO':<6}"
            f"{_figure(row.get('job_time_s')):>9}{_figure(trap):>13}{_figure(row.get('tracking_rms_m'), 1e3):>8}"
            f"{_figure(row.get('tracking_max_m'), 1e3):>8}{_figure(row.get('current_ratio_max'), 1, 2):>8}"
            f"{at_limit:>10}{row.get('faults', '-')!s:>7}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", default=DEFAULT_JOBS, help="machine:job pairs (job: builtin or a "
                        "benchmarks/dynamics_jobs.py name)")
    parser.add_argument("--out", help="folder for the runs (default: a temporary one)")
    parser.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "31")))
    args = parser.parse_args()
    folder = args.out or tempfile.mkdtemp(prefix="bench_executed_")
    rows = []
    print(HEADER, flush=True)
    for pair in args.jobs.split(","):
        machine_key, job = pair.split(":")
        path = job_file(machine_key, job, folder)
        for planner in PLANNERS:
            summary = run_once(machine_key, path, planner, os.path.join(folder, f"{machine_key}_{job}_{planner}"),
                               args.domain)
            rows.append(row_of(machine_key, job, planner, summary))
            print(format_row(rows[-1]), flush=True)
    for row in rows:
        if not row["done"]:
            print(f"{row['machine']} {row['job']} {row['planner']}: {row['outcome']}")
    print(f"tracking targets: RMS <= {TRACKING_TARGET_M[0] * 1e3} mm, max <= {TRACKING_TARGET_M[1] * 1e3} mm; "
          f"runs in {folder}")
    print(json.dumps({"rows": rows}))
    return 0 if all(row["done"] for row in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
