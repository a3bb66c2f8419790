"""The seed's second machine end to end: `motion-control run --machine cartesian_mill` runs the
mill's built-in job (pockets, arcs, helical entries) with each planner on the simulated mill:
three bridges x, y, z. A full-graph test (slow: seven processes and the simulator)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from machine_models.config import load_machine
from motion_control import paths
from motion_planner import ingest
from recording.reader import BagReader
from ros_helpers import fresh_domain_id, ros_env


@pytest.mark.parametrize("planner", ["trapezoid", "optimizer"])
def test_the_mill_runs_its_demo_job_end_to_end(tmp_path, planner):
    out = tmp_path / "run"
    completed = subprocess.run([sys.executable, "-m", "motion_control.cli", "run", "--machine", "cartesian_mill",
                                "--planner", planner, "--out", str(out)],
                               env=ros_env(fresh_domain_id()), capture_output=True, text=True, timeout=400)
    assert completed.returncode == 0, completed.stdout + completed.stderr
    assert "Traceback" not in completed.stderr
    machine = load_machine("cartesian_mill")
    summary = json.loads((out / "summary.json").read_text())
    check = ingest.validate_job(paths.builtin_job(machine), machine)
    assert summary["machine"] == "cartesian_mill" and summary["done"] and summary["planner"] == planner
    assert summary["path_length_m"] == pytest.approx(check.path_length_m, rel=1e-9)
    assert summary["setpoint_sequence_gaps"] == 0
    assert set(summary["tracking_error_max_m"]) == {"x", "y", "z"}
    assert max(summary["tracking_error_max_m"].values()) < 0.5e-3
    assert summary["faults"] == []
    assert 0 < summary["startup_ready_s"] < summary["startup_loaded_s"] < summary["startup_s"]
    with BagReader(out / "bag") as reader:
        topics = reader.topics()
        for motor in ("x", "y", "z"):
            assert topics[f"/motors/{motor}/state"].count > 0
        assert reader.machine()[0] == "cartesian_mill"
