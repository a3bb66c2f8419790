"""`motion-control fit BAG... --machine M [--out DIR] [--json]`: refit the planner's model from
recordings of ordinary jobs (docs/refitting.md).

Prints every refitted parameter with its standard deviation (beside the nominal value and the
simulator's truth), what was held and why, and the held-out current error before and after;
writes the report (refit.json, current.png, torque_speed.png) to DIR and, when the guard
accepts the fit, the fitted machine YAML (DIR/machine.yaml). Exit 0 when the fit is accepted,
1 when it is rejected or nothing could be identified (the reasons are printed), 2 for bad
arguments or unreadable recordings.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from machine_models.config import ConfigError, machine_from_yaml, machine_path
from machine_models.inverse_model import plant_from_machine
from model_fitting.job_fit import FitSettings, NotIdentifiable, fit_job
from model_fitting.job_samples import MOTION_SOURCES
from model_fitting.refit import concatenate, messages_from_bag, samples_of
from model_fitting.refit_guard import judge, nominal_value
from model_fitting.refit_output import fit_results, write_refit
from recording.reader import BagReader, NotABagError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="motion-control fit", description=__doc__.split("\n\n")[0])
    parser.add_argument("bags", nargs="+", metavar="BAG", help="recordings (rosbag2 directories) of jobs")
    parser.add_argument("--machine", help="machine name or YAML path (default: the one stored in the first bag)")
    parser.add_argument("--out", help="report directory (default runs/fit-<date-time>)")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--source", choices=(*MOTION_SOURCES, "compare"), default="encoder",
                        help="the motion the current is paired with (compare: fit each, report all, keep encoder)")
    parser.add_argument("--min-speed", type=float, default=FitSettings.min_speed_rad_s,
                        help="rad/s: slower motor samples are not fitted")
    parser.add_argument("--prior-relative-std", type=float, default=FitSettings.prior_relative_std,
                        help="> 0: the machine's model enters the fit as a prior, values +- this fraction")
    parser.add_argument("--min-improvement", type=float, default=0.0,
                        help="the guard's required fraction by which the held-out RMS error must drop")
    return parser


def _machine_yaml(args, first_bag: str) -> tuple[str, str]:
    """(YAML text, where it came from)."""
    if args.machine:
        path = machine_path(args.machine)
        with open(path, encoding="utf-8") as handle:
            return handle.read(), path
    with BagReader(first_bag) as reader:
        text = reader.machine_yaml()
    if text is None:
        raise ConfigError(f"{first_bag}: no machine configuration stored; give --machine")
    return text, f"{first_bag} (stored machine)"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    settings = FitSettings(min_speed_rad_s=args.min_speed, prior_relative_std=args.prior_relative_std)
    problems = settings.problems() + ([] if 0.0 <= args.min_improvement < 1.0 else
                                      [f"--min-improvement: must be in [0, 1), got {args.min_improvement}"])
    if problems:
        print("motion-control fit: " + "; ".join(problems), file=sys.stderr)
        return 2
    try:
        text, origin_machine = _machine_yaml(args, args.bags[0])
        machine = machine_from_yaml(text, origin_machine)
        recorded = []
        for bag in args.bags:
            with BagReader(bag) as reader:
                recorded.append(messages_from_bag(reader))
    except (ConfigError, NotABagError, OSError, KeyError) as error:
        print(f"motion-control fit: {error}", file=sys.stderr)
        return 2
    origin = ", ".join(args.bags)
    prior = plant_from_machine(machine)
    sources = MOTION_SOURCES if args.source == "compare" else (args.source,)
    outcomes = {}
    try:
        for source in sources:
            samples = concatenate([samples_of(machine, messages, source) for messages in recorded])
            outcomes[source] = (fit_job(prior, machine.actuator_names, machine.axis_names, samples, settings), samples)
    except NotIdentifiable as error:
        print(f"motion-control fit: not fitted: {error}", file=sys.stderr)
        return 1
    except ValueError as error:
        print(f"motion-control fit: {error}", file=sys.stderr)
        return 2
    kept = "encoder" if args.source == "compare" else args.source
    fit, samples = outcomes[kept]
    verdict = judge(fit, prior, machine.actuator_names, machine.axis_names, args.min_improvement)
    out = args.out or os.path.join("runs", time.strftime("fit-%Y%m%d-%H%M%S"))
    paths = write_refit(out, fit, samples, text, origin, machine.actuator_names, settings.block_s,
                        settings.holdout_every, settings.min_speed_rad_s)
    if not verdict.accepted:
        os.remove(paths.pop("machine.yaml"))
    results = fit_results(fit, origin)
    results.update(accepted=verdict.accepted, rejected_because=list(verdict.reasons), files=paths,
                   truth=_truth(machine, fit), nominal={name: nominal_value(prior, name, machine.actuator_names,
                                                                            machine.axis_names) for name in fit.fitted})
    if args.source == "compare":
        results["motion_sources"] = {s: {"before": f.before.__dict__, "after": f.after.__dict__}
                                     for s, (f, _) in outcomes.items()}
    with open(paths["refit.json"], "w", encoding="utf-8") as handle:
        json.dump(results, handle, indent=2, sort_keys=True)
    if args.json:
        print(json.dumps(results, sort_keys=True))
    else:
        print("\n".join(summary_lines(results, outcomes)))
    return 0 if verdict.accepted else 1


def _truth(machine, fit) -> dict:
    truth = plant_from_machine(machine, truth=True)
    return {name: nominal_value(truth, name, machine.actuator_names, machine.axis_names)
            for name in (*fit.fitted, *fit.held)}


def summary_lines(results: dict, outcomes: dict) -> list[str]:
    lines = [f"refit of {results['origin']} ({results['motion_source']} motion, {results['current_source']} current, "
             f"clock: {results['clock']}, "
             f"{results['samples_fitted']} samples fitted)",
             f"{'parameter':<40} {'fitted':>12} {'std':>10} {'nominal':>12} {'sim truth':>12}"]
    for name, std in results["uncertainty"].items():
        lines.append(f"{name:<40} {results['params'][name]:>12.6g} {std:>10.3g} {results['nominal'][name]:>12.6g} "
                     f"{results['truth'][name]:>12.6g}")
    if results["held"]:
        lines.append("held at the prior: " + ", ".join(results["held"]))
    for combination in results["degenerate"]:
        lines.append(f"degenerate: {combination}")
    if results["not_excited"]:
        lines.append("not excited: " + ", ".join(results["not_excited"]))
    if results["weak"]:
        lines.append("too uncertain to publish (held): " + ", ".join(results["weak"]))
    error = results["current_error_a"]
    lines.append(f"held-out current error  before: {error['before']['mae']:.4f} A MAE, {error['before']['rms']:.4f} A RMS"
                 f"   after: {error['after']['mae']:.4f} A MAE, {error['after']['rms']:.4f} A RMS "
                 f"({error['after']['samples']} samples)")
    if results["plan_error_a"]:
        lines.append("plan error (cur_cmd against the setpoints' predicted current, RMS): " + ", ".join(
            f"{motor} {e['rms']:.4f} A" for motor, e in results["plan_error_a"].items()))
    if len(outcomes) > 1:
        for source, (fit, _) in outcomes.items():
            lines.append(f"  motion from {source:<9} held-out RMS before {fit.before.rms_a:.4f} A, after {fit.after.rms_a:.4f} A")
    lines.append("accepted" if results["accepted"] else "rejected: " + "; ".join(results["rejected_because"]))
    lines.append("wrote " + ", ".join(results["files"].values()))
    return lines
