"""The optimizing planner's receding horizon on an acceleration-bound job, through
`motion-control plan`: Adam's solutions are the plan (the hard check accepts them), the sampled
setpoints keep the margin, and the fallback count agrees with the reason reported."""
import contextlib
import io
import json

import numpy as np

from motion_planner.plan import main_plan


def zigzag_job(n_moves=60, seed=2) -> str:
    """Moves of 3 - 12 mm turning 20 - 150 degrees left and right, feeds out of reach (1 m/s)."""
    rng = np.random.default_rng(seed)
    lines = ["G21", "G90", "G0 X100 Y100 Z5", "G1 F60000"]
    x, y, heading = 100.0, 100.0, 0.0
    for i in range(n_moves):
        heading += (-1) ** i * np.radians(rng.uniform(20.0, 150.0))
        step = rng.uniform(3.0, 12.0)
        x, y = np.clip(x + step * np.cos(heading), 40, 180), np.clip(y + step * np.sin(heading), 40, 180)
        lines.append(f"G1 X{x:.3f} Y{y:.3f}")
    return "\n".join(lines) + "\n"


def test_adam_is_accepted_on_most_solves_and_the_samples_keep_the_margin(tmp_path):
    path = tmp_path / "zigzag.gcode"
    path.write_text(zigzag_job())
    stream = io.StringIO()
    with contextlib.redirect_stdout(stream):
        assert main_plan([str(path), "--machine", "corexy_printer", "--planner", "optimizer", "--json"]) == 0
    report = json.loads(stream.getvalue())
    assert report["solves"] >= 2
    assert report["fallbacks"] <= report["solves"] // 2
    assert (report["fallbacks"] > 0) == bool(report["last_fallback"])
    assert report["max_current_ratio"] <= report["current_margin"] * 1.02
