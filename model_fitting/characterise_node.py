"""The ROS side of `motion-control characterise`: drive one routine through the driver bridges
and record it.

The session records by itself (raw MotorState subscriptions written straight into a BagWriter,
as bag_recorder does) so that the recording starts before the first command and holds exactly
the motors of the routine, the machine configuration and the routine record. Routines go out
through what the bridges offer: /motors/<name>/command_current (CommandCurrent) for the motor
test's current steps, /motors/<name>/measure_rl (MeasureMotor) for the R/L measurement, and
SetpointChunks on /planner/setpoints for a chirp (stamped as the planner stamps them: sample i
of chunk k due at start_time + i * sample_interval_s, published LEAD_S ahead).
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from motion_control_msgs.msg import MotorState, SetpointChunk
from motion_control_msgs.srv import CommandCurrent, MeasureMotor
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message

from machine_models.config import MachineConfig
from motion_control.ros import qos
from model_fitting.characterisation import RLRequest
from model_fitting.chirp_program import ChirpTest
from model_fitting.motor_program import MotorTest
from model_fitting.recording_io import (MOTOR_STATE_TYPE, SETPOINT_TYPE, SETPOINTS_TOPIC, setpoint_chunk_messages,
                                        state_topic, write_routine)
from recording.writer import BagWriter

READY_TIMEOUT_S = 120.0    # bridges connect and configure; sim_machine compiles first
SERVICE_TIMEOUT_S = 10.0
MEASURE_TIMEOUT_S = 60.0   # the driver measures both phases before it answers
STEP_OVERLAP_S = 0.1       # each current step is asked to last this much longer than planned,
                           # so that a late next command never leaves a gap at 0 A
LEAD_S = 0.5               # setpoint chunks go out this long before they are due
SETTLE_S = 0.5             # recording goes on this long after the routine, for the tail
SPIN_S = 0.01
FLUSH_S = 1.0              # the recording is put on disk this often


class RunError(RuntimeError):
    """The routine could not be run (a bridge missing, a command refused, a time-out)."""


class Session:
    """A node, its recording, and the waits a routine needs. Use as a context manager."""

    def __init__(self, machine: MachineConfig, machine_yaml: str, bag_path: str, motors, storage: str = "mcap"):
        self.machine = machine
        self.motors = list(motors)
        self.writer = BagWriter(bag_path, storage)
        self.machine_yaml = machine_yaml
        self.latest: dict[str, bytes] = {}
        self.ready: set[str] = set()
        self.flushed = time.monotonic()

    def __enter__(self) -> Session:
        rclpy.init()
        self.node = rclpy.create_node("characterise")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.writer.open()
        self.writer.store_machine(self.machine_yaml, self.machine.name, self.machine.source, self.now_ns())
        for motor in self.motors:
            self.writer.add_topic(state_topic(motor), MOTOR_STATE_TYPE)
            self.node.create_subscription(MotorState, state_topic(motor), self._recorder(motor), qos.TELEMETRY,
                                          raw=True)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        return self

    def __exit__(self, *exc_info) -> None:
        self.writer.close()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _recorder(self, motor: str):
        topic = state_topic(motor)

        def record(data: bytes, info=None) -> None:
            self.writer.write(topic, data, self.now_ns())
            self.latest[motor] = data
        return record

    def _on_diagnostics(self, array: DiagnosticArray) -> None:
        for status in array.status:
            values = {item.key: item.value for item in status.values}
            if values.get("motor") in self.motors and status.message == "ready":
                self.ready.add(values["motor"])

    def spin_until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            now = time.monotonic()
            if now > deadline:
                raise RunError(f"gave up waiting for {what} after {timeout_s:g} s")
            if now - self.flushed >= FLUSH_S:
                self.writer.flush()      # a killed run leaves a bag that bag-recover can rescue
                self.flushed = now
            self.executor.spin_once(timeout_sec=SPIN_S)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() >= end, seconds + 1.0, "time to pass")

    def wait_ready(self) -> None:
        """Every motor's bridge reports ready and its telemetry is arriving."""
        self.spin_until(lambda: self.ready >= set(self.motors) and set(self.latest) >= set(self.motors),
                        READY_TIMEOUT_S, f"the bridges of {', '.join(self.motors)} (ready, telemetry)")

    def record(self, record: dict) -> None:
        write_routine(self.writer, record, self.now_ns())

    def call(self, service_type, name: str, request, timeout_s: float):
        client = self.node.create_client(service_type, name)
        self.spin_until(client.service_is_ready, SERVICE_TIMEOUT_S, f"service {name}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout_s, f"the answer of {name}")
        return future.result()

    def observed_positions(self, motors) -> np.ndarray:
        """The latest observed position (rad) of each motor, from its telemetry."""
        positions = []
        for motor in motors:
            if motor not in self.latest:
                raise RunError(f"no telemetry of motor {motor}: its position is unknown")
            positions.append(float(deserialize_message(self.latest[motor], MotorState).obsv_position[-1]))
        return np.array(positions)


def run_recorded(machine: MachineConfig, machine_yaml: str, bag_path: str, motors, storage: str, record: dict,
                 routine: Callable[[Session, dict], None]) -> None:
    """Record the motors while routine(session, record) runs, once their bridges are ready:
    the routine record goes in first (an interrupted run still says what it was), and again,
    with what the routine added to it, once the tail of the telemetry is in."""
    with Session(machine, machine_yaml, bag_path, motors, storage) as session:
        session.wait_ready()
        session.record(record)
        routine(session, record)
        session.spin_for(SETTLE_S)
        session.record(record)


def run_current_steps(session: Session, test: MotorTest) -> list[dict]:
    """Each step at its planned time; returns what each command was answered."""
    name = f"/motors/{test.motor}/command_current"
    answers = []
    start = time.monotonic()
    due = 0.0
    for index, step in enumerate(test.steps):
        session.spin_until(lambda: time.monotonic() - start >= due, due + SERVICE_TIMEOUT_S, "the next step")
        last = index == len(test.steps) - 1
        request = CommandCurrent.Request(iq_a=step.iq_a, duration_s=step.duration_s + (0.0 if last else STEP_OVERLAP_S))
        response = session.call(CommandCurrent, name, request, SERVICE_TIMEOUT_S)
        answers.append({"iq_a": step.iq_a, "accepted": bool(response.accepted), "message": response.message})
        if not response.accepted:
            raise RunError(f"{name} refused {step.iq_a:g} A: {response.message}")
        due += step.duration_s
    session.spin_until(lambda: time.monotonic() - start >= due, due + SERVICE_TIMEOUT_S, "the last step")
    return answers


def run_measurement(session: Session, request: RLRequest) -> dict:
    name = f"/motors/{request.motor}/measure_rl"
    response = session.call(MeasureMotor, name, MeasureMotor.Request(target_current_a=request.target_current_a,
                                                                     max_voltage_v=request.max_voltage_v),
                            MEASURE_TIMEOUT_S)
    return {"ok": bool(response.ok), "resistance_ohm": response.resistance_ohm,
            "inductance_h": response.inductance_h, "message": response.message}


def stream_chirp(session: Session, chirp: ChirpTest, job_id: str) -> None:
    """Publish the chunks as they come within LEAD_S of due, then wait until the last is past.
    The chunks are built and serialised once (recording_io), published as CDR bytes and
    recorded as the same bytes."""
    publisher = session.node.create_publisher(SetpointChunk, SETPOINTS_TOPIC, qos.SETPOINTS)
    session.writer.add_topic(SETPOINTS_TOPIC, SETPOINT_TYPE)
    session.spin_until(lambda: publisher.get_subscription_count() >= len(session.motors), SERVICE_TIMEOUT_S,
                       "the bridges to subscribe to /planner/setpoints")
    start_ns = session.now_ns() + round(LEAD_S * 1e9)
    store = session.writer.typestore
    chunks = setpoint_chunk_messages(store, job_id, start_ns, chirp.sample_interval_s, session.machine.actuator_names,
                                     chirp.actuator_positions, chirp.actuator_velocities, chirp.actuator_accelerations)
    wait_s = chirp.times_s[-1] + LEAD_S + SERVICE_TIMEOUT_S
    for due_ns, message in chunks:
        session.spin_until(lambda: session.now_ns() + LEAD_S * 1e9 >= due_ns, wait_s, "the next chunk's time")
        data = store.serialize_cdr(message, SETPOINT_TYPE)
        publisher.publish(bytes(data))
        session.writer.write(SETPOINTS_TOPIC, data, session.now_ns())
    end_ns = start_ns + round(float(chirp.times_s[-1]) * 1e9)
    session.spin_until(lambda: session.now_ns() >= end_ns, LEAD_S + SERVICE_TIMEOUT_S, "the chirp to end")
