"""`motion-control plan`: the JSON summary, the setpoint archive and plot, and refusals."""
import json
import math

import numpy as np
import pytest

from machine_models.config import load_machine
from motion_control.paths import builtin_job
from motion_planner import ingest
from motion_planner.plan import main_plan, speed_polyline
from motion_planner.trapezoid import PlannerSettings, plan_moves


def run_json(capsys, argv):
    assert main_plan(argv + ["--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_summary_of_the_demo_part(capsys):
    report = run_json(capsys, [builtin_job()])
    machine = load_machine("corexy_printer")
    settings = PlannerSettings(setpoint_interval_s=0.001)   # as `plan` loads it, at its default interval
    blocks = plan_moves(machine, ingest.iter_moves(builtin_job(), machine), settings)
    assert report["machine"] == "corexy_printer" and report["planner"] == "trapezoid"
    assert report["moves"] == len(blocks)
    assert report["job_time_s"] == pytest.approx(blocks.duration.sum(), rel=1e-12)
    xyz = np.linalg.norm(blocks.unit[:, :3], axis=1)
    assert report["path_length_m"] == pytest.approx(np.sum(blocks.length * xyz), rel=1e-12)
    assert 0 < report["peak_speed_m_s"] <= machine.limits.rapid_velocity_m_s
    assert report["planner_wall_s"] > 0


def test_out_writes_every_sample_and_a_plot(capsys, tmp_path):
    report = run_json(capsys, [builtin_job(), "--out", str(tmp_path), "--sample-interval", "0.002"])
    archive = np.load(tmp_path / "setpoints.npz")
    samples = math.ceil(report["job_time_s"] / 0.002 - 1e-9) + 1
    assert report["samples"] == samples
    assert archive["positions"].shape == archive["velocities"].shape == (samples, 4)
    assert archive["line"].shape == (samples,) and archive["line"].max() > 0
    assert float(archive["interval_s"]) == 0.002
    assert list(archive["actuator_names"]) == ["a", "b", "z", "e"]
    assert not archive["velocities"][-1].any()
    assert (tmp_path / "speed.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_speed_polyline_passes_through_every_profile_corner():
    machine = load_machine("corexy_printer")
    blocks = plan_moves(machine, ingest.iter_moves(builtin_job(), machine))
    times, speeds = speed_polyline(blocks)
    assert np.all(np.diff(times) >= 0) and times[-1] == pytest.approx(blocks.duration.sum())
    assert speeds.max() == pytest.approx(np.max(blocks.v_peak * np.linalg.norm(blocks.unit[:, :3], axis=1)))


def test_refused_job_and_bad_machine(tmp_path, capsys):
    job = tmp_path / "outside.gcode"
    job.write_text("G21\nG90\nG1 X-50 F600\n")
    assert main_plan([str(job)]) == 1
    assert "outside the work volume" in capsys.readouterr().err
    assert main_plan([str(job), "--machine", "no_such_machine"]) == 2
    assert "no_such_machine" in capsys.readouterr().err


def test_three_axis_mill_job(tmp_path, capsys):
    """A machine without an e axis: xyz columns only, G0 at the rapid rate, arcs, a dwell."""
    job = tmp_path / "pocket.nc"
    job.write_text("G21 G90\nG0 X10 Y10 Z5\nG1 Z-1 F300\nG1 X40 F600\nG2 X40 Y30 I0 J10\nG4 P0.5\n"
                   "G1 X10 Y10\nG0 Z5\nM2\n")
    report = run_json(capsys, [str(job), "--machine", "cartesian_mill", "--out", str(tmp_path)])
    assert report["machine"] == "cartesian_mill"
    assert report["peak_speed_m_s"] == pytest.approx(0.04)   # rapids and axis limits of the mill
    archive = np.load(tmp_path / "setpoints.npz")
    assert archive["positions"].shape[1] == 3
    assert report["job_time_s"] > 0.5
