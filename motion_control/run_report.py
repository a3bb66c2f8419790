"""The run folder's report: summary.json and PNG plots from the recording, and the printed summary
(with the motors' figures: tracking error, currents, link quality, faults).

A run may leave several bags (a recorder restarted after a crash: bag, bag.1, ...); a bag cut
short is recovered beside itself (<bag>.recovered, description kept) and read from there. A job
that FAILED is summarised from the setpoints due before the failure only."""
from __future__ import annotations

import json
import os
import re
import sys

from motion_control.run_motors import format_motor_summary, motor_summary
from motion_control.run_plots import write_plots
from motion_control.run_summary import before, format_summary, planner_summary, series_from_chunks, summarize
from recording.reader import BagReader

SETPOINTS = "/planner/setpoints"
TRAJECTORY = "/job/trajectory"
DIAGNOSTICS = "/diagnostics"
FAULTS = "/motors/faults"
PLANNER_STATUS = "/planner/status"
MOTOR_STATE = re.compile(r"^/motors/([^/]+)/state$")
RECOVERED = ".recovered"


def recorded(bags, topic: str) -> list:
    """The messages of topic in every bag, in bag order."""
    messages = []
    for bag in [bags] if isinstance(bags, str) else bags:
        with BagReader(bag) as reader:
            if topic in reader.topics():
                messages += [m.message for m in reader.messages([topic])]
    return messages


def motor_states(bags) -> dict[str, list]:
    """{motor: its MotorState batches} of every /motors/<motor>/state topic recorded."""
    topics = set()
    for bag in [bags] if isinstance(bags, str) else bags:
        with BagReader(bag) as reader:
            topics |= {t for t in reader.topics() if MOTOR_STATE.match(t)}
    return {MOTOR_STATE.match(t).group(1): recorded(bags, t) for t in sorted(topics)}


def recordings_of(outcome, description: str) -> list[str]:
    """The readable bags of a run: each that was closed, and each crashed one recovered (with
    the run's description: recovery cannot read it from a bag that was never closed)."""
    from recording.recover import recover
    readable = []
    for bag in outcome.bags:
        if not os.path.isdir(bag):
            continue
        if bag in outcome.crashed_bags:
            try:
                count = recover(bag, bag + RECOVERED, description=description)
            except Exception as error:  # a bag too damaged to read: said, and the others still count
                print(f"{bag}: cannot be recovered: {error}", file=sys.stderr)
                continue
            print(f"{bag}: cut short; {count} messages recovered into {bag + RECOVERED}", flush=True)
            bag += RECOVERED
        readable.append(bag)
    return readable


def trapezoid_job_time(job: str, machine, homing: str, interval_s: float) -> float | None:
    """What the trapezoid baseline plans for the same job (offline, a second or two), with the
    settings its node plans with at the run's setpoint interval: the yardstick the optimizer's
    executed job time is read against."""
    from motion_planner import ingest
    from motion_planner.trapezoid import PlannerSettings, plan_moves
    try:
        blocks = plan_moves(machine, ingest.iter_moves(job, machine, ingest.IngestOptions(homing=homing)),
                            PlannerSettings(setpoint_interval_s=interval_s))
    except (ingest.JobError, OSError, ValueError):
        return None
    return round(float(blocks.duration.sum()), 3)


def _since(moment_ns: int | None, started_ns: int) -> float | None:
    return None if moment_ns is None else round((moment_ns - started_ns) * 1e-9, 3)


def write_report(run_dir: str, bags: list[str], machine, args, outcome, started_ns: int) -> dict | None:
    setpoints = recorded(bags, SETPOINTS)
    if not setpoints:
        print(f"{', '.join(bags)}: no {SETPOINTS} messages were recorded; no summary", file=sys.stderr)
        return None
    series = series_from_chunks(setpoints)
    samples = len(series.time_s)
    if outcome.failed_at_ns is not None:
        series = before(series, outcome.failed_at_ns)
    summary = summarize(series, machine, recorded(bags, TRAJECTORY))
    summary.update(motor_summary(series, machine, motor_states(bags), recorded(bags, DIAGNOSTICS),
                                 recorded(bags, FAULTS)))
    summary.update(bag=bags[0], bags=bags, machine=machine.name, planner=args.planner, driver=args.driver,
                   job=args.job, job_id=outcome.job_id, outcome=outcome.message, done=outcome.done,
                   interrupted=outcome.interrupted, wall_time_s=round(outcome.wall_time_s, 3),
                   startup_s=round((series.start_ns - started_ns) * 1e-9, 3),
                   startup_ready_s=_since(outcome.ready_ns, started_ns),
                   startup_loaded_s=_since(outcome.loaded_ns, started_ns),
                   stale_setpoint_samples=samples - len(series.time_s))
    summary.update(planner_summary(recorded(bags, PLANNER_STATUS), outcome.job_id))
    if args.planner != "trapezoid":
        interval = setpoints[0].sample_interval_s
        summary["trapezoid_job_time_s"] = trapezoid_job_time(args.job, machine, args.homing, interval)
    summary["plots"] = write_plots(series, machine, run_dir)
    with open(os.path.join(run_dir, "summary.json"), "w", encoding="utf-8") as stream:
        json.dump(summary, stream, indent=2)
    print(format_summary(summary))
    for line in format_motor_summary(summary):
        print(line)
    print(f"plots           {', '.join(os.path.basename(p) for p in summary['plots'])}")
    print(f"summary         {os.path.join(run_dir, 'summary.json')}", flush=True)
    return summary
