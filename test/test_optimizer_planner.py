"""The optimizing planner's receding horizon on the built-in demo part, through
`motion-control plan`: Adam's solutions are the plan (the hard check accepts them), the sampled
setpoints keep the margin, and the fallback count agrees with the reason reported."""
import contextlib
import io
import json
from pathlib import Path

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
