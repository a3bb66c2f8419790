"""driver_bridge: one closed-loop stepper driver, on a serial port or the simulated machine's pty.

The same code runs against both: mode serial opens `port`; mode sim opens the pty that
sim_machine lists for this motor in `<sim_port_dir>/ports.yaml` (waiting until it is there).
The driver is configured from the machine's nominal motor model (motor_driver_bridge.driver_config).

Subscribes /planner/setpoints (this motor's column of each SetpointChunk is streamed to the
driver, ROS time mapped to driver time through the link's clock; a chunk with
replace_from_start supersedes what was sent from its start on), /job/status (a job that is
stopped, FAILED or CANCELLED, is halted and its setpoints refused), /motors/faults (another
motor's driver that halted by itself for the job streaming here: this one halts with it),
/emergency_stop
(std_msgs/Bool, latched: true stops the driver at once, ESTOP) and /planner/status (while a job
streams, a planner silent past planner_deadline_s is a fault: the driver halts and holds).
Services (std_srvs/Trigger): /motors/<motor>/reset acknowledges a fault (the bridge never sets
the driver up again by itself), /motors/<motor>/release_hold lets a holding driver go,
/motors/<motor>/estop stops it at once. Publishes /motors/<motor>/state (MotorState, every telemetry sample, best effort),
/joint_states (sensor_msgs/JointState: this motor's joint, latest sample: rad, rad/s, N*m =
kt * cur_q), /motors/faults (diagnostic_msgs/DiagnosticStatus: ERROR = a fault and the job it
hit, OK = ready again) and /diagnostics (link quality, the clock mapping of the last stream).
Services, for characterisation while no job streams: /motors/<motor>/command_current
(CommandCurrent: iq for a time, then 0 A; then the driver is disabled and set up again) and
/motors/<motor>/measure_rl (MeasureMotor: the driver's R/L self-measurement of both phases).
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from motion_control_msgs.msg import JobStatus, MotorState, PlannerStatus, SetpointChunk
from motion_control_msgs.srv import CommandCurrent, MeasureMotor
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from machine_models.config import load_machine, machine_problem
from motion_control.setpoint_messages import chunk_arrays
from motion_control.telemetry_messages import state_columns
from motion_control.ros import qos
from motion_control.ros.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher
from motion_control.ros.parameters import ParamSpec, above, at_least, declare, non_empty, one_of, within
from motion_control.ros.spin import run
from motor_driver_bridge.bridge import FAULTED, READY, BridgeSettings, Chunk, DriverBridge
from motor_driver_bridge.driver_config import DriverTuning, configure_for
from motor_driver_bridge.link import LinkError, LinkSettings
from motor_driver_bridge.liveness import Deadlines
from motor_driver_bridge.protocol import MAX_TELEMETRY, MeasureStatus, Phase
from motor_driver_bridge.sim_ports import DEFAULT_PORT_DIR, sim_port

FAULTS_TOPIC = "/motors/faults"
ESTOP_TOPIC = "/emergency_stop"
PLANNER = "planner"        # the watched stream: /planner/status
COMMAND_WAIT_S = 2.0       # a command's ACK, at worst after retransmissions
MEASURE_WAIT_S = 60.0      # both phases measured
POLL_S = 0.01         # the link's events and telemetry; setpoints go out as they arrive
LINK_POLL_S = 0.01    # the link thread's timer resolution (retransmit timeouts are 30 ms)

SPECS = [
    ParamSpec("motor", "", "actuator name of this driver's motor (machine actuator_names)", non_empty, True),
    ParamSpec("machine", "corexy_printer", "machine name (config/machines) or machine YAML path", read_only=True),
    ParamSpec("mode", "sim", "serial: open `port`; sim: the pty sim_machine publishes for this motor",
              one_of("serial", "sim"), True),
    ParamSpec("port", "", "serial mode: the port (e.g. /dev/ttyACM0, or a pty path)", read_only=True),
    ParamSpec("sim_port_dir", DEFAULT_PORT_DIR, "sim mode: sim_machine's port_dir (ports.yaml)", read_only=True),
    ParamSpec("baud", 921600, "serial baud rate", at_least(1), True),
    ParamSpec("telemetry_rate_hz", 1000.0, "driver telemetry sample rate, Hz", above(0.0), True),
    ParamSpec("telemetry_batch", 10, "telemetry samples per frame", within(1, MAX_TELEMETRY), True),
    ParamSpec("setpoint_interval_s", 0.001, "setpoint sample interval the driver is configured for "
              "(the planner's sample_interval_s), s", above(0.0), True),
    ParamSpec("lead_s", 0.1, "least lead a setpoint chunk needs on arrival: later, a loss could not be "
              "repaired by retransmission before it is due, so it is a fault, s", above(0.0), True),
    ParamSpec("start_tolerance_rad", 0.2, "a job whose first setpoint is farther than this from the motor's "
              "position would start with a step: it is refused (a fault), rad", above(0.0), True),
    ParamSpec("current_bandwidth_hz", 1000.0, "current loop bandwidth (kp = wc L, ki = wc R), Hz", above(0.0), True),
    ParamSpec("position_bandwidth_hz", 40.0, "position loop bandwidth (triple pole), Hz", above(0.0), True),
    ParamSpec("current_decoupling", True, "current loop d-q decoupling and back-EMF feedforward "
              "(CONFIGURE control_flags: needs a protocol 1.1 driver when off)", None, True),
    ParamSpec("watchdog_timeout_s", 0.25, "driver watchdog: no host frame this long is a fault, s",
              within(0.001, 65.0), True),
    ParamSpec("hold_time_s", 0.5, "after a communication fault the driver holds this long, then disables "
              "(a gravity-loaded motor holds until released), s",
              within(0.0, 65.0), True),
    ParamSpec("heartbeat_interval_s", 0.05, "heartbeat period, s (at most a quarter of the watchdog)",
              above(0.0), True),
    ParamSpec("retransmit_timeout_s", 0.03, "least retransmit timeout (it follows the measured round trips), s",
              above(0.0), True),
    ParamSpec("link_timeout_s", 0.5, "no frame from the driver this long: link lost, s", above(0.0), True),
    ParamSpec("reconnect_period_s", 0.5, "retry period after a fault or a lost port, s", above(0.0), True),
    ParamSpec("state_period_s", 0.02, "MotorState publishing period (each message a batch of every sample since "
              "the last), s", above(0.0), True),
    ParamSpec("joint_state_period_s", 0.01, "least period of JointState (the latest sample) on /joint_states, s",
              above(0.0), True),
    ParamSpec("diagnostics_period_s", 1.0, "diagnostics period, s", above(0.0)),
    ParamSpec("planner_deadline_s", 1.0, "while a job streams, /planner/status silent this long is a fault "
              "(the planner publishes it every 0.1 s), s", above(0.0), True),
]


def holds_on_fault(machine, motor: str) -> bool:
    """Gravity would move it and no brake holds it: never disabled but by an operator."""
    return motor in machine.gravity_loaded and motor not in machine.brakes


def job_is_stopped(state: int) -> bool:
    """FAILED or CANCELLED: the job will not go on, so its setpoints are stale. Not PAUSED or
    STOPPING (numbered after FAILED): their halt on the path is the job's own setpoints."""
    return state in (JobStatus.FAILED, JobStatus.CANCELLED)


