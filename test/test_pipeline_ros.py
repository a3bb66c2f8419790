"""The ROS graph: real node processes over Fast DDS in a domain of the test's own."""
from __future__ import annotations

import json
import os
import sys
import subprocess

import pytest
from motion_control_msgs.msg import JobStatus, PlannerStatus, TargetTrajectory
from motion_control_msgs.srv import LoadJob

from machine_models.config import load_machine
from motion_control import paths
from motion_control.ros import qos
from motion_planner import ingest
from recording.reader import BagReader
from ros_helpers import (RosNode, fresh_domain_id, ros_env, run_module, start_node, stop_process)

INGEST = "motion_planner.gcode_ingest_node"
PLANNER = "motion_planner.trapezoid_planner_node"


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    """`motion-control run` on the built-in defaults, once for the module's assertions."""
    out = tmp_path_factory.mktemp("run")
    completed = subprocess.run([sys.executable, "-m", "motion_control.cli", "run", "--out", str(out)],
                               env=ros_env(fresh_domain_id()), capture_output=True, text=True, timeout=240)
    return out, completed


def test_main_job_finishes_and_prints_the_summary(main_job):
    out, completed = main_job
    assert completed.returncode == 0, completed.stdout + completed.stderr
    for figure in ("job time", "path length", "peak speed", "peak per axis", "peak per motor",
                   "setpoints", "bag", "tracking error", "current peak", "link", "faults          none"):
        assert figure in completed.stdout


def test_main_job_summary_matches_the_job(main_job):
    out, _ = main_job
    summary = json.loads((out / "summary.json").read_text())
    machine = load_machine("corexy_printer")
    check = ingest.validate_job(paths.builtin_job(), machine)
    assert 10.0 <= summary["job_time_s"] <= 30.0
    assert summary["path_length_m"] == pytest.approx(check.path_length_m, rel=1e-9)
    assert summary["setpoint_sequence_gaps"] == 0
    assert summary["setpoint_samples"] == pytest.approx(summary["job_time_s"] / 0.001 + 1, abs=1)
    # The main job runs the optimizing planner: the trapezoid's acceleration box does not bound it
    # (the motor model does), the job's feeds and the rapid rate do; the trapezoid's own plan of
    # the same job is reported beside it.
    assert summary["planner"] == "optimizer"
    # its last PlannerStatus of the job: the nominal model, the fixed margin, and how many of its
    # windows went out as the conservative fallback (with the reason of the last one)
    assert summary["model_version"] == 1 and summary["current_margin"] == pytest.approx(0.8)
    assert summary["planner_fallbacks"] >= 0
    assert (summary["planner_fallbacks"] > 0) == bool(summary["planner_last_fallback"])
    assert summary["peak_speed_m_s"] <= machine.limits.rapid_velocity_m_s * (1 + 1e-6)
    assert 0.5 < summary["job_time_s"] / summary["trapezoid_job_time_s"] < 1.5
    assert summary["bag"] == str(out / "bag")
    assert all(os.path.getsize(p) > 10_000 for p in summary["plots"])


def test_main_job_drove_the_simulated_printer_through_the_bridges(main_job):
    out, _ = main_job
    summary = json.loads((out / "summary.json").read_text())
    machine = load_machine("corexy_printer")
    assert summary["driver"] == "sim"
    assert set(summary["tracking_error_rms_m"]) == set(machine.axis_names)
    for axis in machine.axis_names:
        assert 0 <= summary["tracking_error_rms_m"][axis] <= summary["tracking_error_max_m"][axis] < 1e-3
    assert set(summary["motor_current_peak"]) == set(machine.actuator_names)
    for motor, peak in summary["motor_current_peak"].items():   # the drivers clip at their 2.5 A limit
        assert 0 < peak["required_a"] <= 2.5 + 1e-6 and 0 < peak["available_a"] <= 2.5 + 1e-6
    for motor in machine.actuator_names:
        assert summary["motor_state_samples"][motor] >= 1000 * summary["job_time_s"]   # 1 kHz telemetry
        link = summary["link_stats"][motor]
        assert link["state"] == "ready" and link["faults"] == 0 and link["deadline_misses"] == 0
    assert summary["faults"] == []


def test_main_job_recording_holds_the_job(main_job):
    out, _ = main_job
    with BagReader(out / "bag") as reader:
        topics = reader.topics()
        for topic in ("/job/trajectory", "/planner/setpoints", "/job/status", "/planner/status", "/joint_states",
                      "/motors/a/state", "/motors/b/state", "/motors/z/state", "/motors/e/state"):
            assert topics[topic].count > 0
        states = [m.message.state for m in reader.messages(["/job/status"])]
        assert states[-1] == JobStatus.DONE
        assert reader.machine()[0] == "corexy_printer"
        models = [m.message for m in reader.messages(["/model/params"])]
        assert models and models[0].origin.startswith("nominal: ") and models[0].version == 1
        machine = load_machine("corexy_printer")
        assert [m.kt_nm_per_a for m in models[0].motors] == list(machine.motors.kt_nm_per_a)
        assert [a.name for a in models[0].axes] == list(machine.axis_names)


