"""The run folder's report: summary.json and PNG plots from the recording, and the printed summary
(with the motors' figures: tracking error, currents, link quality, faults)."""
from __future__ import annotations

import json
import os
import re

from motion_control.run_motors import format_motor_summary, motor_summary
from motion_control.run_plots import write_plots
from motion_control.run_summary import format_summary, series_from_chunks, summarize
from recording.reader import BagReader

SETPOINTS = "/planner/setpoints"
TRAJECTORY = "/job/trajectory"
DIAGNOSTICS = "/diagnostics"
FAULTS = "/motors/faults"
MOTOR_STATE = re.compile(r"^/motors/([^/]+)/state$")


def recorded(bag: str, topic: str) -> list:
    with BagReader(bag) as reader:
        if topic not in reader.topics():
            return []
        return [m.message for m in reader.messages([topic])]


def motor_states(bag: str) -> dict[str, list]:
    """{motor: its MotorState batches} of every /motors/<motor>/state topic recorded."""
    with BagReader(bag) as reader:
        topics = [t for t in reader.topics() if MOTOR_STATE.match(t)]
    return {MOTOR_STATE.match(t).group(1): recorded(bag, t) for t in topics}


def write_report(run_dir: str, bag: str, machine, args, outcome) -> dict:
    setpoints = recorded(bag, SETPOINTS)
    if not setpoints:
        raise RuntimeError(f"{bag}: no {SETPOINTS} messages were recorded")
    series = series_from_chunks(setpoints)
    summary = summarize(series, machine, recorded(bag, TRAJECTORY))
    summary.update(motor_summary(series, machine, motor_states(bag), recorded(bag, DIAGNOSTICS),
                                 recorded(bag, FAULTS)))
    summary.update(bag=bag, machine=machine.name, planner=args.planner, driver=args.driver, job=args.job,
                   job_id=outcome.job_id, outcome=outcome.message, done=outcome.done,
                   wall_time_s=round(outcome.wall_time_s, 3))
    summary["plots"] = write_plots(series, machine, run_dir)
    with open(os.path.join(run_dir, "summary.json"), "w", encoding="utf-8") as stream:
        json.dump(summary, stream, indent=2)
    print(format_summary(summary))
    for line in format_motor_summary(summary):
        print(line)
    print(f"plots           {', '.join(os.path.basename(p) for p in summary['plots'])}")
    print(f"summary         {os.path.join(run_dir, 'summary.json')}")
    return summary
