"""A planner node that was itself stopped (SIGSTOP) or starved releases none of its plan until
it has read a /job/status stamped after the stall: the ingest may have failed the job meanwhile,
and its setpoints must not go out (issue 9: stale work is dropped at the planner). The stream
stays alive meanwhile, as in an underrun: a stop on the path within what was sent, then rest
samples, so a pause or a job that survives the stall is not lost to a setpoint gap.
In-process node, no DDS traffic needed: the callbacks are called directly."""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest
import rclpy
from motion_control_msgs.msg import JobStatus
from rclpy.duration import Duration

from motion_planner.planner_node import HELD_LEAD_S, OWN_STALL_S
from motion_planner.setpoint_schedule import SampleChunk
from motion_planner.stopping import PAUSED, RUNNING, StreamControl
from motion_planner.trapezoid_planner_node import TrapezoidPlannerNode

INTERVAL = 0.001
SPEED = 0.1   # m/s along x


@pytest.fixture
def node(monkeypatch):
    rclpy.init()
    planner = TrapezoidPlannerNode()
    planner.close()                                      # no planning thread: only the release cycle runs
    planner.job_id, planner.schedule = "job", SimpleNamespace(feed_override=1.0)   # a job streaming
    monkeypatch.setattr(planner, "_publish_status", lambda: None)
    yield planner
    planner.destroy_node()
    rclpy.try_shutdown()


def status(node, seconds_from_now: float) -> JobStatus:
    message = JobStatus(job_id="job", state=JobStatus.RUNNING, feed_override=1.0)
    message.header.stamp = (node.get_clock().now() + Duration(seconds=seconds_from_now)).to_msg()
    return message


@pytest.fixture
def cycles(node, monkeypatch):
    """Whether each release cycle was held."""
    seen = []
    monkeypatch.setattr(node, "_release_due_chunks", lambda schedule, held=False: seen.append(held))
    return seen


def test_after_its_own_stall_the_planner_waits_for_a_fresh_job_status(node, cycles):
    node._release_cycle()
    assert cycles == [False]                             # streaming normally
    node.last_cycle = time.monotonic() - 2 * OWN_STALL_S   # as after SIGSTOP ... SIGCONT
    node._release_cycle()
    node._release_cycle()
    assert cycles[1:] == [True, True]                    # none of the plan released
    node._on_job_status(status(node, -1.0))              # queued from before the stall: not enough
    node._release_cycle()
    assert cycles[-1] is True
    node._on_job_status(status(node, 0.0))               # the ingest's word since the stall
    node._release_cycle()
    assert cycles[-1] is False


def test_an_ordinary_late_cycle_holds_nothing(node, cycles):
    node.last_cycle = time.monotonic() - OWN_STALL_S / 5
    node._release_cycle()
    assert cycles == [False]


class LinePlan:
    """A schedule's stand-in: 50-sample chunks of a constant-speed line in x, y (actuators = axes)."""
    chunk_samples = 50
    ready = True
    feed_override = 1.0

    def __init__(self):
        self.next_s, self.taken = 0.0, 0

    def next_chunk(self, job_time_s: float, lead_s: float) -> SampleChunk | None:
        if self.next_s - job_time_s > lead_s:
            return None
        t = self.next_s + np.arange(self.chunk_samples) * INTERVAL
        positions = np.stack([SPEED * t, np.zeros_like(t)], 1)
        velocities = np.stack([np.full_like(t, SPEED), np.zeros_like(t)], 1)
        chunk = SampleChunk(self.next_s, INTERVAL, positions, velocities, np.zeros_like(positions),
                            positions.copy(), np.ones(len(t), np.uint32), False)
        self.next_s, self.taken = chunk.end_time_s, self.taken + 1
        return chunk

    def rest_sample(self) -> SampleChunk | None:
        return None   # the line never comes to rest


@pytest.fixture
def streaming(node, monkeypatch):
    """The node streaming LinePlan on a job clock the test sets (node.now_s: job time)."""
    node.values = dict(node.values, lead_s=1.0, start_latency_s=0.05, halt_latency_s=0.03, stop_time_s=0.15)
    node.schedule, node.job_start, node.now_s = LinePlan(), object(), 0.0
    node.control = StreamControl(INTERVAL, 0.15, 0.03, 0.05)
    sent = []
    monkeypatch.setattr(node, "_job_time", lambda start: node.now_s)
    monkeypatch.setattr(node, "_message", lambda out, start: out)
    monkeypatch.setattr(node.setpoint_publisher, "publish", sent.append)
    node.sent = sent
    return node