def test_planner_refuses_a_bad_parameter_with_the_reason():
    completed = run_module(PLANNER, ["--ros-args", "-p", "lead_s:=-1.0"], fresh_domain_id())
    assert completed.returncode == 2
    assert "lead_s" in completed.stderr and "> 0" in completed.stderr


def test_ingest_refuses_an_unknown_machine():
    completed = run_module(INGEST, ["--ros-args", "-p", "machine:=no_such_machine"], fresh_domain_id())
    assert completed.returncode == 2
    assert "no_such_machine" in completed.stderr


def long_job(path, moves=3000):
    lines = ["G21", "G90", "G1 F6000"]
    lines += [f"G1 X{10 + (i % 2) * 50} Y{10 + i * 0.01:.3f}" for i in range(moves)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_ingest_keeps_a_bounded_window_ahead_of_the_planner(tmp_path):
    """With a planner that takes nothing in, the ingest sends window_chunks chunks and stops;
    each acknowledgement releases exactly as many more, up to the end of the job."""
    domain = fresh_domain_id()
    job = long_job(tmp_path / "long.gcode")  # 3000 moves = 15 chunks of 200
    process = start_node(INGEST, {"job": str(job), "window_chunks": 3}, domain, tmp_path / "ingest.log")
    try:
        with RosNode(domain) as ros:
            received: list[TargetTrajectory] = []
            statuses: list[JobStatus] = []
            ros.node.create_subscription(TargetTrajectory, "/job/trajectory", received.append, qos.TRAJECTORY)
            ros.node.create_subscription(JobStatus, "/job/status", statuses.append, qos.LATCHED)
            planner = ros.node.create_publisher(PlannerStatus, "/planner/status", qos.STATUS)
            ros.spin_until(lambda: len(received) >= 3, "the first window (sent once we subscribe)")
            for _ in range(10):        # half of resend_s (1 s): no more, and nothing sent again yet
                ros.executor.spin_once(timeout_sec=0.05)
            assert [m.sequence for m in received] == [0, 1, 2]
            job_id = received[0].job_id
            acked = -1
            newest = lambda: max(m.sequence for m in received)
            while newest() < 14:
                acked = newest() - 1
                planner.publish(PlannerStatus(job_id=job_id, last_trajectory_sequence=acked))
                ros.spin_until(lambda: newest() >= min(acked + 3, 14), "the next chunks")
                assert newest() <= acked + 3
            chunks = {m.sequence: m for m in received}     # a slow acknowledgement may bring a resend
            assert sorted(chunks) == list(range(15)) and chunks[14].end_of_job
            assert sum(len(m.feed_limit) for m in chunks.values()) == 3000
            planner.publish(PlannerStatus(job_id=job_id, last_trajectory_sequence=14, job_finished=True))
            ros.spin_until(lambda: statuses and statuses[-1].state == JobStatus.DONE, "job done")
    finally:
        assert stop_process(process) == 0


def test_the_ingest_sends_again_what_the_planner_did_not_acknowledge(tmp_path):
    """A reader that matched late (or lost a chunk) gets the unacknowledged window again after
    resend_s; what is acknowledged is not sent again."""
    domain = fresh_domain_id()
    job = long_job(tmp_path / "long.gcode")
    process = start_node(INGEST, {"job": str(job), "window_chunks": 3}, domain, tmp_path / "ingest.log")
    try:
        with RosNode(domain) as ros:
            received: list[TargetTrajectory] = []
            ros.node.create_subscription(TargetTrajectory, "/job/trajectory", received.append, qos.TRAJECTORY)
            planner = ros.node.create_publisher(PlannerStatus, "/planner/status", qos.STATUS)
            ros.spin_until(lambda: len(received) >= 6, "the first window, then the same again", timeout_s=10)
            assert [m.sequence for m in received[:6]] == [0, 1, 2, 0, 1, 2]
            assert received[3].header.stamp == received[0].header.stamp      # the same messages
            # the planner goes on reporting (the ingest watches it), still at chunk 1
            status = PlannerStatus(job_id=received[0].job_id, last_trajectory_sequence=1)
            ros.node.create_timer(0.1, lambda: planner.publish(status))
            ros.spin_until(lambda: any(m.sequence == 4 for m in received), "the window after the acknowledgement")
            acknowledged_at = len(received)
            ros.spin_until(lambda: len(received) >= acknowledged_at + 3, "the unacknowledged chunks again",
                           timeout_s=10)
            assert {m.sequence for m in received[acknowledged_at:]} <= {2, 3, 4}   # never 0 or 1 again
    finally:
        assert stop_process(process) == 0


def test_a_planner_that_reports_on_another_job_gets_the_first_chunks_again_at_once(tmp_path):
    """resend_s is a minute here: only the planner's status, still on another job, brings the
    first window again."""
    domain = fresh_domain_id()
    job = long_job(tmp_path / "long.gcode")
    process = start_node(INGEST, {"job": str(job), "window_chunks": 3, "resend_s": 60.0}, domain,
                         tmp_path / "ingest.log")
    try:
        with RosNode(domain) as ros:
            received: list[TargetTrajectory] = []
            ros.node.create_subscription(TargetTrajectory, "/job/trajectory", received.append, qos.TRAJECTORY)
            planner = ros.node.create_publisher(PlannerStatus, "/planner/status", qos.STATUS)
            ros.spin_until(lambda: len(received) >= 3, "the first window")
            ros.node.create_timer(0.1, lambda: planner.publish(PlannerStatus(job_id="an-earlier-job")))
            ros.spin_until(lambda: len(received) >= 6, "the first window again", timeout_s=10)
            assert [m.sequence for m in received[:6]] == [0, 1, 2, 0, 1, 2]
    finally:
        assert stop_process(process) == 0


def test_load_job_service_lists_located_errors_and_runs_nothing(tmp_path):
    domain = fresh_domain_id()
    bad = tmp_path / "bad.gcode"
    bad.write_text("G21\nG1 X10 Y10 F600\nG1 X1.2.3\nG5 X1\n")
    process = start_node(INGEST, {}, domain, tmp_path / "ingest.log")
    try:
        with RosNode(domain) as ros:
            received = []
            ros.node.create_subscription(TargetTrajectory, "/job/trajectory", received.append, qos.TRAJECTORY)
            client = ros.node.create_client(LoadJob, "/gcode_ingest/load_job")
            ros.spin_until(client.service_is_ready, "the load_job service")
            for _ in range(20):  # let the response topic match too (see run_session.py)
                ros.executor.spin_once(timeout_sec=0.05)
            future = client.call_async(LoadJob.Request(path=str(bad), start=True))
            ros.spin_until(future.done, "the load_job answer")
            response = future.result()
            assert not response.accepted
            assert len(response.errors) == 2
            assert response.errors[0].startswith(f"{bad}:3:")
            assert response.errors[1].startswith(f"{bad}:4:")
            for _ in range(10):
                ros.executor.spin_once(timeout_sec=0.05)
            assert received == []
    finally:
        assert stop_process(process) == 0


def test_a_nav_msgs_path_becomes_a_job(tmp_path):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    import numpy as np
    domain = fresh_domain_id()
    process = start_node(INGEST, {"path_feed_m_s": 0.02}, domain, tmp_path / "ingest.log")
    try:
        with RosNode(domain) as ros:
            received, statuses = [], []
            ros.node.create_subscription(TargetTrajectory, "/job/trajectory", received.append, qos.TRAJECTORY)
            ros.node.create_subscription(JobStatus, "/job/status", statuses.append, qos.LATCHED)
            publisher = ros.node.create_publisher(Path, "/job/path", qos.TRAJECTORY)
            ros.wait_for_subscriber(publisher)
            corners = [(0.01, 0.01, 0.0), (0.05, 0.01, 0.0), (0.05, 0.04, 0.0), (0.01, 0.04, 0.001)]
            path = Path()
            for x, y, z in corners:
                pose = PoseStamped()
                pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
                path.poses.append(pose)
            publisher.publish(path)
            ros.spin_until(lambda: received and received[-1].end_of_job, "the path's trajectory")
            points = np.concatenate([np.reshape(m.points, (-1, len(m.axis_names))) for m in received])
            xyz = points[:, :3]
            for corner in corners:
                assert np.min(np.linalg.norm(xyz - corner, axis=1)) < 1e-12
            assert all(f == pytest.approx(0.02) for m in received for f in m.feed_limit if f > 0)
            ros.spin_until(lambda: statuses and statuses[-1].source == "/job/path", "the job status")
            assert statuses[-1].state == JobStatus.RUNNING
            approach = np.hypot(0.01, 0.01)  # from the machine's start position to the first pose
            assert statuses[-1].path_length_m == pytest.approx(approach + 0.04 + 0.03 + np.hypot(0.04, 0.001))
    finally:
        assert stop_process(process) == 0