def _check(values: dict) -> str | None:
    problem = machine_problem(values["machine"])
    if problem:
        return problem
    machine = load_machine(values["machine"])
    if values["motor"] not in machine.actuator_names:
        return f"motor: {values['motor']!r} is not an actuator of {machine.name} ({', '.join(machine.actuator_names)})"
    if values["mode"] == "serial" and not values["port"]:
        return "port: serial mode needs a port"
    if 4 * values["heartbeat_interval_s"] > values["watchdog_timeout_s"]:
        return "heartbeat_interval_s: must be at most a quarter of watchdog_timeout_s"
    if values["lead_s"] <= values["retransmit_timeout_s"]:
        return "lead_s: must exceed retransmit_timeout_s, or no loss could be repaired in time"
    return None


class DriverBridgeNode(Node):
    def __init__(self):
        super().__init__("driver_bridge")
        self.values = values = declare(self, SPECS, extra_check=_check)
        self.machine = load_machine(values["machine"])
        self.motor = values["motor"]
        self.kt = float(self.machine.motors.kt_nm_per_a[self.machine.actuator_names.index(self.motor)])
        self.bridge = DriverBridge(self._settings(), configure_for(self.machine, self.motor, self._tuning()),
                                   self._port)
        self.liveness = Deadlines()
        self.planner_job_id = ""      # the job the planner's last PlannerStatus was about
        self.state_publisher = self.create_publisher(MotorState, f"/motors/{self.motor}/state", qos.TELEMETRY)
        self.joint_publisher = self.create_publisher(JointState, "/joint_states", 10)
        self.fault_publisher = self.create_publisher(DiagnosticStatus, FAULTS_TOPIC, qos.STATUS)
        self.setpoint_subscription = self.create_subscription(SetpointChunk, "/planner/setpoints", self._on_setpoints,
                                                             qos.SETPOINTS)
        self.create_subscription(JobStatus, "/job/status", self._on_job_status, qos.LATCHED)
        self.create_subscription(Bool, ESTOP_TOPIC, self._on_emergency_stop, qos.LATCHED)
        self.create_subscription(PlannerStatus, "/planner/status", self._on_planner_status, qos.STATUS)
        self.create_subscription(DiagnosticStatus, FAULTS_TOPIC, self._on_fault, qos.STATUS)
        self.create_service(Trigger, f"/motors/{self.motor}/reset", self._on_reset)
        self.create_service(Trigger, f"/motors/{self.motor}/release_hold", self._on_release_hold)
        self.create_service(Trigger, f"/motors/{self.motor}/estop", self._on_estop)
        self.estop_latched = False
        self.create_service(CommandCurrent, f"/motors/{self.motor}/command_current", self._on_command_current)
        self.create_service(MeasureMotor, f"/motors/{self.motor}/measure_rl", self._on_measure_rl)
        self.diagnostics = DiagnosticsPublisher(self, hardware_id=self.motor)
        self.samples: list[np.ndarray] = []
        self.sequence = 0
        self.last_state_s = 0.0
        self.last_joint_s = 0.0
        self.last_diagnostics_s = 0.0
        self.reported_state = ""
        self.reported_writers = 0
        self.create_timer(POLL_S, self._poll)

    def _tuning(self) -> DriverTuning:
        values = self.values
        return DriverTuning(
            current_bandwidth_hz=values["current_bandwidth_hz"], position_bandwidth_hz=values["position_bandwidth_hz"],
            setpoint_interval_us=round(values["setpoint_interval_s"] * 1e6),
            telemetry_interval_us=round(1e6 / values["telemetry_rate_hz"]), telemetry_batch=values["telemetry_batch"],
            watchdog_timeout_ms=round(values["watchdog_timeout_s"] * 1e3), hold_time_ms=round(values["hold_time_s"] * 1e3),
            decoupling=values["current_decoupling"])

    def _settings(self) -> BridgeSettings:
        values = self.values
        link = LinkSettings(retransmit_timeout_s=values["retransmit_timeout_s"],
                            heartbeat_interval_s=values["heartbeat_interval_s"], link_timeout_s=values["link_timeout_s"],
                            poll_s=LINK_POLL_S)
        return BridgeSettings(self.motor, baud=values["baud"], min_lead_s=values["lead_s"],
                              start_tolerance_rad=values["start_tolerance_rad"], reconnect_period_s=values["reconnect_period_s"],
                              holds_on_fault=holds_on_fault(self.machine, self.motor), link=link)

    def _port(self) -> str | None:
        if self.values["mode"] == "serial":
            return self.values["port"]
        return sim_port(self.values["sim_port_dir"], self.motor)

    def _clock_offset_s(self) -> float:
        """ROS time minus the host clock the link uses."""
        return self.get_clock().now().nanoseconds * 1e-9 - time.monotonic()

    # ---- setpoints in ----------------------------------------------------------------------

    def _on_setpoints(self, message: SetpointChunk) -> None:
        try:
            chunk = chunk_arrays(message)
            positions, velocities, accelerations = chunk.column(self.motor)
        except (KeyError, ValueError) as error:
            self.bridge.fail_job(message.job_id, str(error.args[0]))
            return
        self.bridge.stream_chunk(Chunk(chunk.job_id, chunk.sequence, chunk.start_s, chunk.interval_s, positions,
                                       velocities, accelerations, chunk.end_of_job, chunk.replace_from_start),
                                 self._clock_offset_s())

    def _on_job_status(self, message: JobStatus) -> None:
        if job_is_stopped(message.state) and message.job_id:
            self.bridge.abort(message.job_id, message.reason or f"job state {message.state}")

    # ---- stops and acknowledgement ------------------------------------------------------

    def _on_fault(self, message: DiagnosticStatus) -> None:
        if message.level == ERROR:
            self.bridge.halt_with_peer(message.name, {item.key: item.value for item in message.values},
                                       f"motor {message.name} halted: {message.message}")

    def _on_emergency_stop(self, message: Bool) -> None:
        self.estop_latched = bool(message.data)
        if self.estop_latched:
            self.bridge.estop(f"emergency stop ({ESTOP_TOPIC})")

    def _on_estop(self, request, response):
        self.bridge.estop(f"emergency stop (/motors/{self.motor}/estop)")
        response.success, response.message = True, self.bridge.service_state()
        return response

    def _on_reset(self, request, response):
        if self.estop_latched:
            response.success = False
            response.message = f"{ESTOP_TOPIC} is still true: publish false first (motion-control reset does)"
            return response
        response.success, response.message = self.bridge.reset()
        return response

    def _on_release_hold(self, request, response):
        response.success, response.message = self.bridge.release_hold()
        return response

    def _on_planner_status(self, message: PlannerStatus) -> None:
        self.liveness.heard(PLANNER, time.monotonic())
        self.planner_job_id = message.job_id

    def _watch_planner(self, now: float) -> None:
        """The planner is watched while a job it reports on streams: silent, it is a fault for
        that job. A stream no planner reports on (a characterisation run streams its own) is
        watched by its sender."""
        stream = self.bridge.stream
        streaming = stream is not None and not stream.ended and stream.job_id == self.planner_job_id
        if streaming and not self.liveness.watching(PLANNER):
            self.liveness.watch(PLANNER, self.values["planner_deadline_s"], now)
        elif not streaming:
            self.liveness.forget(PLANNER)
        for miss in self.liveness.check(now):
            self.bridge.fail_job(stream.job_id, f"{miss.name} silent for {miss.silent_s * 1e3:.0f} ms "
                                                f"(deadline {miss.deadline_s * 1e3:.0f} ms): halted")

    # ---- characterisation (the callbacks wait for the driver: it answers within milliseconds,
    # the measurement within a second or two) ----------------------------------------------

    def _on_command_current(self, request, response):
        try:
            self.bridge.command_current(request.iq_a, request.duration_s).result(COMMAND_WAIT_S)
        except (LinkError, TimeoutError, ValueError) as error:
            response.accepted, response.message = False, str(error)
            return response
        response.accepted, response.message = True, f"{request.iq_a:g} A for {request.duration_s:g} s"
        return response

    def _on_measure_rl(self, request, response):
        try:
            result = self.bridge.measure_rl(request.target_current_a, request.max_voltage_v).result(MEASURE_WAIT_S)
        except (LinkError, TimeoutError, ValueError) as error:
            response.ok, response.message = False, str(error)
            return response
        resistances = [r for r, p in ((result.resistance_a_ohm, Phase.A), (result.resistance_b_ohm, Phase.B))
                       if result.phases & p]
        inductances = [l for l, p in ((result.inductance_a_h, Phase.A), (result.inductance_b_h, Phase.B))
                       if result.phases & p]
        response.ok = result.status == MeasureStatus.OK
        response.resistance_ohm = float(np.mean(resistances)) if resistances else 0.0
        response.inductance_h = float(np.mean(inductances)) if inductances else 0.0
        response.message = (f"{MeasureStatus(result.status).name}: R {result.resistance_a_ohm:.4f}/"
                            f"{result.resistance_b_ohm:.4f} ohm, L {result.inductance_a_h * 1e3:.4f}/"
                            f"{result.inductance_b_h * 1e3:.4f} mH (phases A/B)")
        return response

    # ---- driver out ------------------------------------------------------------------------

    def _poll(self) -> None:
        batches = [batch.samples for batch in self.bridge.poll()]
        self.samples += batches
        now = time.monotonic()
        self._watch_planner(now)
        if batches and now - self.last_joint_s >= self.values["joint_state_period_s"]:
            self.last_joint_s = now
            self._publish_joint(batches[-1][-1], self._clock_offset_s())
        if self.samples and now - self.last_state_s >= self.values["state_period_s"]:
            self.last_state_s = now
            self._publish_state(np.concatenate(self.samples))
            self.samples = []
        while self.bridge.reports:
            self._publish_fault(self.bridge.reports.popleft())
        changed = (self.bridge.service_state() != self.reported_state
                   or self.setpoint_subscription.get_publisher_count() != self.reported_writers)
        if changed or now - self.last_diagnostics_s >= self.values["diagnostics_period_s"]:
            self._publish_diagnostics(now)

    def _publish_state(self, samples: np.ndarray) -> None:
        state = MotorState(actuator_name=self.motor, sequence=self.sequence, **state_columns(samples, python_arrays=True))
        state.header.stamp = self.get_clock().now().to_msg()
        offset = self.bridge.clock_offset_ns()
        state.clock_offset_known = offset is not None
        state.clock_offset_ns = offset or 0
        self.state_publisher.publish(state)
        self.sequence += 1

    def _publish_joint(self, last: np.void, offset: float) -> None:
        joint = JointState(name=[self.motor], position=[float(last["obsv_position"])],
                           velocity=[float(last["obsv_velocity"])], effort=[self.kt * float(last["cur_q"])])
        sample_time = self.bridge.schedule_time(int(last["timestamp_us"]), offset)
        joint.header.stamp = (Time(nanoseconds=int(sample_time * 1e9)) if np.isfinite(sample_time)
                              else self.get_clock().now()).to_msg()
        self.joint_publisher.publish(joint)

    def _publish_fault(self, report) -> None:
        status = DiagnosticStatus(level=OK if report.recovered else ERROR, name=self.motor, message=report.reason,
                                  hardware_id=self.bridge.port_name)
        status.values = [KeyValue(key="job_id", value=report.job_id), KeyValue(key="node", value=self.get_name()),
                         KeyValue(key="driver_faults", value=str(int(report.driver_faults))),
                         KeyValue(key="kind", value="recovered" if report.recovered else "fault")]
        self.fault_publisher.publish(status)
        text = report.reason + (f" (job {report.job_id})" if report.job_id else "")
        if report.recovered:
            self.get_logger().info(text)
        else:
            self.get_logger().error(text)

    def _publish_diagnostics(self, now: float) -> None:
        self.last_diagnostics_s = now
        state = self.bridge.service_state()
        if state != self.reported_state:
            self.get_logger().info(f"driver {self.motor}: {state}" + (f" on {self.bridge.port_name}"
                                                                       if self.bridge.port_name else ""))
        self.reported_state = state
        # Writers this bridge's reader has matched: DDS drops what a reader gets from a writer it
        # has not matched yet, so `run` starts a job only once every bridge has the planner's.
        self.reported_writers = self.setpoint_subscription.get_publisher_count()
        level = OK if state == READY else ERROR if self.bridge.state == FAULTED else WARN
        figures = dict(self.bridge.figures(), motor=self.motor, mode=self.values["mode"],
                       setpoint_writers=self.reported_writers)
        self.diagnostics.publish(level, state, figures)

    def close(self) -> None:
        self.bridge.close()


def main(args=None) -> int:
    return run(DriverBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
