"""`motion-control characterise motor` over ROS, the client side: the runner calls
/motors/a/command_current step by step, records /motors/a/state and fits the recording.

The driver bridges do not offer /motors/<name>/command_current yet, so this test answers it
itself: a node in the test process with the service, in front of an in-process simulated
flywheel bench, publishing the bench's telemetry as MotorState batches every 20 ms and its
readiness on /diagnostics, as a bridge does. Once the bridges have the service, the same runner
call goes to them unchanged.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from motion_control_msgs.msg import MotorState
from motion_control_msgs.srv import CommandCurrent

from machine_models.config import load_machine
from model_fitting.flywheel_bench import flywheel_bench
from model_fitting.recording_io import MOTOR_STATE_TYPE, motor_state_message, state_topic
from motion_control.ros import qos
from motor_driver_bridge.protocol import State
from motor_driver_bridge.simulation import MachineSimulator
from recording.typestore import default_typestore
from ros_helpers import RosNode, fresh_domain_id, ros_env

MACHINE = load_machine("corexy_printer")
FLYWHEEL = 2e-5
PERIOD_S = 0.02
RUN_TIMEOUT_S = 300.0   # bounds a hang only


class BenchService:
    """The bench's motor a behind CommandCurrent, its telemetry on /motors/a/state."""

    def __init__(self, ros: RosNode):
        self.sim = MachineSimulator(flywheel_bench(MACHINE, "a", FLYWHEEL))
        self.store = default_typestore()
        self.commands = []
        self.sequence = 0
        node = ros.node
        self.state = node.create_publisher(MotorState, state_topic("a"), qos.TELEMETRY)
        self.diagnostics = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        node.create_service(CommandCurrent, "/motors/a/command_current", self.command)
        node.create_timer(PERIOD_S, self.tick)
        self.clock = node.get_clock()

    def command(self, request, response):
        if self.sim.state_of("a") == State.DISABLED:
            self.sim.enable("a")
        self.sim.command_current("a", request.iq_a, request.duration_s)
        self.commands.append((request.iq_a, request.duration_s))
        response.accepted, response.message = True, "ok"
        return response

    def tick(self) -> None:
        records = self.sim.advance(PERIOD_S).records(0)
        now = self.clock.now().nanoseconds
        message = motor_state_message(self.store, "a", self.sequence, now, records)
        self.state.publish(bytes(self.store.serialize_cdr(message, MOTOR_STATE_TYPE)))
        self.sequence += 1
        status = DiagnosticStatus(name="driver_bridge", message="ready", values=[KeyValue(key="motor", value="a")])
        self.diagnostics.publish(DiagnosticArray(status=[status]))


@pytest.fixture(scope="module")
def motor_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("characterise_services")
    domain = fresh_domain_id()
    with RosNode(domain, "bench_service") as ros:
        bench = BenchService(ros)
        runner = subprocess.Popen(
            [sys.executable, "-m", "model_fitting.characterise", "motor", "--motor", "a", "--flywheel-inertia",
             str(FLYWHEEL), "--levels", "0.2,1.0", "--sim-truth", "--out", str(base / "motor")],
            env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + RUN_TIMEOUT_S
        try:
            ros.spin_until(lambda: runner.poll() is not None, "the runner to finish", RUN_TIMEOUT_S)
        finally:
            if runner.poll() is None:
                runner.kill()
        output = runner.communicate(timeout=max(1.0, deadline - time.monotonic()))[0]
    return base, runner.returncode, output, bench.commands


def test_the_runner_commands_every_step_in_order(motor_run):
    base, code, output, commands = motor_run
    assert code == 0, output
    assert [iq for iq, _ in commands] == [0.2, 0.0, -0.2, 0.0, 1.0, 0.0, -1.0, 0.0]
    results = json.loads((base / "motor" / "results.json").read_text())
    planned = [step["duration_s"] for step in results["parameters"]["steps"]]
    # each command but the last asks for a little more than planned, so no gap opens at 0 A
    assert all(asked > step for (_, asked), step in zip(commands[:-1], planned[:-1]))
    assert commands[-1][1] == planned[-1]


def test_the_recording_made_over_ros_fits_the_true_motor(motor_run):
    base, code, output, _ = motor_run
    assert code == 0, output
    results = json.loads((base / "motor" / "results.json").read_text())
    true_kt = MACHINE.true_motors.kt_nm_per_a[0]
    assert results["fitted"]["kt_nm_per_a"] == pytest.approx(true_kt, rel=0.035)
    assert results["true"]["kt_nm_per_a"] == pytest.approx(true_kt)
    planned_samples = 1000 * sum(step["duration_s"] for step in results["parameters"]["steps"])
    assert results["samples"] >= 0.9 * planned_samples   # best effort: a few batches may drop
