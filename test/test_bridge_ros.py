"""The driver bridges and the simulated machine as ROS nodes, and what their faults do to a job.

Real node processes over Fast DDS in a domain of the test's own. Waits are bounded only to turn
a hang into a failure; nothing here measures speed.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from motion_control_msgs.msg import JobStatus, MotorState, SetpointChunk, TargetTrajectory
from motion_control_msgs.srv import CommandCurrent, MeasureMotor
from rclpy.duration import Duration
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from machine_models.config import load_machine
from motion_control.ros import qos
from motion_planner import ingest
from motion_planner.job_stream import chunks
from motion_planner.trajectory_messages import to_message
from ros_helpers import GRAPH_WATCHDOG, RosNode, fresh_domain_id, run_module, start_node, stop_process

SIM = "motor_driver_bridge.sim_machine_node"
BRIDGE = "motor_driver_bridge.driver_bridge_node"
INGEST = "motion_planner.gcode_ingest_node"
PLANNER = "motion_planner.trapezoid_planner_node"
MACHINE = load_machine("corexy_printer")
INTERVAL_S = 0.001
CHUNK = 50


def move_chunks(ros, job_id: str, seconds: float = 1.0, distance: float = 3.0, lead_s: float = 0.8,
                origin=(0.0, 0.0)):
    """SetpointChunks of a smooth move of a (b opposite, z and e still) from origin (a, b rad),
    the first due in lead_s."""
    t = np.arange(round(seconds / INTERVAL_S) + 1) * INTERVAL_S
    w = np.pi / seconds
    a = np.stack([0.5 * distance * (1 - np.cos(w * t)), 0.5 * distance * w * np.sin(w * t),
                  0.5 * distance * w * w * np.cos(w * t)])
    columns = np.zeros((3, len(t), 4))
    columns[:, :, 0], columns[:, :, 1] = a, -a
    columns[0, :, :2] += origin
    start = ros.node.get_clock().now() + Duration(seconds=lead_s)
    messages = []
    for k, first in enumerate(range(0, len(t), CHUNK)):
        part = columns[:, first:first + CHUNK]
        message = SetpointChunk(job_id=job_id, sequence=k, sample_interval_s=INTERVAL_S,
                                actuator_names=list(MACHINE.actuator_names),
                                end_of_job=first + CHUNK >= len(t))
        message.start_time = (start + Duration(seconds=first * INTERVAL_S)).to_msg()
        message.positions, message.velocities, message.accelerations = (p.ravel().tolist() for p in part)
        messages.append(message)
    return messages, columns


@pytest.fixture(scope="module")
def machine_graph(tmp_path_factory):
    """sim_machine, a bridge for a in sim mode and one for b in serial mode on the sim's pty."""
    logs = tmp_path_factory.mktemp("bridges")
    domain = fresh_domain_id()
    port_dir = str(logs / "sim")
    processes = [start_node(SIM, {"port_dir": port_dir, "start_when_enabled": "a,b"}, domain, logs / "sim.log"),
                 start_node(BRIDGE, {"motor": "a", "mode": "sim", "sim_port_dir": port_dir, **GRAPH_WATCHDOG}, domain,
                            logs / "a.log"),
                 start_node(BRIDGE, {"motor": "b", "mode": "serial", "port": f"{port_dir}/ttyMC_b", **GRAPH_WATCHDOG},
                            domain, logs / "b.log")]
    yield domain
    codes = [stop_process(process) for process in reversed(processes)]
    assert codes == [0, 0, 0]


def wait_ready(ros, motors) -> None:
    ready = set()

    def on_diagnostics(array: DiagnosticArray) -> None:
        for status in array.status:
            values = {item.key: item.value for item in status.values}
            if values.get("motor") in motors and status.message == "ready":
                ready.add(values["motor"])

    ros.node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
    ros.spin_until(lambda: ready == set(motors), f"bridges {motors} ready", timeout_s=120)


