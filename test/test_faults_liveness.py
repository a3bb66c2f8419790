"""The stop-related pieces the campaign relies on, without a graph: which job states make a
bridge refuse setpoints, and the planner's and ingest's liveness parameters."""
from __future__ import annotations

import pytest
from motion_control_msgs.msg import JobStatus

from motion_planner import job_states
from motion_planner.planner_node import COMMON_SPECS, bridge_stream
from motor_driver_bridge.driver_bridge_node import job_is_stopped


@pytest.mark.parametrize("state", [JobStatus.IDLE, JobStatus.LOADED, JobStatus.RUNNING, JobStatus.DONE,
                                   JobStatus.PAUSED, JobStatus.STOPPING])
def test_a_job_that_goes_on_or_halts_on_its_path_is_not_stopped(state):
    """PAUSED and STOPPING are numbered after FAILED; their halts are the job's own setpoints."""
    assert not job_is_stopped(state)


@pytest.mark.parametrize("state", [JobStatus.FAILED, JobStatus.CANCELLED])
def test_a_failed_or_cancelled_job_is_stopped(state):
    assert job_is_stopped(state)


def test_the_message_and_the_state_machine_number_states_alike():
    assert (JobStatus.FAILED, JobStatus.PAUSED, JobStatus.STOPPING, JobStatus.CANCELLED) == (
        job_states.FAILED, job_states.PAUSED, job_states.STOPPING, job_states.CANCELLED)


def test_a_bridge_is_watched_under_the_name_of_its_node():
    assert bridge_stream("y") == "driver_bridge_y"


@pytest.mark.parametrize("name", ["bridge_deadline_s", "ingest_deadline_s"])
def test_liveness_deadlines_refuse_non_positive_values(name):
    spec = next(s for s in COMMON_SPECS if s.name == name)
    assert spec.validate(spec.default) is None
    assert spec.validate(0.0) and spec.validate(-1.0)
