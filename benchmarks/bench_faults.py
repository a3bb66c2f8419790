"""The fault campaign (issue 9 section 4) on the simulated machine: every fault of
motion_control.fault_campaign.FAULTS injected about 3 s into the built-in job of `motion-control
run`, each judged from its recording. Prints the table (detection from the fault and from the
watcher's deadline miss, time to rest after detection, largest path deviation during the stop,
Z moved without a command, orphan processes, stale setpoint samples, whether the bag reads
back, the job's final state), the shortfalls against the targets, then one JSON line.

    .venv/bin/python benchmarks/bench_faults.py [--machine M] [--faults "a,b"] [--at S]
    .venv/bin/python benchmarks/bench_faults.py --soak 50      # consecutive jobs, a random fault in a third

Each run costs about 40 s on a 2-core machine (the graph's start-up), so the campaign takes about
10 minutes and a 50-job soak about 30: `make bench` runs the campaign only; the soak is asked for.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from motion_control.fault_campaign import FAULTS, HEADER, as_json_row, format_row, run_fault, shortfalls  # noqa: E402

STATE_NAMES = {-1: "none", 2: "running", 3: "done", 4: "failed", 5: "paused", 6: "stopping", 7: "cancelled"}


def campaign(machine: str, names: list[str], at_s: float, folder: str, domain: int) -> list[dict]:
    rows = []
    print(HEADER, flush=True)
    for index, name in enumerate(names):
        result = run_fault(name, os.path.join(folder, f"{index:02d}"), domain, machine, at_s)
        row = as_json_row(result)
        rows.append(row)
        print(format_row(row), flush=True)
    print()
    for row in rows:
        detail = "; ".join(row["shortfalls"]) or "meets the targets"
        print(f"{row['fault']:<24} {STATE_NAMES.get(row.get('final_state'), row.get('final_state'))}: {detail}"
              + (f"  [{row['detected_by'][:70]}]" if row.get("detected_by") else ""))
    return rows


def soak(machine: str, jobs: int, folder: str, domain: int, seed: int) -> dict:
    """Consecutive runs; a random fault in about a third. Nothing lost: every run's bag reads
    back and holds its setpoints; a run without a fault ends DONE; nothing left running."""
    rng = random.Random(seed)
    names = sorted(FAULTS)
    lost, orphans, not_done, faulted, problems = 0, 0, 0, 0, []
    started = time.monotonic()
    for index in range(jobs):
        name = rng.choice(names) if rng.random() < 1 / 3 else ""
        result = run_fault(name, os.path.join(folder, f"soak{index:03d}"), domain, machine, rng.uniform(2.0, 5.0))
        faulted += bool(name)
        orphans += result.orphans
        lost += not result.bag_ok
        done = result.evidence is not None and result.evidence.final_state == 3
        not_done += not name and not done
        if not result.bag_ok or result.orphans or (not name and not done):
            problems.append(f"job {index} ({name or 'no fault'}): {result.note or shortfalls(result)}")
        print(f"soak {index + 1}/{jobs}: {name or 'no fault'}: bag {'ok' if result.bag_ok else 'LOST'}, "
              f"{result.orphans} orphans, state {STATE_NAMES.get(result.evidence.final_state if result.evidence else -1)}",
              flush=True)
    summary = {"jobs": jobs, "faulted": faulted, "bags_lost": lost, "orphans": orphans,
               "unfaulted_not_done": not_done, "wall_s": round(time.monotonic() - started, 1),
               "problems": problems}
    print(f"soak: {jobs} jobs, {faulted} with a fault, {lost} bags lost, {orphans} orphans, "
          f"{not_done} unfaulted jobs not done")
    return summary


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--machine", default="corexy_printer")
    parser.add_argument("--faults", help="comma-separated fault names (default: all)")
    parser.add_argument("--at", type=float, default=3.0, help="seconds into the job")
    parser.add_argument("--soak", type=int, nargs="?", const=50, help="soak of N consecutive jobs (default 50)")
    parser.add_argument("--seed", type=int, default=9)
    parser.add_argument("--out", help="folder for the runs (default: a temporary one)")
    parser.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "29")))
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.faults.split(",")] if args.faults else list(FAULTS)
    unknown = [n for n in names if n not in FAULTS]
    if unknown:
        parser.error(f"unknown fault(s) {unknown}; known: {', '.join(FAULTS)}")
    folder = args.out or tempfile.mkdtemp(prefix="bench_faults_")
    os.makedirs(folder, exist_ok=True)
    if args.soak:
        print(json.dumps({"soak": soak(args.machine, args.soak, folder, args.domain, args.seed)}))
        return 0
    rows = campaign(args.machine, names, args.at, folder, args.domain)
    print(json.dumps({"machine": args.machine, "faults": rows,
                      "meeting_targets": sum(not r["shortfalls"] for r in rows), "of": len(rows)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