def test_motor_state_and_joint_states_arrive_at_the_telemetry_rate_with_names_and_units(machine_graph):
    with RosNode(machine_graph) as ros:
        states = {"a": [], "b": []}
        joints = []
        # best effort, as the bridges offer it, but with a recorder's depth: a stall of this
        # process may still lose batches, which the sequence numbers must then account for
        deep = qos.subscription_qos([qos.TELEMETRY])
        for motor in states:
            ros.node.create_subscription(MotorState, f"/motors/{motor}/state", states[motor].append, deep)
        ros.node.create_subscription(JointState, "/joint_states", joints.append, 100)
        publisher = ros.node.create_publisher(SetpointChunk, "/planner/setpoints", qos.SETPOINTS)
        wait_ready(ros, {"a", "b"})
        ros.spin_until(lambda: publisher.get_subscription_count() >= 2, "both bridges subscribed")
        messages, columns = move_chunks(ros, "ros-move")
        for message in messages:
            publisher.publish(message)
        end = messages[-1].start_time
        end_s = end.sec + end.nanosec * 1e-9 + 0.3
        ros.spin_until(lambda: ros.node.get_clock().now().nanoseconds * 1e-9 > end_s, "the end of the move")
        kt = float(MACHINE.motors.kt_nm_per_a[0])
        for k, motor in enumerate(("a", "b")):
            received = states[motor]
            assert {m.actuator_name for m in received} == {motor}
            sequences = np.array([m.sequence for m in received])
            assert np.all(np.diff(sequences) >= 1)
            assert len(sequences) >= 0.9 * (sequences[-1] - sequences[0] + 1)
            for batch in received:                                     # 1 kHz samples, none skipped
                assert np.all(np.diff(np.asarray(batch.timestamp_us, np.int64)) == 1000)
            for before, after in zip(received, received[1:]):          # a lost sample is a lost batch
                step_us = int(after.timestamp_us[0]) - int(before.timestamp_us[-1])
                assert (step_us == 1000) == (after.sequence == before.sequence + 1)
            position = np.concatenate([np.asarray(m.obsv_position) for m in received])
            assert position[-1] == pytest.approx(columns[0, -1, k], abs=0.01)   # rad, where it was sent
            assert np.max(np.abs(position)) == pytest.approx(abs(columns[0, -1, k]), abs=0.05)
            current = np.concatenate([np.asarray(m.cur_q) for m in received])
            own = [j for j in joints if j.name == [motor]]
            assert len(own) >= max(10, len(received))           # at least as often as the batches
            # each the latest sample then (rad, N*m = kt * iq); the first and last few may fall
            # outside the MotorState batches received
            matches = [(j, np.flatnonzero(position == j.position[0])) for j in own]
            matched = [(j, match[0]) for j, match in matches if len(match) == 1]
            assert len(matched) >= 10 and matched[-1][0] in own[-6:]
            for joint, index in matched:
                assert joint.effort[0] == pytest.approx(kt * current[index])
        assert {tuple(j.name) for j in joints} == {("a",), ("b",)}


def test_both_bridges_halt_when_a_peer_driver_halted_by_itself(machine_graph):
    """A bridge's own fault report (kind fault) for the job stops the other bridges' drivers
    at once, none of them faulted by it."""
    with RosNode(machine_graph) as ros:
        states = {"a": [], "b": []}
        for motor in states:
            ros.node.create_subscription(MotorState, f"/motors/{motor}/state", states[motor].append, qos.TELEMETRY)
        reports = []
        ros.node.create_subscription(DiagnosticStatus, "/motors/faults", reports.append, qos.STATUS)
        setpoints = ros.node.create_publisher(SetpointChunk, "/planner/setpoints", qos.SETPOINTS)
        faults = ros.node.create_publisher(DiagnosticStatus, "/motors/faults", qos.STATUS)
        wait_ready(ros, {"a", "b"})
        ros.spin_until(lambda: setpoints.get_subscription_count() >= 2 and faults.get_subscription_count() >= 2
                       and all(states.values()), "both bridges subscribed and streaming telemetry")
        origin = [states[motor][-1].obsv_position[-1] for motor in ("a", "b")]   # where earlier tests left them
        messages, columns = move_chunks(ros, "peer-job", seconds=2.0, origin=origin)
        for message in messages:
            setpoints.publish(message)
        start = messages[0].start_time
        halt_s = start.sec + start.nanosec * 1e-9 + 0.8     # mid-move, at speed
        ros.spin_until(lambda: ros.node.get_clock().now().nanoseconds * 1e-9 > halt_s, "mid-move")
        peer = DiagnosticStatus(level=DiagnosticStatus.ERROR, name="e", message="planner silent: halted")
        peer.values = [KeyValue(key="job_id", value="peer-job"), KeyValue(key="kind", value="fault"),
                       KeyValue(key="node", value="driver_bridge_e")]
        faults.publish(peer)
        later = time.monotonic() + 2.0
        ros.spin_until(lambda: time.monotonic() > later, "past the move's end")
        for k, motor in enumerate(("a", "b")):
            position = np.concatenate([np.asarray(m.obsv_position) for m in states[motor]])
            assert np.ptp(position[-500:]) < 0.002                             # at rest (the last 0.5 s)
            travelled = abs(position[-1] - origin[k])
            assert 0.1 < travelled < 0.75 * abs(columns[0, -1, k] - origin[k])  # moved, and halted short of the end
        assert [r.name for r in reports if r.level == DiagnosticStatus.ERROR] == ["e"]   # neither faulted


