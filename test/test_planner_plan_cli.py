"""`motion-control plan --planner NAME`: the registry, the node's schedule path, the new figures,
and the speed taken from sampled setpoints for planners other than the trapezoid."""
import json

import numpy as np
import pytest

from machine_models.config import load_machine
from motion_control.paths import builtin_job
from motion_planner import ingest, planners
from motion_planner.plan import JobRecord, main_plan, run_offline


@pytest.fixture(scope="module")
def machine():
    return load_machine("corexy_printer")


def test_json_has_the_planning_figures(capsys):
    assert main_plan([builtin_job(), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["planner"] == "trapezoid"
    assert report["planner_wall_s"] > 0 and report["compile_s"] >= 0
    assert report["realtime_factor"] == pytest.approx(report["job_time_s"] / report["planner_wall_s"])


def test_an_unknown_planner_is_refused_with_the_known_ones(capsys):
    assert main_plan([builtin_job(), "--planner", "bogus"]) == 2
    assert "unknown planner 'bogus'; known planners: trapezoid, optimizer" in capsys.readouterr().err


def test_speed_from_samples_matches_the_exact_block_speeds(machine):
    """What a planner without blocks gets (speed by differences of sampled positions) agrees with
    the trapezoid's exact profile to within one sample's acceleration."""
    interval = 0.001
    exact, sampled = JobRecord(machine, interval), JobRecord(machine, interval)
    planner, sampler = planners.load_planner("trapezoid", machine, {"sample_interval_s": interval})
    for chunk in run_offline(planner, sampler, ingest.iter_moves(builtin_job(), machine), exact):
        exact.add_chunk(chunk)
        sampled.add_chunk(chunk)   # never shown the blocks: as for any other planner
    assert exact.blocks_seen and not sampled.blocks_seen
    assert sampled.job_time_s == pytest.approx(exact.job_time_s, abs=interval)
    peak_accel = np.max(machine.limits.max_accel_m_s2[:3]) * 2
    assert sampled.peak_speed_m_s == pytest.approx(exact.peak_speed_m_s, abs=peak_accel * interval)
    assert sampled.samples == exact.samples


def test_out_plots_sampled_speed_for_other_planners(machine, tmp_path):
    interval = 0.002
    record = JobRecord(machine, interval)
    planner, sampler = planners.load_planner("trapezoid", machine, {"sample_interval_s": interval})
    for chunk in run_offline(planner, sampler, ingest.iter_moves(builtin_job(), machine), JobRecord(machine, interval)):
        record.add_chunk(chunk)
    path = record.plot(str(tmp_path / "speed.png"), machine.name, "sampled")
    assert (tmp_path / "speed.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.endswith("speed.png")
