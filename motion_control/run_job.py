"""`motion-control run`: the main job. Starts the node graph as separate processes, loads the job
through gcode_ingest's ~/load_job service once every node is up, waits for the job to end, stops
the graph cleanly, and summarises the recording (summary.json and PNG plots in the run folder)."""
from __future__ import annotations

import argparse
import os
import sys
import time

from machine_models.config import ConfigError, load_machine, machine_path
from motion_control import paths
from motion_control.graph import GraphError, RunningGraph, load_graph
from motion_control.run_drivers import DRIVERS, parse_ports, wire_drivers

PLANNERS = ("trapezoid",)
DEFAULT_MACHINE = "corexy_printer"


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="motion-control run", description=__doc__)
    parser.add_argument("--job", default=paths.builtin_job(), help="job file (default: the built-in demo part)")
    parser.add_argument("--machine", default=DEFAULT_MACHINE, help="machine name or YAML path")
    parser.add_argument("--planner", default="trapezoid", choices=PLANNERS)
    parser.add_argument("--graph", help="graph YAML (default: config/graphs/printer_<planner>.yaml)")
    parser.add_argument("--out", help="run folder (default: runs/<date-time>)")
    parser.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    parser.add_argument("--timeout", type=float, default=600.0, help="give up after this many s")
    parser.add_argument("--homing", default="start", choices=("start", "error"),
                        help="G28: rapid to the start position (default) or refuse the job")
    parser.add_argument("--driver", default="sim", choices=DRIVERS,
                        help="sim: the simulated machine (default); serial: the drivers on --port")
    parser.add_argument("--port", default="", help="serial drivers, one per motor: a=/dev/ttyACM0,b=/dev/ttyACM1,...")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        machine = load_machine(args.machine)
    except ConfigError as error:
        print(f"motion-control run: {error}", file=sys.stderr)
        return 2
    if not _job_is_valid(args.job, machine, args.homing):
        return 1
    run_dir = os.path.abspath(args.out or os.path.join("runs", time.strftime("%Y%m%d-%H%M%S")))
    bag = os.path.join(run_dir, "bag")
    if os.path.exists(bag):
        print(f"motion-control run: {bag} exists already; choose another --out", file=sys.stderr)
        return 2
    os.makedirs(run_dir, exist_ok=True)
    graph_file = args.graph or os.path.join(paths.config_dir(), "graphs", f"printer_{args.planner}.yaml")
    try:
        specs = wire_drivers(load_graph(graph_file), args.driver, parse_ports(args.port),
                             os.path.join(run_dir, "sim"))
    except (GraphError, OSError, ValueError) as error:
        print(f"motion-control run: {error}", file=sys.stderr)
        return 2
    shared = {"machine": machine_path(args.machine)}
    for spec in specs:
        spec.parameters.update(shared)
        if spec.executable == "gcode_ingest":
            spec.parameters.update(homing=args.homing)
        if spec.executable == "bag_recorder":
            spec.parameters.update(output=bag, storage=args.storage)
    print(f"run folder {run_dir}")
    from motion_control.run_session import RunSession  # rclpy only from here on
    with RunSession(RunningGraph(os.path.join(run_dir, "logs"))) as session:
        outcome = session.execute(specs, os.path.abspath(args.job), args.timeout)
    print(outcome.message)
    if not outcome.job_id or not os.path.isdir(bag):
        print("the job did not run; no summary", file=sys.stderr)
        return 1
    from motion_control.run_report import write_report
    write_report(run_dir, bag, machine, args, outcome)
    return 0 if outcome.done else 1


def _job_is_valid(job: str, machine, homing: str) -> bool:
    """Validate before anything starts: a bad job gets its located errors, and no graph."""
    from motion_planner import ingest
    try:
        result = ingest.validate_job(job, machine, ingest.IngestOptions(homing=homing))
    except OSError as error:
        print(f"motion-control run: cannot read {job}: {error.strerror or error}", file=sys.stderr)
        return False
    for error in result.errors:
        print(error, file=sys.stderr)
    return result.ok


if __name__ == "__main__":
    raise SystemExit(main())
