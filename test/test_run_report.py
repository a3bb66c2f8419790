"""The run's report on messages built here (the fields rosbags gives): setpoints of a FAILED job
after its failure are never used, a chunk recorded in two bags counts once, and the planner's
last word on the job (model, margin, fallbacks) is reported."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from motion_control.run_summary import before, format_summary, path_length, planner_summary, series_from_chunks

START_NS = 1_797_000_000_000_000_000


def chunk(sequence: int, samples: int = 50, interval: float = 0.001, value: float = 0.0,
          start_ns: int | None = None, replace: bool = False):
    start = START_NS + int(sequence * samples * interval * 1e9) if start_ns is None else start_ns
    return SimpleNamespace(job_id="job", sequence=sequence, actuator_names=["x", "y"], sample_interval_s=interval,
                           start_time=SimpleNamespace(sec=start // 1_000_000_000, nanosec=start % 1_000_000_000),
                           positions=[value] * 2 * samples, velocities=[0.0] * 2 * samples,
                           accelerations=[0.0] * 2 * samples, end_of_job=False, replace_from_start=replace)


def test_setpoints_due_after_the_failure_are_left_out():
    series = series_from_chunks([chunk(i) for i in range(10)])
    failed_at = START_NS + 123_500_000                  # between the samples at 0.123 and 0.124 s
    kept = before(series, failed_at)
    assert len(kept.time_s) == 124
    assert kept.time_s[-1] == pytest.approx(0.123)   # 0 .. 0.123 s: 124 samples
    assert kept.start_ns == series.start_ns and kept.positions.shape == (124, 2)


def test_stale_chunks_far_off_the_path_do_not_reach_the_figures():
    good = [chunk(i) for i in range(4)]
    stale = [chunk(i, value=38.5) for i in range(4, 70)]    # a stalled planner's late chunks
    kept = before(series_from_chunks(good + stale), START_NS + 4 * 50_000_000)
    assert np.max(np.abs(kept.positions)) == 0.0


def test_a_failure_before_the_first_setpoint_is_said():
    with pytest.raises(ValueError, match="before the job failed"):
        before(series_from_chunks([chunk(0)]), START_NS - 1)


def test_a_chunk_recorded_in_two_bags_counts_once():
    series = series_from_chunks([chunk(0), chunk(1), chunk(1), chunk(2)])
    assert series.chunks == 3 and series.sequence_gaps == 0 and len(series.time_s) == 150


def trajectory(sequence: int, job_id: str = "job"):
    """A TargetTrajectory chunk of one 3-4-5 mm segment (x y z e)."""
    return SimpleNamespace(job_id=job_id, sequence=sequence, axis_names=["x", "y", "z", "e"], feed_limit=[0.1],
                           points=[0.0, 0.0, 0.0, 0.0, 0.003, 0.004, 0.0, 0.0])


def test_a_trajectory_chunk_sent_again_counts_once_in_the_path_length():
    messages = [trajectory(0), trajectory(1), trajectory(0), trajectory(1), trajectory(0, job_id="next")]
    assert path_length(messages) == pytest.approx(3 * 0.005)


def test_a_replacing_chunk_drops_the_samples_it_replaces():
    """A stop on the path replaces what was sent from its start: the series is what ran."""
    sent = [chunk(i) for i in range(4)]                       # 200 samples at value 0
    stop = chunk(4, samples=30, value=1.0, start_ns=START_NS + 120_000_000, replace=True)
    series = series_from_chunks(sent + [stop])
    assert len(series.time_s) == 120 + 30
    assert np.all(series.positions[:120] == 0.0) and np.all(series.positions[120:] == 1.0)
    assert np.all(np.diff(series.time_s) > 0)


def planner_status(job_id, version, margin, fallbacks, why=""):
    return SimpleNamespace(job_id=job_id, model_version=version, current_margin=margin,
                           fallbacks=fallbacks, last_fallback=why)


def test_the_planners_last_status_of_the_job_is_reported():
    statuses = [planner_status("job", 1, 0.8, 0), planner_status("job", 2, 0.95, 3, "current use 1.05: reference"),
                planner_status("other", 7, 0.5, 9)]
    figures = planner_summary(statuses, "job")
    assert figures == {"model_version": 2, "current_margin": 0.95, "planner_fallbacks": 3,
                       "planner_last_fallback": "current use 1.05: reference"}
    assert planner_summary(statuses, "missing") == {}


def test_the_summary_prints_the_planners_line():
    summary = {"job_time_s": 1.0, "path_length_m": 0.1, "peak_speed_m_s": 0.1, "peak_axis_velocity_m_s": {},
               "peak_axis_accel_m_s2": {}, "peak_actuator_velocity_rad_s": {}, "peak_actuator_accel_rad_s2": {},
               "setpoint_samples": 1000, "setpoint_chunks": 20, "planner": "optimizer",
               **planner_summary([planner_status("job", 2, 0.95, 3, "current use 1.05: reference")], "job")}
    line = next(line for line in format_summary(summary).splitlines() if line.startswith("planner"))
    assert line == ("planner         optimizer, model version 2, current margin 0.950, 3 windows on the fallback "
                    "(last: current use 1.05: reference)")
    del summary["planner_fallbacks"]
    assert not any(line.startswith("planner") for line in format_summary(summary).splitlines())


def test_the_trapezoid_yardstick_is_planned_as_the_trapezoid_node_plans(capsys):
    """The summary's 'the trapezoid plans X s' is the trapezoid as its node runs at the run's
    interval (its extruder cap at junctions included), the figure `plan --planner trapezoid`
    gives for the same job."""
    import json

    from machine_models.config import load_machine
    from motion_control.paths import builtin_job
    from motion_control.run_report import trapezoid_job_time
    from motion_planner.plan import main_plan

    machine = load_machine("corexy_printer")
    assert main_plan([builtin_job(), "--planner", "trapezoid", "--sample-interval", "0.001", "--json"]) == 0
    planned = json.loads(capsys.readouterr().out)["job_time_s"]
    assert trapezoid_job_time(builtin_job(), machine, "error", 0.001) == pytest.approx(planned, abs=1e-3)
