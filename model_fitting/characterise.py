"""`motion-control characterise`: run a characterisation routine, record it, fit it, report.

    characterise motor --machine M --motor NAME --flywheel-inertia J --out DIR   flywheel current steps
    characterise chirp --machine M --axis x --amplitude A --start-hz F0 --end-hz F1 --duration T --out DIR
    characterise rl    --machine M --motor NAME --out DIR                       R/L self-measurement
    characterise fit BAG --out DIR                                              fit a recording again
    characterise bench --machine M --motor NAME --flywheel-inertia J --out FILE the flywheel bench as a
                                                                                machine YAML (sim_machine)

A routine runs through the driver bridges (ROS: their services and /planner/setpoints), or with
--simulate on an in-process simulated machine, faster than real time and without ROS. Either
way DIR gets bag/ (the recording), results.json (fitted, nominal and, for the simulator, true
values with the RMS current residual of each fit) and fit.png (the fit over the measurements).
Exit codes: 0 done, 1 the run or the fit failed, 2 refused parameters.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from machine_models import kinematics
from machine_models.config import ConfigError, MachineConfig, load_machine
from model_fitting.characterisation import RoutineError, rl_request
from model_fitting.chirp_program import chirp_test
from model_fitting.fit_recording import fit_recording
from model_fitting.flywheel_bench import bench_yaml, flywheel_bench
from model_fitting.kinematic_fit import moved_motors
from model_fitting.motor_program import motor_test
from model_fitting.report import summary_lines, write_report

STANDING_SLACK_M = 10e-6   # how far off a workspace edge a motor at rest may read (a few counts)


def _csv_floats(text: str) -> list[float]:
    try:
        return [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _common(parser: argparse.ArgumentParser, with_machine: bool = True) -> None:
    if with_machine:
        parser.add_argument("--machine", default="corexy_printer", help="machine name or YAML path")
        parser.add_argument("--simulate", action="store_true",
                            help="run on an in-process simulated machine (no ROS) instead of the bridges")
        parser.add_argument("--seed", type=int, default=0, help="with --simulate: sensor noise seed")
        parser.add_argument("--sim-truth", action="store_true",
                            help="the bridges drive sim_machine: report the simulator's true values too")
        parser.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"), help="bag storage")
    parser.add_argument("--out", required=True, help="output directory (bag/, results.json, fit.png)")
    parser.add_argument("--motor-fit", action="append", default=[], metavar="FILE[:MOTORS]",
                        help="results.json of a motor test whose kt, kd, friction and ke the chirp fit uses, "
                             "for its motor or the comma-separated MOTORS (repeatable)")
    parser.add_argument("--rl-fit", action="append", default=[], metavar="FILE",
                        help="results.json of an R/L measurement whose R and L the ke fit uses (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="motion-control characterise",
                                     description="run, record and fit a characterisation routine (seed 5.5)")
    commands = parser.add_subparsers(dest="command", required=True)
    motor = commands.add_parser("motor", help="flywheel current steps: kt, kd, Coulomb friction, ke")
    motor.add_argument("--motor", required=True)
    motor.add_argument("--flywheel-inertia", type=float, required=True, help="flywheel inertia, kg m^2")
    motor.add_argument("--levels", type=_csv_floats, help="current levels, A (default: geometric up to the limit)")
    motor.add_argument("--max-speed", type=float, help="refuse levels predicted above this speed, rad/s")
    _common(motor)
    chirp = commands.add_parser("chirp", help="a chirp on one axis: the axis's Coulomb and viscous friction")
    chirp.add_argument("--axis", required=True)
    chirp.add_argument("--amplitude", type=float, required=True, help="m")
    chirp.add_argument("--start-hz", type=float, required=True)
    chirp.add_argument("--end-hz", type=float, required=True)
    chirp.add_argument("--duration", type=float, required=True, help="s, the chirp itself")
    chirp.add_argument("--sweep", default="linear", help="linear | log")
    chirp.add_argument("--taper", type=float, help="s of window taper at each end")
    chirp.add_argument("--centre", type=_csv_floats, help="m per axis (default: the middle of the axis's travel)")
    chirp.add_argument("--sample-interval", type=float, default=0.001, help="setpoint interval, s")
    _common(chirp)
    rl = commands.add_parser("rl", help="the driver's R/L self-measurement, checked on its telemetry")
    rl.add_argument("--motor", required=True)
    rl.add_argument("--target-current", type=float, help="A (default: 40%% of the current limit)")
    rl.add_argument("--max-voltage", type=float, help="V (default: 4 x nominal R x target current)")
    _common(rl)
    fit = commands.add_parser("fit", help="fit an existing characterisation recording again")
    fit.add_argument("bag")
    _common(fit, with_machine=False)
    bench = commands.add_parser("bench", help="write the flywheel bench as a machine YAML for sim_machine")
    bench.add_argument("--machine", default="corexy_printer")
    bench.add_argument("--motor", required=True)
    bench.add_argument("--flywheel-inertia", type=float, required=True)
    bench.add_argument("--out", required=True, help="YAML file to write")
    return parser


def machine_text(machine: MachineConfig) -> str:
    with open(machine.source, encoding="utf-8") as stream:
        return stream.read()


def read_json(path: str) -> dict:
    with open(path, encoding="utf-8") as stream:
        return json.load(stream)


def motor_fits(specs: list[str]) -> dict[str, dict]:
    """{motor: motor-test results} from FILE[:MOTORS] arguments."""
    fits = {}
    for spec in specs:
        path, _, motors = spec.partition(":")
        results = read_json(path)
        if results.get("kind") != "motor":
            raise ValueError(f"{path}: not the results of a motor test")
        for motor in (motors.split(",") if motors else [results["motor"]]):
            fits[motor] = results
    return fits


def rl_fits(paths: list[str]) -> dict[str, dict]:
    fits = {}
    for path in paths:
        results = read_json(path)
        if results.get("kind") != "rl":
            raise ValueError(f"{path}: not the results of an R/L measurement")
        fits[results["motor"]] = results
    return fits


def bag_path(out_dir: str) -> str:
    path = os.path.join(out_dir, "bag")
    if os.path.exists(path):
        raise ValueError(f"{path} exists already; a recording never overwrites")
    os.makedirs(out_dir, exist_ok=True)
    return path


def fit_and_report(bag: str, args) -> int:
    outcome = fit_recording(bag, motor_fits(args.motor_fit), rl_fits(args.rl_fit))
    paths = write_report(outcome, args.out)
    print("\n".join(summary_lines(outcome.results)))
    print(f"results {paths['results']}\nfigure  {paths['figure']}\nbag     {bag}")
    return 0


def _record(kind: str, machine: MachineConfig, parameters: dict, simulated: bool, **extra) -> dict:
    return {"kind": kind, "machine": machine.name, "parameters": parameters, "simulated": simulated,
            "started_unix_s": time.time(), **extra}


def command_motor(args) -> int:
    machine = load_machine(args.machine)
    test = motor_test(machine, args.motor, args.flywheel_inertia, args.levels, max_speed_rad_s=args.max_speed)
    bag = bag_path(args.out)
    record = _record("motor", machine, test.as_dict(), args.simulate or args.sim_truth, motor=args.motor)
    if args.simulate:
        from model_fitting import sim_run
        from motor_driver_bridge.simulation import MachineSimulator
        bench = flywheel_bench(machine, args.motor, args.flywheel_inertia)
        sim = MachineSimulator(bench, seed=args.seed)
        records = sim_run.run_motor_test(sim, test)
        sim_run.write_run(bag, bench, bench_yaml(machine, args.motor, args.flywheel_inertia), record, records,
                          [args.motor], args.storage)
    else:
        from model_fitting import characterise_node as ros

        def steps(session, record):
            record["answers"] = ros.run_current_steps(session, test)
        ros.run_recorded(machine, machine_text(machine), bag, [args.motor], args.storage, record, steps)
    return fit_and_report(bag, args)


def command_rl(args) -> int:
    machine = load_machine(args.machine)
    request = rl_request(machine, args.motor, args.target_current, args.max_voltage)
    parameters = {"target_current_a": request.target_current_a, "max_voltage_v": request.max_voltage_v}
    bag = bag_path(args.out)
    record = _record("rl", machine, parameters, args.simulate or args.sim_truth, motor=args.motor)
    if args.simulate:
        from model_fitting import sim_run
        from motor_driver_bridge.simulation import MachineSimulator
        records, record["driver_result"] = sim_run.run_rl(MachineSimulator(machine, seed=args.seed), request)
        sim_run.write_run(bag, machine, machine_text(machine), record, records, [args.motor], args.storage)
    else:
        from model_fitting import characterise_node as ros

        def measure(session, record):
            record["driver_result"] = ros.run_measurement(session, request)
        ros.run_recorded(machine, machine_text(machine), bag, [args.motor], args.storage, record, measure)
        if not record["driver_result"]["ok"]:
            print(f"the driver's measurement failed: {record['driver_result']['message']}", file=sys.stderr)
    return fit_and_report(bag, args)


def chirp_motors(machine: MachineConfig, axis: str) -> list[str]:
    if axis not in machine.axis_names:
        raise RoutineError("chirp test", [f"no axis {axis!r} in {machine.name} (axes: {', '.join(machine.axis_names)})"])
    return [machine.actuator_names[k] for k in moved_motors(machine.kinematic_params, [machine.axis_names.index(axis)])]


def start_from_positions(machine: MachineConfig, positions: dict[str, float]) -> np.ndarray:
    """Axis positions of the observed actuator positions; motors without telemetry are taken
    where the machine starts. An axis standing at a workspace edge reads either side of it (a
    closed-loop motor at rest sits a few encoder counts off its setpoint): within
    STANDING_SLACK_M of the edge it is taken at the edge, so the chirp's held axis stays inside;
    farther out it is left as read, and the chirp test refuses it."""
    params = machine.kinematic_params
    actuators = np.array(kinematics.inverse_kinematics(params, machine.start_position_m), dtype=float)
    for motor, position in positions.items():
        actuators[machine.actuator_names.index(motor)] = position
    axes = np.asarray(kinematics.forward_kinematics(params, actuators), dtype=float)
    low, high = machine.workspace_min_m, machine.workspace_max_m
    xyz = axes[:3]
    near = (xyz >= low - STANDING_SLACK_M) & (xyz <= high + STANDING_SLACK_M)
    axes[:3] = np.where(near, np.clip(xyz, low, high), xyz)
    return axes


def command_chirp(args) -> int:
    machine = load_machine(args.machine)
    motors = chirp_motors(machine, args.axis)

    def build(start_m):
        return chirp_test(machine, args.axis, args.amplitude, args.start_hz, args.end_hz, args.duration, args.sweep,
                          start_m=start_m, centre_m=args.centre, taper_s=args.taper,
                          sample_interval_s=args.sample_interval)

    planned = build(None)     # refuse bad parameters before anything starts
    bag = bag_path(args.out)
    record = _record("chirp", machine, planned.as_dict(), args.simulate or args.sim_truth)
    if args.simulate:
        from model_fitting import sim_run
        from motor_driver_bridge.simulation import MachineSimulator
        records, due_us = sim_run.run_chirp(MachineSimulator(machine, seed=args.seed), planned)
        sim_run.write_run(bag, machine, machine_text(machine), record, records, motors, args.storage, planned, due_us)
    else:
        from model_fitting import characterise_node as ros

        def stream(session, record):
            # the chirp starts where the motors stand now
            chirp = build(start_from_positions(machine, dict(zip(motors, session.observed_positions(motors)))))
            record["parameters"] = chirp.as_dict()
            session.record(record)
            ros.stream_chirp(session, chirp, f"characterise-chirp-{int(record['started_unix_s'])}")
        ros.run_recorded(machine, machine_text(machine), bag, motors, args.storage, record, stream)
    return fit_and_report(bag, args)


def command_fit(args) -> int:
    return fit_and_report(args.bag, args)


def command_bench(args) -> int:
    machine = load_machine(args.machine)
    text = bench_yaml(machine, args.motor, args.flywheel_inertia)
    flywheel_bench(machine, args.motor, args.flywheel_inertia)   # refuses what the simulator would
    with open(args.out, "w", encoding="utf-8") as stream:
        stream.write(text)
    print(args.out)
    return 0


COMMANDS = {"motor": command_motor, "chirp": command_chirp, "rl": command_rl, "fit": command_fit,
            "bench": command_bench}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return COMMANDS[args.command](args)
    except (RoutineError, ConfigError) as error:
        print(f"characterise: {error}", file=sys.stderr)
        return 2
    except (ValueError, OSError, RuntimeError) as error:
        print(f"characterise: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
