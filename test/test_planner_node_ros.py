"""The planner node base in its own process (the trapezoid_planner executable): ready after its
warm-up, a job streamed through /job/trajectory, a weaker model on /model/params adopted mid-job
(PlannerStatus.model_version changes and the later setpoints are slower), a bad model refused,
an emergency stop ends the stream."""
from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from motion_control_msgs.msg import ModelParams, PlannerStatus, SetpointChunk, TargetTrajectory
from std_msgs.msg import Bool

from machine_models.config import load_machine
from machine_models.inverse_model import Plant
from motion_control.ros import qos
from motion_control.ros.model_messages import model_message
from motion_planner.ingest.moves import MoveBatch
from motion_planner.trajectory_messages import to_message
from motion_planner.trapezoid.limits import with_model
from ros_helpers import RosNode, diagnostic_values, fresh_domain_id, start_node, stop_process

PLANNER = "motion_planner.trapezoid_planner_node"
MOVES_PER_CHUNK = 2
CHUNKS = 14
MOVE_TIME_S = 0.47      # about one 100 mm move at the nominal model's 0.217 m/s on x
AHEAD_S = 2.5           # the test's flow control: send the path this far ahead of execution
SWITCH_AT_S = 2.0       # job time at which the weaker model is published


@pytest.fixture(scope="module")
def machine():
    return load_machine("corexy_printer")


@pytest.fixture(scope="module")
def weak_plant(machine):
    """The nominal model with motors 40% weaker (kt). Its limits are derived here first: that
    fills the disk cache of machine_models.model_limits, so the node's own derivation takes
    milliseconds instead of the one-off JAX compile (tens of seconds on this shared machine)."""
    motors = machine.motors._replace(kt_nm_per_a=machine.motors.kt_nm_per_a * 0.6)
    plant = Plant(motors, machine.axes, machine.kinematic_params)
    with_model(machine, plant)
    return plant


def back_and_forth(index: int) -> MoveBatch:
    """Chunk `index`: 100 mm moves along x, to and fro, at a feed beyond any limit."""
    ends = np.array([0.05, 0.15])
    x = np.array([ends[(index * MOVES_PER_CHUNK + k) % 2] for k in range(MOVES_PER_CHUNK + 1)])
    vertices = np.zeros((MOVES_PER_CHUNK + 1, 4))
    vertices[:, 0], vertices[:, 1], vertices[:, 2] = x, 0.1, 0.01
    line = index * MOVES_PER_CHUNK + np.arange(1, MOVES_PER_CHUNK + 1)
    return MoveBatch.from_arrays(vertices[:-1], vertices[1:], np.full(MOVES_PER_CHUNK, 1.0), line=line)


def said(diagnostics, message: str) -> list[dict]:
    """The values of every trapezoid_planner diagnostics status with that message."""
    return [values for array in diagnostics
            if (values := diagnostic_values(array, "trapezoid_planner")) is not None
            and next(s.message for s in array.status if s.name == "trapezoid_planner") == message]


def test_the_trapezoid_planner_adopts_a_weaker_model_mid_job(tmp_path, machine, weak_plant):
    domain = fresh_domain_id()
    process = start_node(PLANNER, {"machine": "corexy_printer", "lead_s": 0.5}, domain, tmp_path / "planner.log")
    statuses, chunks, diagnostics = [], [], []
    try:
        with RosNode(domain) as ros:
            node = ros.node
            node.create_subscription(PlannerStatus, "/planner/status", statuses.append, qos.STATUS)
            node.create_subscription(SetpointChunk, "/planner/setpoints", chunks.append, qos.SETPOINTS)
            node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
            trajectory = node.create_publisher(TargetTrajectory, "/job/trajectory", qos.TRAJECTORY)
            models = node.create_publisher(ModelParams, "/model/params", qos.LATCHED)

            ros.spin_until(lambda: said(diagnostics, "ready"), "the planner saying ready", timeout_s=120.0)
            assert float(said(diagnostics, "ready")[0]["warm_up_s"]) >= 0
            ros.wait_for_subscriber(trajectory)

            def send(index):
                trajectory.publish(to_message(back_and_forth(index), "model-swap", index, index == CHUNKS - 1,
                                              machine.axis_names))

            sent, switched = 0, False
            while not (statuses and statuses[-1].job_finished):
                executed = statuses[-1].executed_time_s if statuses else 0.0
                if sent < CHUNKS and sent * MOVES_PER_CHUNK * MOVE_TIME_S < executed + AHEAD_S:
                    send(sent)
                    sent += 1
                if not switched and executed >= SWITCH_AT_S:
                    models.publish(model_message(weak_plant, machine, 2, origin="fitted: test"))
                    switched, switch_status = True, len(statuses)
                ros.spin_until(lambda n=len(statuses): len(statuses) > n, "planner status", timeout_s=60.0)
            assert switched
            versions = [s.model_version for s in statuses]
            assert versions[0] == 1 and versions[-1] == 2 and 2 not in versions[:switch_status]
            assert all(s.planner == "trapezoid" and s.error == "" and s.cost == 0.0 for s in statuses)
            assert all(s.fallbacks == 0 and s.last_fallback == "" for s in statuses)   # no solver to distrust
            assert statuses[-1].underruns == 0

            bad = model_message(weak_plant, machine, 3, origin="fitted: another machine")
            bad.machine_name = "cartesian_mill"
            models.publish(bad)
            def refused():
                return any("machine_name" in values["model_refused"] for values in said(diagnostics, "ready"))
            ros.spin_until(refused, "the bad model refused")
            ros.spin_until(lambda n=len(statuses): len(statuses) > n + 1, "planner status")
            assert statuses[-1].model_version == 2
    finally:
        assert stop_process(process) == 0, (tmp_path / "planner.log").read_text()

    assert [c.sequence for c in chunks] == list(range(len(chunks))) and chunks[-1].end_of_job
    interval = chunks[0].sample_interval_s
    velocity = np.concatenate([np.reshape(c.velocities, (-1, machine.n_actuators))[:, 0] for c in chunks])
    times = interval * np.arange(len(velocity))
    early = np.max(np.abs(velocity[times < SWITCH_AT_S]))
    late = np.max(np.abs(velocity[times > times[-1] - 4.0]))
    nominal_speed = machine.limits.max_velocity_m_s[0]
    weak_speed = with_model(machine, weak_plant).limits.max_velocity_m_s[0]
    assert weak_speed < 0.95 * nominal_speed
    assert late / early == pytest.approx(weak_speed / nominal_speed, rel=0.01)
    log = (tmp_path / "planner.log").read_text()
    assert "model version 2 accepted" in log and "model version 3 (fitted: another machine) refused" in log


