"""A planner node that was itself stopped (SIGSTOP) or starved releases nothing until it has
read a /job/status stamped after the stall: the ingest may have failed the job meanwhile, and
its setpoints must not go out (issue 9: stale work is dropped at the planner). In-process node,
no DDS traffic needed: the callbacks are called directly."""
from __future__ import annotations

import time
from types import SimpleNamespace

import pytest
import rclpy
from motion_control_msgs.msg import JobStatus
from rclpy.duration import Duration

from motion_planner.planner_node import OWN_STALL_S
from motion_planner.trapezoid_planner_node import TrapezoidPlannerNode


@pytest.fixture
def node(monkeypatch):
    rclpy.init()
    planner = TrapezoidPlannerNode()
    planner.close()                                      # no planning thread: only the release cycle runs
    planner.job_id, planner.schedule = "job", SimpleNamespace(feed_override=1.0)   # a job streaming
    released = []
    monkeypatch.setattr(planner, "_release_due_chunks", released.append)
    monkeypatch.setattr(planner, "_publish_status", lambda: None)
    planner.released = released
    yield planner
    planner.destroy_node()
    rclpy.try_shutdown()


def status(node, seconds_from_now: float) -> JobStatus:
    message = JobStatus(job_id="job", state=JobStatus.RUNNING, feed_override=1.0)
    message.header.stamp = (node.get_clock().now() + Duration(seconds=seconds_from_now)).to_msg()
    return message


def test_after_its_own_stall_the_planner_waits_for_a_fresh_job_status(node):
    node._release_cycle()
    assert len(node.released) == 1                       # streaming normally
    node.last_cycle = time.monotonic() - 2 * OWN_STALL_S   # as after SIGSTOP ... SIGCONT
    node._release_cycle()
    node._release_cycle()
    assert len(node.released) == 1                       # nothing released
    node._on_job_status(status(node, -1.0))              # queued from before the stall: not enough
    node._release_cycle()
    assert len(node.released) == 1
    node._on_job_status(status(node, 0.0))               # the ingest's word since the stall
    node._release_cycle()
    assert len(node.released) == 2


def test_an_ordinary_late_cycle_holds_nothing(node):
    node.last_cycle = time.monotonic() - OWN_STALL_S / 5
    node._release_cycle()
    assert len(node.released) == 1
