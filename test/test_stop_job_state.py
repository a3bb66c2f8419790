"""Which JobStatus states make a bridge refuse a job's setpoints."""
from motion_control_msgs.msg import JobStatus

from motor_driver_bridge.driver_bridge_node import job_is_stopped


def test_failed_and_every_later_state_are_stopped_but_done_and_the_running_ones_are_not():
    assert job_is_stopped(JobStatus.FAILED)
    assert job_is_stopped(JobStatus.FAILED + 1)      # CANCELLED, being added after FAILED
    for state in (JobStatus.IDLE, JobStatus.LOADED, JobStatus.RUNNING, JobStatus.DONE):
        assert not job_is_stopped(state)