def test_a_planner_error_fails_the_job_loudly_and_the_next_job_runs(tmp_path, machine):
    """The planning cycle runs in a worker thread: an exception there reaches PlannerStatus.error
    at once (never a hang), and the node goes on with the next job."""
    domain = fresh_domain_id()
    process = start_node(PLANNER, {"machine": "corexy_printer"}, domain, tmp_path / "planner.log")
    statuses, chunks = [], []
    try:
        with RosNode(domain) as ros:
            node = ros.node
            node.create_subscription(PlannerStatus, "/planner/status", statuses.append, qos.STATUS)
            node.create_subscription(SetpointChunk, "/planner/setpoints", chunks.append, qos.SETPOINTS)
            trajectory = node.create_publisher(TargetTrajectory, "/job/trajectory", qos.TRAJECTORY)
            ros.wait_for_subscriber(trajectory)
            stalled = back_and_forth(0)
            stalled.feed[1] = 0.0
            trajectory.publish(to_message(stalled, "stalled", 0, True, machine.axis_names))
            ros.spin_until(lambda: statuses and statuses[-1].job_id == "stalled" and statuses[-1].error,
                           "the job failed", timeout_s=120.0)
            assert "line 2: a move needs a feed > 0" in statuses[-1].error
            assert not [c for c in chunks if c.job_id == "stalled" and c.end_of_job]
            trajectory.publish(to_message(back_and_forth(0), "next", 0, True, machine.axis_names))
            ros.spin_until(lambda: statuses[-1].job_id == "next" and statuses[-1].job_finished,
                           "the next job done")
            assert statuses[-1].error == ""
            assert [c.job_id for c in chunks if c.end_of_job] == ["next"]
    finally:
        assert stop_process(process) == 0, (tmp_path / "planner.log").read_text()


def test_an_emergency_stop_ends_the_stream_at_once(tmp_path, machine):
    """/emergency_stop (latched) stops the planner's stream of the job itself, without waiting
    for the ingest's FAILED: nothing more goes out for it."""
    domain = fresh_domain_id()
    process = start_node(PLANNER, {"machine": "corexy_printer", "lead_s": 0.5}, domain, tmp_path / "planner.log")
    statuses, chunks = [], []
    try:
        with RosNode(domain) as ros:
            node = ros.node
            node.create_subscription(PlannerStatus, "/planner/status", statuses.append, qos.STATUS)
            node.create_subscription(SetpointChunk, "/planner/setpoints",
                                     lambda c: chunks.append((time.monotonic(), c)), qos.SETPOINTS)
            trajectory = node.create_publisher(TargetTrajectory, "/job/trajectory", qos.TRAJECTORY)
            estop = node.create_publisher(Bool, "/emergency_stop", qos.LATCHED)
            ros.wait_for_subscriber(trajectory)
            for index in range(CHUNKS):
                trajectory.publish(to_message(back_and_forth(index), "stopped", index, index == CHUNKS - 1,
                                              machine.axis_names))
            ros.spin_until(lambda: len(chunks) >= 20, "the stream under way", timeout_s=120.0)
            estop.publish(Bool(data=True))
            pressed = time.monotonic()
            ros.spin_until(lambda: time.monotonic() > pressed + 1.5, "a while after the emergency stop")
    finally:
        assert stop_process(process) == 0, (tmp_path / "planner.log").read_text()
    after = [c for t, c in chunks if t > pressed + 0.2]     # 0.2 s: what was already on its way
    assert after == [], f"{len(after)} chunks after the emergency stop"
    assert not any(c.end_of_job for _, c in chunks)          # the job was cut, not run to its end
    assert "emergency stop: no more setpoints" in (tmp_path / "planner.log").read_text()