def test_the_bridges_report_link_quality_and_the_stream_clock(machine_graph):
    with RosNode(machine_graph) as ros:
        seen = {}

        def on_diagnostics(array: DiagnosticArray) -> None:
            for status in array.status:
                values = {item.key: item.value for item in status.values}
                if values.get("motor") in ("a", "b"):
                    seen[values["motor"]] = values

        ros.node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
        ros.spin_until(lambda: len(seen) == 2, "diagnostics of both bridges")
        for motor, values in seen.items():
            for key in ("crc_errors", "drops", "retransmissions", "latency_mean_ms", "buffer_fill", "connections"):
                assert key in values
            assert values["state"] == "ready" and int(values["connections"]) >= 1
            assert values["mode"] == ("sim" if motor == "a" else "serial")


def call(ros, kind, name: str, request):
    client = ros.node.create_client(kind, name)
    ros.spin_until(client.service_is_ready, f"the {name} service")
    for _ in range(20):                  # let the response topic match too (see run_session.py)
        ros.executor.spin_once(timeout_sec=0.05)
    future = client.call_async(request)
    ros.spin_until(future.done, f"the answer of {name}")
    return future.result()


def test_the_characterisation_services_measure_the_winding_and_drive_current(machine_graph):
    with RosNode(machine_graph) as ros:
        measured = call(ros, MeasureMotor, "/motors/a/measure_rl",
                        MeasureMotor.Request(target_current_a=1.0, max_voltage_v=6.0))
        assert measured.ok, measured.message
        assert measured.resistance_ohm == pytest.approx(float(MACHINE.true_motors.resistance_ohm[0]), rel=0.02)
        assert measured.inductance_h == pytest.approx(float(MACHINE.true_motors.inductance_h[0]), rel=0.05)
        answer = call(ros, CommandCurrent, "/motors/b/command_current", CommandCurrent.Request(iq_a=0.3, duration_s=0.2))
        assert answer.accepted, answer.message
        wait_ready(ros, {"a", "b"})                                       # position control again


def test_a_job_that_would_start_with_a_step_is_a_fault_reported_with_the_job(machine_graph):
    with RosNode(machine_graph) as ros:
        reports = []
        ros.node.create_subscription(DiagnosticStatus, "/motors/faults", reports.append, qos.STATUS)
        publisher = ros.node.create_publisher(SetpointChunk, "/planner/setpoints", qos.SETPOINTS)
        wait_ready(ros, {"a", "b"})
        ros.spin_until(lambda: publisher.get_subscription_count() >= 2, "both bridges subscribed")
        messages, _ = move_chunks(ros, "step-job")
        messages[0].positions = [p + 5.0 for p in messages[0].positions]      # 5 rad from where the motors are
        publisher.publish(messages[0])
        ros.spin_until(lambda: {r.name for r in reports if r.level == DiagnosticStatus.ERROR} == {"a", "b"},
                       "both faults")
        for report in (r for r in reports if r.level == DiagnosticStatus.ERROR):
            values = {item.key: item.value for item in report.values}
            assert values["job_id"] == "step-job" and values["kind"] == "fault"
            assert "starts at" in report.message and "step" in report.message
        later = time.monotonic() + 1.0
        ros.spin_until(lambda: time.monotonic() > later, "a second after the faults")
        assert not any(r.level == DiagnosticStatus.OK for r in reports)        # no re-enable without a reset
        for motor in ("a", "b"):
            answer = call(ros, Trigger, f"/motors/{motor}/reset", Trigger.Request())
            assert answer.success, answer.message
        ros.spin_until(lambda: {r.name for r in reports if r.level == DiagnosticStatus.OK} == {"a", "b"},
                       "both ready again after the reset")


