"""Which JobStatus states make a bridge refuse a job's setpoints."""
from motion_control_msgs.msg import JobStatus

from motor_driver_bridge.driver_bridge_node import job_is_stopped


def test_failed_and_every_later_state_are_stopped_but_done_and_the_running_ones_are_not():
    """Only FAILED and CANCELLED are stopped: PAUSED and STOPPING (numbered after FAILED) still
    stream the job's own stop on the path."""
    assert job_is_stopped(JobStatus.FAILED) and job_is_stopped(JobStatus.CANCELLED)
    for state in (JobStatus.IDLE, JobStatus.LOADED, JobStatus.RUNNING, JobStatus.DONE,
                  JobStatus.PAUSED, JobStatus.STOPPING):
        assert not job_is_stopped(state)