def executed(outs) -> tuple[np.ndarray, np.ndarray]:
    """Execution times and x of what the drivers run: a replacing chunk replaces from its start."""
    samples = {}
    for out in outs:
        k0 = round(out.start_s / INTERVAL)
        if out.replace:
            samples = {k: v for k, v in samples.items() if k < k0}
        samples.update({k0 + i: out.chunk.positions[i, 0] for i in range(len(out.chunk))})
    keys = sorted(samples)
    assert keys == list(range(keys[0], keys[-1] + 1)), "the drivers' stream has a gap"
    return np.array(keys) * INTERVAL, np.array([samples[k] for k in keys])


def run_cycles(node, until_s: float, stalled_at_s: float | None = None) -> None:
    """Release cycles every 10 ms of job time; the node stalls (no cycle) from stalled_at_s on."""
    while node.now_s < until_s - 1e-9:
        node.now_s += 0.01
        if stalled_at_s is not None and node.now_s >= stalled_at_s:
            node.last_cycle = time.monotonic() - (until_s - stalled_at_s)
            node.now_s = until_s
        node._release_cycle()


def test_a_pause_that_outlasts_the_stall_keeps_its_rest_samples_coming(streaming):
    node = streaming
    run_cycles(node, 0.5)
    node.sent += node.control.halt(node.now_s, end_job=False)     # a pause (M600, an operator)
    run_cycles(node, 1.0)
    taken = node.schedule.taken
    run_cycles(node, 1.65, stalled_at_s=1.01)                     # stalled 0.65 s, as CI once did
    assert node.held_since_ns is not None
    run_cycles(node, 2.5)                                          # no fresh job status yet
    assert node.control.mode == PAUSED and node.schedule.taken == taken   # none of the plan went out
    times, x = executed(node.sent)
    assert times[-1] >= 2.5 + HELD_LEAD_S - 0.05                   # rest samples ahead, the stream alive
    resting = times >= 0.5 + 0.03 + 0.15 + INTERVAL
    assert np.ptp(x[resting]) == 0.0                               # at rest, where the pause stopped


def test_a_moving_job_held_after_a_stall_stops_on_its_path_and_goes_on_once_the_ingest_says_so(streaming):
    node = streaming
    run_cycles(node, 0.5)
    sent_until = node.control.sent_until_s
    run_cycles(node, 1.15, stalled_at_s=0.51)   # stalled 0.65 s: the drivers still have samples
    assert node.held_since_ns is not None
    run_cycles(node, 2.0)
    assert node.control.mode == PAUSED and node.control.starved
    times, x = executed(node.sent)
    assert times[-1] >= 2.0 + HELD_LEAD_S - 0.05 and x[-1] <= SPEED * sent_until   # stopped within what was sent
    assert np.all(np.abs(np.diff(x)) <= SPEED * INTERVAL * 1.001)         # on the path, no step
    taken = node.schedule.taken
    node._on_job_status(status(node, 0.0))      # the job still runs
    run_cycles(node, 3.0)
    assert node.control.mode == RUNNING and node.schedule.taken > taken
    times, x = executed(node.sent)
    assert np.all(np.abs(np.diff(x)) <= SPEED * INTERVAL * 1.001)
    assert np.diff(x)[-1] == pytest.approx(SPEED * INTERVAL)             # moving at the plan's speed again


def test_a_stall_longer_than_what_was_sent_publishes_nothing_until_the_ingest_has_spoken(streaming):
    """The drivers' stream ran dry during the stall (SIGSTOP for 2 s against a 1 s lead): they
    have stopped it, and the ingest has most likely failed the job; anything sent now would be
    stale (issue 9: stale work is dropped at the planner)."""
    node = streaming
    run_cycles(node, 0.5)
    sent = len(node.sent)
    run_cycles(node, 2.5, stalled_at_s=0.51)
    run_cycles(node, 3.0)
    assert node.held_since_ns is not None and len(node.sent) == sent
