"""The run folder's report: summary.json and PNG plots from the recording, and the printed summary."""
from __future__ import annotations

import json
import os

from motion_control.run_plots import write_plots
from motion_control.run_summary import format_summary, series_from_chunks, summarize
from recording.reader import BagReader

SETPOINTS = "/planner/setpoints"
TRAJECTORY = "/job/trajectory"


def recorded(bag: str, topic: str) -> list:
    with BagReader(bag) as reader:
        if topic not in reader.topics():
            return []
        return [m.message for m in reader.messages([topic])]


def write_report(run_dir: str, bag: str, machine, args, outcome) -> dict:
    setpoints = recorded(bag, SETPOINTS)
    if not setpoints:
        raise RuntimeError(f"{bag}: no {SETPOINTS} messages were recorded")
    series = series_from_chunks(setpoints)
    summary = summarize(series, machine, recorded(bag, TRAJECTORY))
    summary.update(bag=bag, machine=machine.name, planner=args.planner, job=args.job,
                   job_id=outcome.job_id, outcome=outcome.message, done=outcome.done,
                   wall_time_s=round(outcome.wall_time_s, 3))
    summary["plots"] = write_plots(series, machine, run_dir)
    with open(os.path.join(run_dir, "summary.json"), "w", encoding="utf-8") as stream:
        json.dump(summary, stream, indent=2)
    print(format_summary(summary))
    print(f"plots           {', '.join(os.path.basename(p) for p in summary['plots'])}")
    print(f"summary         {os.path.join(run_dir, 'summary.json')}")
    return summary
