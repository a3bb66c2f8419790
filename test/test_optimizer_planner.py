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


def test_moves_that_end_at_a_pause_point_are_committed_to_it_while_the_job_goes_on():
    """A pause point (a stop row) ends the moves handed out while the job still runs (more come
    after the resume), so the path is not finished. The machine must rest at the point itself,
    so the commits reach it exactly (where the stream then holds: test_optimizer_timing's
    rest_sample test)."""
    machine = load_machine("corexy_printer")
    planner = OptimizingPlanner(machine)
    points = np.array([[0.0, 0.0, 0.0, 0.0], [0.06, 0.0, 0.0, 0.0], [0.06, 0.04, 0.0, 0.0], [0.06, 0.04, 0.0, 0.0]])
    planner.add(MoveBatch.from_arrays(points[:-1], points[1:], np.full(3, 0.1), line=np.array([4, 5, 6])))
    parts = [planner.step(t) for t in np.arange(0.1, 4.0, 0.1)]       # live: the clock asks for more
    moved = [p for p in parts if len(p)]
    assert not planner.path.finished
    assert moved[-1].s[-1] == planner.path.final_s and moved[-1].v[-1] == 0.0
    assert planner.path.rest_at(np.array([moved[-1].s[-1]]))[0]
