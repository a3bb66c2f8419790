"""The run's report on messages built here (the fields rosbags gives): setpoints of a FAILED job
after its failure are never used, and a chunk recorded in two bags counts once."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from motion_control.run_summary import before, series_from_chunks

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


def test_a_replacing_chunk_drops_the_samples_it_replaces():
    """A stop on the path replaces what was sent from its start: the series is what ran."""
    sent = [chunk(i) for i in range(4)]                       # 200 samples at value 0
    stop = chunk(4, samples=30, value=1.0, start_ns=START_NS + 120_000_000, replace=True)
    series = series_from_chunks(sent + [stop])
    assert len(series.time_s) == 120 + 30
    assert np.all(series.positions[:120] == 0.0) and np.all(series.positions[120:] == 1.0)
    assert np.all(np.diff(series.time_s) > 0)
