"""The job state machine of gcode_ingest (motion_planner.job_states)."""
import pytest
from motion_control_msgs.msg import JobStatus

from motion_planner import job_states as js


def test_states_match_the_message():
    for value, name in js.NAMES.items():
        assert getattr(JobStatus, name.upper()) == value


def test_a_job_runs_pauses_resumes_and_finishes():
    state = js.next_state(js.LOADED, "start")
    state = js.next_state(state, "pause")
    assert state == js.PAUSED
    state = js.next_state(state, "resume")
    assert js.next_state(state, "finished") == js.DONE


def test_cancel_and_fault_stop_on_the_path_first():
    assert js.next_state(js.RUNNING, "cancel") == js.STOPPING
    assert js.next_state(js.PAUSED, "cancel") == js.STOPPING
    assert js.next_state(js.LOADED, "cancel") == js.CANCELLED
    assert js.next_state(js.RUNNING, "fault") == js.STOPPING
    assert js.next_state(js.STOPPING, "fault") == js.STOPPING   # a second fault while stopping
    assert js.stopped_state("cancel") == js.CANCELLED
    assert js.stopped_state("fault") == js.FAILED


@pytest.mark.parametrize("state, event", [(js.DONE, "pause"), (js.PAUSED, "pause"),
                                          (js.RUNNING, "resume"), (js.FAILED, "cancel"),
                                          (js.IDLE, "start"), (js.CANCELLED, "fault")])
def test_requests_that_do_not_apply_are_refused_with_the_reason(state, event):
    with pytest.raises(js.TransitionError, match=f"cannot {event} a job that is {js.NAMES[state]}"):
        js.next_state(state, event)
