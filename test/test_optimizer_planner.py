"""The optimizing planner's receding horizon on the built-in demo part, through
`motion-control plan`: Adam's solutions are the plan (the hard check accepts them), the sampled
setpoints keep the margin, and the fallback count agrees with the reason reported; what one
horizon commits."""
import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np

from machine_models.config import load_machine
from motion_planner.ingest.moves import MoveBatch
from motion_planner.optimizer.planner import OptimizerOptions, OptimizingPlanner
from motion_planner.plan import main_plan

DEMO = str(Path(__file__).resolve().parents[1] / "motion_planner" / "data" / "demo_part.gcode")


def test_adam_is_accepted_on_most_solves_and_the_samples_keep_the_margin():
    stream = io.StringIO()
    with contextlib.redirect_stdout(stream):
        assert main_plan([DEMO, "--machine", "corexy_printer", "--planner", "optimizer", "--json"]) == 0
    report = json.loads(stream.getvalue())
    assert report["solves"] >= 2
    assert report["fallbacks"] <= report["solves"] // 2
    assert (report["fallbacks"] > 0) == bool(report["last_fallback"])
    assert report["max_current_ratio"] <= report["current_margin"] * 1.02


def test_a_horizon_whose_points_run_out_commits_part_of_what_it_covers_not_its_stop():
    """On dense geometry the grid's points run out before horizon_m; the commit is then a
    fraction of the path the grid covers, so the machine does not stop where the points end."""
    machine = load_machine("corexy_printer")
    planner = OptimizingPlanner(machine, OptimizerOptions(n_points=400))   # 400 points cover ~0.2 m of a line
    line = np.array([[0.0, 0.0, 0.0, 0.0], [0.2, 0.2, 0.0, 0.0]])
    planner.add(MoveBatch.from_arrays(line[:1], line[1:], np.array([0.2]), line=np.array([1])))
    planner.finish()
    first = planner.step(math.inf)
    assert first.v[-1] > 0.1
    assert 0.1 < first.s[-1] < 0.19
