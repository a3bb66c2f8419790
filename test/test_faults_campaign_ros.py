"""The fault campaign (issue 9 section 4) as tests: `motion-control run` on the simulated
printer and the simulated mill, one fault about 3 s into the built-in job, each judged
from its recording (motion_control.fault_evidence) and the processes left: detection within
50 ms of the watcher's miss, at rest within 250 ms of detection, at most 0.5 mm off the planned
path while stopping, Z never 0.1 mm from its command, no orphan, the bag reads back, no stale
setpoint. Full-graph runs, about 40 s each on a 2-core machine: the slowest tests of the suite.
A figure the recording cannot show (the axes of a killed bridge's motor; anything after `run`
itself is killed, when the recorder dies with it) is not asserted; benchmarks/bench_faults.py
prints the same table for every fault."""
from __future__ import annotations

import os

import pytest

from motion_control.fault_campaign import FAULTS, run_fault, shortfalls
from motion_planner import job_states
from ros_helpers import fresh_domain_id


def check(result) -> None:
    assert result.evidence is not None, result.note
    problems = shortfalls(result)
    assert not problems, f"{result.fault}: {'; '.join(problems)} ({result.row()})"


# The campaign is 2 x 14 full runs of the graph (about 15 min per machine on 2 cores) whose
# timing targets depend on the machine's load: it runs with MOTION_CONTROL_SLOW_TESTS=1 and in
# benchmarks/bench_faults.py.
SLOW = pytest.mark.skipif(not os.environ.get("MOTION_CONTROL_SLOW_TESTS"),
                          reason="the fault campaign: set MOTION_CONTROL_SLOW_TESTS=1")


@SLOW
@pytest.mark.parametrize("machine", ["corexy_printer", "cartesian_mill"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_fault(tmp_path, fault, machine):
    result = run_fault(fault, str(tmp_path / "run"), fresh_domain_id(), machine)
    check(result)
    # The job's state is the ingest's: with the ingest dead it stays as it was (the planner halts).
    if not FAULTS[fault].job_goes_on and not FAULTS[fault].graph_dies and fault != "ingest killed":
        assert result.evidence.final_state in (job_states.FAILED, job_states.CANCELLED)