def test_a_bridge_refuses_a_motor_the_machine_does_not_have():
    completed = run_module(BRIDGE, ["--ros-args", "-p", "motor:=q"], fresh_domain_id())
    assert completed.returncode == 2
    assert "motor" in completed.stderr and "'q'" in completed.stderr


def long_job(path, moves=2000):
    lines = ["G21", "G90", "G1 F6000"] + [f"G1 X{10 + (i % 2) * 50} Y{10 + i * 0.01:.3f}" for i in range(moves)]
    path.write_text("\n".join(lines) + "\n")
    return path


def motor_fault(job_id: str) -> DiagnosticStatus:
    status = DiagnosticStatus(level=DiagnosticStatus.ERROR, name="a", message="link lost")
    status.values = [KeyValue(key="job_id", value=job_id), KeyValue(key="kind", value="fault")]
    return status


def test_a_motor_fault_fails_the_running_job_with_the_reason(tmp_path):
    domain = fresh_domain_id()
    process = start_node(INGEST, {"job": str(long_job(tmp_path / "long.gcode"))}, domain, tmp_path / "ingest.log")
    try:
        with RosNode(domain) as ros:
            statuses = []
            ros.node.create_subscription(JobStatus, "/job/status", statuses.append, qos.LATCHED)
            ros.node.create_subscription(TargetTrajectory, "/job/trajectory", lambda m: None, qos.TRAJECTORY)
            faults = ros.node.create_publisher(DiagnosticStatus, "/motors/faults", qos.STATUS)
            ros.spin_until(lambda: statuses and statuses[-1].state == JobStatus.RUNNING, "the job running")
            ros.wait_for_subscriber(faults)
            job_id = statuses[-1].job_id
            faults.publish(motor_fault("another-job"))                   # not this job's: ignored
            faults.publish(motor_fault(job_id))
            ros.spin_until(lambda: statuses[-1].state == JobStatus.FAILED, "the job failed")
            assert statuses[-1].job_id == job_id
            # No planner here to confirm the stop on the path: the ingest fails it after its timeout.
            assert statuses[-1].reason.startswith("motor a: link lost")
            assert statuses[-1].fault == "a"
            assert all(s.state != JobStatus.FAILED for s in statuses[:-1])
    finally:
        assert stop_process(process) == 0


def test_the_planner_stops_streaming_a_job_that_failed(tmp_path):
    domain = fresh_domain_id()
    process = start_node(PLANNER, {}, domain, tmp_path / "planner.log")
    try:
        with RosNode(domain) as ros:
            setpoints = []
            ros.node.create_subscription(SetpointChunk, "/planner/setpoints", setpoints.append, qos.SETPOINTS)
            trajectory = ros.node.create_publisher(TargetTrajectory, "/job/trajectory", qos.TRAJECTORY)
            status = ros.node.create_publisher(JobStatus, "/job/status", qos.LATCHED)
            ros.wait_for_subscriber(trajectory)
            ros.wait_for_subscriber(status)
            moves = ingest.iter_moves(str(long_job(tmp_path / "long.gcode")), MACHINE, ingest.IngestOptions())
            for chunk in chunks(moves, 200):
                trajectory.publish(to_message(chunk.moves, "doomed", chunk.sequence, chunk.end_of_job,
                                              MACHINE.axis_names))
            ros.spin_until(lambda: len(setpoints) >= 3, "the first setpoints")
            status.publish(JobStatus(job_id="doomed", state=JobStatus.FAILED, reason="motor a: link lost"))
            for _ in range(20):                                          # what was in flight arrives
                ros.executor.spin_once(timeout_sec=0.05)
            stopped_at = len(setpoints)
            for _ in range(40):
                ros.executor.spin_once(timeout_sec=0.05)
            assert len(setpoints) == stopped_at
            assert not setpoints[-1].end_of_job
    finally:
        assert stop_process(process) == 0
