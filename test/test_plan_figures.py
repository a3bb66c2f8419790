"""`motion-control plan --json` figures and `--compare` plots (motion_planner.plan_figures,
plan_plots): the fields exist and agree with each other and with a direct judgement of the
written setpoints. ROS-free; no timing thresholds (wall times are only checked to be figures)."""
import json
import math
import os

import numpy as np
import pytest

from machine_models.config import load_machine
from machine_models.inverse_model import plant_from_machine
from motion_planner import plan_figures
from motion_planner.plan import main_plan
from motion_planner.setpoint_judge import judge_setpoints

MACHINE = "corexy_printer"
# A short acceleration-bound job: an L with a sharp corner, a shallow one, and a small arc.
JOB = """G21
G90
G0 X100 Y100 Z5
G1 F30000
G1 X130 Y100
G1 X130 Y120
G1 X150 Y124
G2 X150 Y124 I3 J0
"""
FIELDS = ("job_time_s", "bound_time_s", "max_current_ratio", "current_margin", "planner_wall_s",
          "compile_s", "realtime_factor")


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """Both planners on JOB, once for the module (the optimizer compiles once per process)."""
    root = tmp_path_factory.mktemp("compare")
    job = root / "job.gcode"
    job.write_text(JOB)
    out = root / "out"
    printed = _run_capturing([str(job), "--machine", MACHINE, "--compare", "--out", str(out), "--json"])
    return json.loads(printed), out


def _run_capturing(argv):
    import contextlib
    import io
    stream = io.StringIO()
    with contextlib.redirect_stdout(stream):
        assert main_plan(argv) == 0
    return stream.getvalue()


@pytest.mark.parametrize("planner", ["trapezoid", "optimizer"])
def test_json_fields_exist_and_are_consistent(compared, planner):
    report = compared[0]["planners"][planner]
    for field in FIELDS:
        assert field in report and math.isfinite(report[field]), field
    assert report["job_time_s"] >= 0.99 * report["bound_time_s"] > 0
    assert report["current_margin"] == load_machine(MACHINE).limits.model_margin
    assert report["realtime_factor"] == pytest.approx(report["job_time_s"] / report["planner_wall_s"])
    assert report["job_over_bound"] == pytest.approx(report["job_time_s"] / report["bound_time_s"])


def test_both_planners_are_measured_against_one_bound(compared):
    reports = compared[0]["planners"]
    assert reports["trapezoid"]["bound_time_s"] == pytest.approx(reports["optimizer"]["bound_time_s"], rel=1e-6)
    assert compared[0]["optimizer_over_trapezoid"] == pytest.approx(
        reports["optimizer"]["job_time_s"] / reports["trapezoid"]["job_time_s"])


@pytest.mark.parametrize("planner", ["trapezoid", "optimizer"])
def test_current_ratio_is_the_judgement_of_the_written_setpoints(compared, planner):
    report, out = compared[0]["planners"][planner], compared[1]
    with np.load(out / planner / "setpoints.npz") as archive:
        positions, interval = archive["positions"], float(archive["interval_s"])
    direct = judge_setpoints(plant_from_machine(load_machine(MACHINE)), positions, interval)
    assert report["max_current_ratio"] == pytest.approx(direct.peak_current_use, rel=1e-5)
    assert report["max_current_ratio_at_s"] == pytest.approx(direct.worst_sample * interval)


def test_comparison_plots_are_written(compared):
    plots = compared[0]["plots"]
    assert [os.path.basename(p) for p in plots] == ["speed.png", "force_velocity.png", "currents.png"]
    for path in plots:
        with open(path, "rb") as stream:
            assert stream.read(8) == b"\x89PNG\r\n\x1a\n"
        assert os.path.getsize(path) > 10_000


def test_compare_without_out_is_refused(tmp_path, capsys):
    job = tmp_path / "job.gcode"
    job.write_text(JOB)
    assert main_plan([str(job), "--compare"]) == 2
    assert "--out" in capsys.readouterr().err


def test_windowed_judgement_equals_one_judgement(monkeypatch):
    """Judging in overlapping windows (long jobs) finds the same peak as judging all at once."""
    machine = load_machine(MACHINE)
    plant = plant_from_machine(machine)
    interval = 0.001
    t = np.arange(3000) * interval
    rng = np.random.default_rng(0)
    positions = np.stack([np.sin(2 * np.pi * f * t) * a for f, a in
                          zip(rng.uniform(1, 6, machine.n_actuators), rng.uniform(5, 20, machine.n_actuators))], axis=1)
    direct = judge_setpoints(plant, positions, interval)
    monkeypatch.setattr(plan_figures, "JUDGE_WINDOW", 512)
    monkeypatch.setattr(plan_figures, "SMALLEST_WINDOW", 512)
    windowed = plan_figures.judge_positions(plant, positions, interval, machine.actuator_names)
    assert windowed.max_current_ratio == pytest.approx(direct.peak_current_use, rel=1e-6)
    assert windowed.worst_time_s == pytest.approx(direct.worst_sample * interval)
    assert windowed.max_didt_ratio == pytest.approx(direct.peak_didt_use, rel=1e-6)


def test_optimizer_reports_its_solves_and_fallbacks(compared):
    reports = compared[0]["planners"]
    optimizer = reports["optimizer"]
    assert optimizer["solves"] >= 1
    assert 0 <= optimizer["fallbacks"] <= optimizer["solves"]
    assert (optimizer["fallbacks"] > 0) == bool(optimizer["last_fallback"])
    assert "solves" not in reports["trapezoid"]
