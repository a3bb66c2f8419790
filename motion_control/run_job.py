"""`motion-control run`: the main job. Starts the node graph of the machine (one driver bridge per
actuator, the chosen planner) as separate processes, loads the job through gcode_ingest's
~/load_job service once every node is up, waits for the job to end, stops the graph cleanly, and
summarises the recording (summary.json and PNG plots in the run folder).

Ctrl-C (or SIGTERM) once halts the job, then summarises and exits with 130; a second Ctrl-C is
an emergency stop and exits at once. The nodes die with this process however it ends.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

from machine_models.config import ConfigError, load_machine, machine_path
from motion_control import paths
from motion_control.graph import PLANNER_EXECUTABLES, GraphError, default_graph, load_graph
from motion_control.run_drivers import DRIVERS, parse_ports, wire_drivers

DEFAULT_MACHINE = "corexy_printer"
EXIT_INTERRUPTED = 130


class Interrupts:
    """Counts SIGINT and SIGTERM. While the session runs it polls the count; after it (the
    report), an interrupt ends the process quietly with 130: never a traceback.

    Python runs a signal's handler only once the main thread is back from C, and the session
    waits in rcl for up to 50 ms at a time: the signal's wakeup byte (signal.set_wakeup_fd)
    wakes a thread that calls `wake` (the session triggers its wait's guard condition), so an
    interrupt is acted on at once."""

    def __init__(self):
        self.count = 0
        self.stage = "start"          # start -> session -> report
        self.wake = None              # called from a thread at each signal
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._on_signal)
        read_end, write_end = os.pipe()
        os.set_blocking(write_end, False)
        signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
        threading.Thread(target=self._relay, args=(read_end,), name="interrupt_wakeup", daemon=True).start()

    def _relay(self, read_end: int) -> None:
        while os.read(read_end, 64):
            wake = self.wake
            if wake is not None:
                wake()

    def _on_signal(self, *_):
        self.count += 1
        if self.stage == "report" or (self.stage == "start" and self.count > 1):
            raise SystemExit(EXIT_INTERRUPTED)


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="motion-control run", description=__doc__.split("\n\n")[0])
    parser.add_argument("--job", help="job file (default: the machine's built-in job, machine.demo_job)")
    parser.add_argument("--machine", default=DEFAULT_MACHINE, help="machine name or YAML path")
    parser.add_argument("--planner", default="optimizer", choices=tuple(PLANNER_EXECUTABLES),
                        help="optimizer (default: the model-based planner) or trapezoid (the baseline)")
    parser.add_argument("--graph", help="graph YAML (default: config/graphs/motion_control.yaml)")
    parser.add_argument("--out", help="run folder (default: runs/<date-time>)")
    parser.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    parser.add_argument("--timeout", type=float, default=600.0, help="give up after this many s")
    parser.add_argument("--homing", default="start", choices=("start", "error"),
                        help="G28: rapid to the start position (default) or refuse the job")
    parser.add_argument("--driver", default="sim", choices=DRIVERS,
                        help="sim: the simulated machine (default); serial: the drivers on --port")
    parser.add_argument("--port", default="", help="serial drivers, one per motor: a=/dev/ttyACM0,b=/dev/ttyACM1,...")
    parser.add_argument("--recorder-fatal", action="store_true",
                        help="a crashed recorder ends the run (default: it is restarted into bag.1, ...)")
    parser.add_argument("--refit", action="store_true",
                        help="run the job twice: pass 1 on the nominal model while model_fitter refits from "
                             "it, pass 2 on the model it published (make run; motion_control/run_refit.py)")
    return parser.parse_args(argv)


def process_start_ns() -> int:
    """When this process started (ROS/wall time, ns): the start-up time counts the imports too."""
    with open("/proc/self/stat") as stream:
        ticks = int(stream.read().rsplit(")", 1)[1].split()[19])
    with open("/proc/uptime") as stream:
        uptime_s = float(stream.read().split()[0])
    return time.time_ns() - int((uptime_s - ticks / os.sysconf("SC_CLK_TCK")) * 1e9)


def main(argv=None) -> int:
    started_ns = process_start_ns()
    interrupts = Interrupts()
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        machine = load_machine(args.machine)
        args.job = args.job or paths.builtin_job(machine)
        specs = load_graph(args.graph or default_graph(), machine.actuator_names, args.planner)
    except (ConfigError, GraphError, OSError) as error:
        print(f"motion-control run: {error}", file=sys.stderr)
        return 2
    if args.refit and args.driver != "sim":
        print("motion-control run: --refit runs on the simulated machine (--driver sim): pass 2 must start "
              "from the state pass 1 started from", file=sys.stderr)
        return 2
    if not _job_is_valid(args.job, machine, args.homing):
        return 1
    run_dir = os.path.abspath(args.out or os.path.join("runs", time.strftime("%Y%m%d-%H%M%S")))
    bag = os.path.join(run_dir, "pass1" if args.refit else "", "bag")
    if os.path.exists(bag):
        print(f"motion-control run: {bag} exists already; choose another --out", file=sys.stderr)
        return 2
    try:
        specs = wire_drivers(specs, args.driver, parse_ports(args.port), os.path.join(run_dir, "sim"))
    except ValueError as error:
        print(f"motion-control run: {error}", file=sys.stderr)
        return 2
    if interrupts.count:
        return EXIT_INTERRUPTED
    os.makedirs(run_dir, exist_ok=True)
    if args.refit:
        print(f"run folder {run_dir}", flush=True)
        from motion_control.run_refit import run_refit
        return run_refit(specs, args, machine, run_dir, interrupts, started_ns, _set_run_parameters)
    description = _set_run_parameters(specs, args, machine, bag)
    print(f"run folder {run_dir}", flush=True)
    from motion_control.graph import RunningGraph
    from motion_control.run_session import RunSession  # rclpy only from here on
    interrupts.stage = "session"
    with RunSession(RunningGraph(os.path.join(run_dir, "logs")), interrupts, args.recorder_fatal) as session:
        outcome = session.execute(specs, os.path.abspath(args.job), args.timeout)
    interrupts.stage = "report"
    print(outcome.message, flush=True)
    if outcome.emergency:
        return EXIT_INTERRUPTED
    from motion_control.run_report import recordings_of, write_report
    bags = recordings_of(outcome, description)
    if not bags:
        print("the job did not run; no summary", file=sys.stderr)
        return EXIT_INTERRUPTED if outcome.interrupted else 1
    try:
        write_report(run_dir, bags, machine, args, outcome, started_ns)
    except (ValueError, OSError) as error:   # e.g. the job failed before its first setpoint was due
        print(f"no summary: {error}", file=sys.stderr)
    if outcome.interrupted:
        return EXIT_INTERRUPTED
    return 0 if outcome.done else 1


def _set_run_parameters(specs, args, machine, bag: str) -> str:
    """The machine, job options and bag for the nodes; returns the recording's description."""
    description = (f"motion-control run: job {os.path.abspath(args.job)}; machine {machine.name}; "
                   f"planner {args.planner}; driver {args.driver}")
    for spec in specs:
        spec.parameters.update(machine=machine_path(args.machine))
        if spec.executable == "gcode_ingest":
            spec.parameters.update(homing=args.homing)
        if spec.executable == "bag_recorder":
            spec.parameters.update(output=bag, storage=args.storage, description=description)
    return description


def _job_is_valid(job: str, machine, homing: str) -> bool:
    """Validate before anything starts: a bad job gets its located errors, and no graph."""
    from motion_planner import ingest
    from motion_planner.ingest.check import empty_job_error
    try:
        result = ingest.validate_job(job, machine, ingest.IngestOptions(homing=homing))
    except OSError as error:
        print(f"motion-control run: cannot read {job}: {error.strerror or error}", file=sys.stderr)
        return False
    for error in result.errors:
        print(error, file=sys.stderr)
    empty = empty_job_error(result)
    if empty:
        print(empty, file=sys.stderr)
    return result.ok and not empty


if __name__ == "__main__":
    raise SystemExit(main())
