"""`motion-control run --refit` (what `make run` runs): the refit loop closing on one machine.

The job runs twice. model_fitter starts first and outlives both passes (it keeps its window
of telemetry and its latched model). Pass 1: the graph plans from the nominal model while
model_fitter takes in the live telemetry and setpoints; after the job, model_fitter refits from
that window (/model_fitter/refit, in its worker thread) and, if the guard accepts, publishes the
model on /model/params (latched). Pass 2: a fresh graph (the simulated machine starts again
where pass 1 started, so both passes run the same job from the same state), started while the
fit runs; its job is loaded once the refit has ended, so its planner has adopted the latched
model before the job and plans with it, at the margin its margin_rule makes of the model's
held-out error. The summary compares the passes (run_compare.py).

Folders: <run>/pass1, <run>/pass2 (each a run folder: bag, summary.json, plots, logs),
<run>/models/model-v<version> (model_fitter's accepted model: machine.yaml, report, plots),
<run>/logs/model_fitter.log, <run>/summary.json (both passes and the comparison).
"""
from __future__ import annotations

import copy
import json
import os
import sys

from machine_models.config import machine_path
from motion_control.graph import NodeSpec, RunningGraph
from motion_control.paths import config_dir
from motion_control.run_drivers import parse_ports, wire_drivers

PASSES = 2
FITTER = "model_fitter"
REFIT_TIMEOUT_S = 240.0     # a fit of a 15 s job's window: tens of seconds on the shared 2 cores
FITTER_START_S = 120.0
PASS2_MARGIN_RULE = "model_error"   # pass 2's planner: the margin follows the fitted model's error


def fitter_spec(machine_arg: str, models_dir: str) -> NodeSpec:
    """model_fitter for the run: refits only when asked (after pass 1: pass 1 plans from the
    nominal model throughout), accepted models written to models_dir."""
    return NodeSpec(FITTER, FITTER, [os.path.join(config_dir(), "nodes", "model_fitter.yaml")],
                    {"machine": machine_path(machine_arg), "refit_period_s": 0.0, "output_dir": models_dir})


def pass_specs(specs: list[NodeSpec], args, pass_dir: str, number: int) -> list[NodeSpec]:
    """The graph of one pass: its own bag and simulator ptys; pass 2's planner follows the model's certainty."""
    mine = wire_drivers(copy.deepcopy(specs), args.driver, parse_ports(args.port), os.path.join(pass_dir, "sim"))
    for spec in mine:
        if spec.executable.endswith("_planner") and number > 1:
            spec.parameters.update(margin_rule=PASS2_MARGIN_RULE)
    return mine


def run_refit(specs, args, machine, run_dir: str, interrupts, started_ns: int, set_run_parameters) -> int:
    """Both passes and their report; the exit code of `run` (0 both passes done)."""
    from motion_control.run_compare import format_comparison, pass_figures
    from motion_control.run_report import recordings_of, write_report
    from motion_control.run_job import EXIT_INTERRUPTED
    from motion_control.run_session import Interrupted, NodeFailed, RunSession

    pass_dirs = [os.path.join(run_dir, f"pass{n}") for n in range(1, PASSES + 1)]
    outcomes, summaries, refits = [], [], []
    seen = None
    interrupts.stage = "session"
    with RunSession(RunningGraph(os.path.join(pass_dirs[0], "logs")), interrupts, args.recorder_fatal) as session:
        try:
            session.start_side_node(fitter_spec(args.machine, os.path.join(run_dir, "models")),
                                    RunningGraph(os.path.join(run_dir, "logs")), "/model_fitter/refit", FITTER_START_S)
            for number, pass_dir in enumerate(pass_dirs, start=1):
                if number > 1:
                    session.new_pass(RunningGraph(os.path.join(pass_dir, "logs")))
                mine = pass_specs(specs, args, pass_dir, number)
                description = set_run_parameters(mine, args, machine, os.path.join(pass_dir, "bag"))
                print(f"pass {number}: {'nominal model' if number == 1 else 'the refitted model'}; "
                      f"folder {pass_dir}", flush=True)
                def wait_for_refit():
                    refits.append(session.wait_refit(seen, REFIT_TIMEOUT_S))
                    print(f"refit: {refits[-1].message}", flush=True)
                outcome = session.execute(mine, os.path.abspath(args.job), args.timeout,
                                          before_load=wait_for_refit if number > 1 else None)
                print(f"pass {number}: {outcome.message}", flush=True)
                outcomes.append((pass_dir, outcome, description))
                if outcome.emergency:
                    return EXIT_INTERRUPTED
                if not outcome.done:
                    break
                if number == 1:
                    print("refit: model_fitter refits from pass 1's live data (pass 2 starts meanwhile)", flush=True)
                    seen = session.start_refit()
        except Interrupted:
            print("interrupted between passes", file=sys.stderr, flush=True)
        except NodeFailed as error:
            print(f"refit run stopped: {error}", file=sys.stderr, flush=True)
    interrupts.stage = "report"
    for pass_dir, outcome, description in outcomes:
        bags = recordings_of(outcome, description)
        if not bags:
            continue
        print(f"--- {os.path.basename(pass_dir)}", flush=True)
        try:
            summary = write_report(pass_dir, bags, machine, args, outcome, started_ns)
        except (ValueError, OSError) as error:
            print(f"no summary of {pass_dir}: {error}", file=sys.stderr)
            continue
        if summary is not None:
            summaries.append((pass_dir, bags[0], summary))
    figures = [pass_figures(os.path.basename(d), bag, machine, s) for d, bag, s in summaries]
    refit = refits[-1] if refits else None
    refit_text = refit.message if refit else "not run"
    if figures:
        print("--- the passes compared", flush=True)
        for line in format_comparison(figures, refit_text):
            print(line)
    with open(os.path.join(run_dir, "summary.json"), "w", encoding="utf-8") as stream:
        json.dump({"refit": {"published": refit.published, "version": refit.version, "message": refit.message,
                             **refit.values} if refit else None,
                   "passes": [f.as_dict() for f in figures],
                   "pass_summaries": [os.path.join(d, "summary.json") for d, _, _ in summaries]},
                  stream, indent=2, default=str)
    print(f"summary         {os.path.join(run_dir, 'summary.json')}", flush=True)
    done = len(outcomes) == PASSES and all(o.done for _, o, _ in outcomes)
    if any(o.interrupted for _, o, _ in outcomes):
        return EXIT_INTERRUPTED
    return 0 if done else 1
