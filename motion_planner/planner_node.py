"""PlannerNode: the one base of the planner nodes. TargetTrajectory chunks in, SetpointChunks
out, each published `lead_s` before its first sample is due; PlannerStatus every status period
(flow control for the ingest, progress, completion, the planner and model version in use).

A subclass gives its node name, its planner's registry name (motion_planner.planners) and the
specs of its planner's own parameters, which reach load_planner as options:

    class TrapezoidPlannerNode(PlannerNode):
        node_name, planner_name = "trapezoid_planner", "trapezoid"
        planner_specs = [ParamSpec("buffer_blocks", 64, "look-ahead buffer, blocks", at_least(2))]

Threads: the planning cycle (SetpointSchedule.plan, the planner's step: a solve may take tens of
ms) runs in a worker thread every replan_period_s; the node's timer releases due chunks and
publishes status, so a long cycle never delays them. The schedule's lock guards what both touch;
`self.lock` guards the job fields (schedule, job start, error). The worker first warms the planner
up (compiles): /diagnostics says `warming up`, then `ready` with the compile time as a value.

Subscribes /job/trajectory, /job/status (a job that failed elsewhere is no longer streamed) and
/model/params (a newer, valid model for this machine is adopted between cycles, no restart);
publishes /planner/setpoints, /planner/status, /diagnostics and, latched, its nominal model on
/model/params (version 1).

Liveness (issue 9 section 1), while a job streams: every driver bridge must be heard on
/joint_states (each publishes its joint about every 10-14 ms) within bridge_deadline_s, and the
ingest on /job/status (every status_period_s while a job is active) within ingest_deadline_s.
A silent bridge (killed, stopped, or its simulator link dead: no telemetry, no joint state) is
a fault with its name on /motors/faults, and the planner halts the job on its path at once,
without waiting for the ingest's STOPPING; a silent ingest halts it too (nobody could end it).
"""
from __future__ import annotations

import gc
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from motion_control_msgs.msg import JobStatus, ModelParams, PlannerStatus, SetpointChunk, TargetTrajectory
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from machine_models.config import load_machine, machine_problem
from machine_models.inverse_model import Plant
from machine_models.margin import DEFAULT_SIGMAS, RULES, current_margin
from motion_control.ros import qos
from motion_control.ros.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher
from motion_control.ros.model_messages import model_problem, nominal_model_message, plant_from_message
from motion_control.ros.parameters import ParamSpec, above, declare, one_of
from motion_planner import planners
from motion_planner.setpoint_schedule import SetpointSchedule
from motion_planner.stopping import PAUSED, RUNNING, STOPPED, Outgoing, StreamControl
from motion_planner.trajectory_messages import from_message
from motor_driver_bridge.liveness import Deadlines

COMMON_SPECS = (
    ParamSpec("machine", "corexy_printer", "machine name (config/machines) or machine YAML path"),
    ParamSpec("sample_interval_s", 0.001, "setpoint sample interval, s", above(0.0)),
    ParamSpec("chunk_duration_s", 0.05, "time covered by one SetpointChunk, s", above(0.0)),
    ParamSpec("lead_s", 0.3, "publish a chunk this long before its first sample is due, s", above(0.0)),
    ParamSpec("replan_period_s", 0.01, "period of the planning cycle (worker thread), s", above(0.0)),
    ParamSpec("status_period_s", 0.1, "PlannerStatus and diagnostics period, s", above(0.0)),
    ParamSpec("stop_time_s", 0.15, "a stop on the path (halt, pause, cancel, fault) takes this long, s",
              above(0.0)),
    ParamSpec("bridge_deadline_s", 1.0, "while a job streams, a driver bridge silent on /joint_states this "
              "long is a fault with its name (it publishes every 10-30 ms, but on a loaded 2-core machine "
              "the whole graph stalls for 0.5 s at times; a bridge that exits is noticed at once by run), s",
              above(0.0)),
    ParamSpec("ingest_deadline_s", 1.5, "while a job streams, the ingest silent on /job/status this long "
              "halts the job on its path (it publishes every 0.5 s), s", above(0.0)),
    ParamSpec("halt_latency_s", 0.03, "a stop replaces the setpoints from this long after the request "
              "on (the way to the drivers), s", above(0.0)),
    ParamSpec("start_latency_s", 0.25, "a resume and a start after a rest (an underrun, a pause point) "
              "replace the setpoints from this long on (a pause is a stop: halt_latency_s): they have no "
              "deadline, and on a loaded machine a start that reaches a bridge late loses its first "
              "samples, s", above(0.0)),
    ParamSpec("margin_rule", "fixed", "current margin of an adopted model: fixed (limits.model_margin) or "
              "model_error (the least over motors of 1 - margin_sigmas x the model's plan error / the "
              "driver's current limit, clipped to [0.5, 0.95]; machine_models/margin.py)", one_of(*RULES)),
    ParamSpec("margin_sigmas", DEFAULT_SIGMAS, "model_error rule: standard deviations of the plan error "
              "kept in reserve", above(0.0)),
)
# Job states whose setpoints are never published again.
STOPPED_STATES = {JobStatus.FAILED, JobStatus.CANCELLED}
ACTIVE_STATES = {JobStatus.RUNNING, JobStatus.PAUSED, JobStatus.STOPPING}
INGEST = "gcode_ingest"   # the watched /job/status stream
# The watch runs every RELEASE_PERIOD_S; a longer gap means this node itself stalled (its
# executor busy, the machine loaded): the streams' messages may be queued, not missing, so
# that check is skipped and the next one, a period later, judges.
WATCH_STALL_S = 0.05
RELEASE_PERIOD_S = 0.01  # the timer that releases due chunks and publishes status
OWN_STALL_S = 0.5        # a release cycle this late: the node was stopped or starved
# After such a stall, rest samples reach only this far ahead until a fresh job status is read:
# enough to ride a further short stall, few for the bridges to refuse if the job had failed.
HELD_LEAD_S = 0.2
WARMING_UP, READY = "warming up", "ready"  # diagnostics messages the run layer waits for


BRIDGE_PREFIX = "driver_bridge_"


def bridge_stream(actuator: str) -> str:
    """The watched stream of an actuator's bridge: named as the run layer names its node."""
    return BRIDGE_PREFIX + actuator


def check_common(values: dict) -> str | None:
    """Checks across the common parameters (the machine file loads, chunks fit the lead)."""
    problem = machine_problem(values["machine"])
    if problem:
        return problem
    if values["chunk_duration_s"] < values["sample_interval_s"]:
        return "chunk_duration_s: must be at least one sample_interval_s"
    if values["lead_s"] < 2 * values["chunk_duration_s"]:
        return "lead_s: must be at least two chunk_duration_s, or chunks arrive late"
    if values["start_latency_s"] >= values["lead_s"]:
        return "start_latency_s: must be less than lead_s (a start replaces setpoints already sent)"
    if values["replan_period_s"] > values["lead_s"] / 2:
        return "replan_period_s: must be at most half of lead_s, or the planner cannot keep the lead"
    return None


class PlannerNode(Node):
    node_name: str = ""
    planner_name: str = ""
    planner_specs: tuple | list = ()   # the planner's own parameters (options of load_planner)
    default_overrides: dict = {}       # common parameter name -> this node's built-in default

    def __init__(self):
        super().__init__(self.node_name)
        self.values = declare(self, self.specs(), extra_check=check_common)
        self.machine = load_machine(self.values["machine"])
        self.setpoint_publisher = self.create_publisher(SetpointChunk, "/planner/setpoints", qos.SETPOINTS)
        self.status_publisher = self.create_publisher(PlannerStatus, "/planner/status", qos.STATUS)
        self.trajectory_subscription = self.create_subscription(TargetTrajectory, "/job/trajectory",
                                                                self._on_trajectory, qos.TRAJECTORY)
        self.create_subscription(JobStatus, "/job/status", self._on_job_status, qos.LATCHED)
        self.diagnostics = DiagnosticsPublisher(self)
        # The nominal model, latched on the exchange topic (and so recorded); refits publish newer ones.
        self.model_publisher = self.create_publisher(ModelParams, "/model/params", qos.LATCHED)
        nominal = nominal_model_message(self.machine)
        nominal.header.stamp = self.get_clock().now().to_msg()
        self.model_publisher.publish(nominal)
        self.model_plant = Plant(self.machine.motors, self.machine.axes, self.machine.kinematic_params)
        self.model_version = nominal.version
        self.model_margin = self._margin_of(nominal)
        self.model_refusal = ""
        self.create_subscription(ModelParams, "/model/params", self._on_model, qos.LATCHED)
        self.liveness = Deadlines()
        self.last_watch_s = time.monotonic()
        self.fault_publisher = self.create_publisher(DiagnosticStatus, "/motors/faults", qos.STATUS)
        self.create_subscription(DiagnosticStatus, "/motors/faults", self._on_fault, qos.STATUS)
        self.create_subscription(JointState, "/joint_states", self._on_joint_state, qos.STATUS)
        self.create_subscription(Bool, "/emergency_stop", self._on_emergency_stop, qos.LATCHED)
        self.lock = threading.Lock()
        self.job_id = ""
        self.job_state = JobStatus.IDLE   # the current job's, from /job/status
        self.schedule: SetpointSchedule | None = None
        self.control = StreamControl(self.values["sample_interval_s"])  # each job gets its own
        self.sequence = 0         # SetpointChunk.sequence of the next message of the job
        self.job_start = None     # ROS time of job time 0
        self.error = ""
        self.error_reported = True
        self.offered_version = 0  # the model version offered to the current job's planner
        self.warm_up_s: float | None = None
        self.broken = ""          # the planner could not warm up: every job fails with this
        self.solve_time_s = 0.0
        self.last_lead_s = 0.0
        self.last_status = 0.0
        self.last_cycle = time.monotonic()
        self.held_since_ns: int | None = None   # set after this node stalled (see _notice_own_stall)
        self._stop = threading.Event()
        self.worker = threading.Thread(target=self._work, name=f"{self.node_name}_planning", daemon=True)
        self.worker.start()
        self.create_timer(RELEASE_PERIOD_S, self._release_cycle)

    @classmethod
    def specs(cls) -> list[ParamSpec]:
        common = [ParamSpec(s.name, cls.default_overrides.get(s.name, s.default), s.description, s.validate,
                            s.read_only) for s in COMMON_SPECS]
        return common + list(cls.planner_specs)

    def close(self) -> None:
        """Stop the planning thread (spin.run calls this before destroying the node)."""
        self._stop.set()
        self.worker.join(timeout=5.0)

    # Callbacks (the executor's thread)

    def _on_trajectory(self, message: TargetTrajectory) -> None:
        with self.lock:
            if message.job_id != self.job_id:
                if message.sequence != 0:
                    return  # the tail of a job that was abandoned
                if self.broken:
                    self.job_id, self.schedule = message.job_id, None
                    self._fail(self.broken)
                    return
                try:
                    planner, sampler = planners.load_planner(self.planner_name, self.machine, self.values)
                except Exception as error:  # a planner that cannot start fails the job it was given
                    self.job_id, self.schedule = message.job_id, None
                    self._fail(f"planner {self.planner_name}: {type(error).__name__}: {error}")
                    return
                chunk_samples = max(1, round(self.values["chunk_duration_s"] / self.values["sample_interval_s"]))
                self.job_id, self.error = message.job_id, ""
                self.schedule, self.job_start = SetpointSchedule(planner, sampler, chunk_samples), None
                self.control = StreamControl(self.values["sample_interval_s"], self.values["stop_time_s"],
                                             self.values["halt_latency_s"], self.values["start_latency_s"])
                self.sequence = 0
                # Watched only once the ingest reports on the job: a planner driven without an
                # ingest (a test, a replay) has nobody to miss.
                self.job_state = JobStatus.IDLE
                self.offered_version = planner.model_version
                self.get_logger().info(f"job {self.job_id}: planning ({self.planner_name})")
            if self.error or self.schedule is None:
                return
            schedule = self.schedule
        try:
            schedule.offer(message.sequence, from_message(message), message.end_of_job)
        except ValueError as error:
            with self.lock:
                self._fail(str(error))

    def _on_job_status(self, message: JobStatus) -> None:
        """The job's state from the ingest: STOPPING halts on the path and the job ends there,
        PAUSED halts on the path and holds, RUNNING after a pause resumes; a job that failed or
        was cancelled is not streamed any further."""
        if message.job_id != self.job_id:
            return
        if self.held_since_ns is not None and Time.from_msg(message.header.stamp).nanoseconds >= self.held_since_ns:
            self.held_since_ns = None     # what the ingest says now is known: release again
        self.liveness.heard(INGEST, time.monotonic())
        self.job_state = message.state
        with self.lock:
            if self.schedule is not None:
                self.schedule.feed_override = float(message.feed_override)
            if message.state in STOPPED_STATES:
                if self.schedule is not None:
                    self.get_logger().warning(f"job {self.job_id} stopped (state {message.state}: "
                                              f"{message.reason}): no more setpoints for it")
                    self.schedule, self.job_start = None, None
                return
            if self.schedule is None or self.job_start is None or self.error:
                return
            now = self._job_time(self.job_start)
            mode = self.control.mode
            if message.state in (JobStatus.STOPPING, JobStatus.PAUSED):
                outgoing = self.control.halt(now, end_job=message.state == JobStatus.STOPPING,
                                             rest_of=self.schedule.rest_sample)
                what = "halt" if message.state == JobStatus.STOPPING else "pause"
            elif message.state == JobStatus.RUNNING and self.control.mode == PAUSED and not self.control.starved:
                outgoing, what = self.control.resume(now), "resume"
            else:
                return
            if self.control.mode == mode and not outgoing:
                return   # the same state again (JobStatus comes every status period)
            self.get_logger().warning(f"job {self.job_id}: {what} on the path at job time {now:.3f} s "
                                      f"({message.reason or 'operator'})")
            for out in outgoing:
                self.setpoint_publisher.publish(self._message(out, self.job_start))

    def _on_emergency_stop(self, message: Bool) -> None:
        """Every driver stops at once on its own; the planner sends nothing more for the job from
        this moment, not only from the ingest's FAILED a hop later (a chunk in between would be
        stale work the bridges must refuse)."""
        if not message.data:
            return
        with self.lock:
            if self.schedule is None:
                return
            self.schedule, self.job_start = None, None
        self.get_logger().warning(f"job {self.job_id}: emergency stop: no more setpoints for it")

    def _on_joint_state(self, message: JointState) -> None:
        now = time.monotonic()
        for name in message.name:
            self.liveness.heard(bridge_stream(name), now)

    def _watch_liveness(self) -> None:
        """While a job streams, the bridges and the ingest are watched (their clocks start when
        the stream does); a miss halts the job on its path."""
        now = time.monotonic()
        stalled = now - self.last_watch_s > WATCH_STALL_S
        self.last_watch_s = now
        with self.lock:
            streaming = (self.schedule is not None and self.job_start is not None and not self.error
                         and self.job_state in ACTIVE_STATES)
        streams = {bridge_stream(name): self.values["bridge_deadline_s"] for name in self.machine.actuator_names}
        streams[INGEST] = self.values["ingest_deadline_s"]
        for name, deadline in streams.items():
            if not streaming:
                self.liveness.forget(name)
            elif not self.liveness.watching(name):
                self.liveness.watch(name, deadline, now)
        if stalled:
            return   # this node was not looking: what it missed may still be queued for it
        for miss in self.liveness.check(now):
            self._on_silent(miss)

    def _on_fault(self, message: DiagnosticStatus) -> None:
        """The ingest's exit, reported by the run layer: nobody could end the job, so it is
        halted on its path at once (its silence would be noticed only after ingest_deadline_s)."""
        if message.level == DiagnosticStatus.ERROR and message.name == INGEST:
            with self.lock:
                watched = self.job_state in ACTIVE_STATES
            if watched:
                self._halt_on_path(message.message)

    def _halt_on_path(self, what: str) -> str | None:
        """Halt the streaming job on its path; its id, or None when nothing streams."""
        with self.lock:
            if self.schedule is None or self.job_start is None:
                return None
            job_id, job_start = self.job_id, self.job_start
            now = self._job_time(job_start)
            outgoing = self.control.halt(now, end_job=True, rest_of=self.schedule.rest_sample)
            for out in outgoing:
                self.setpoint_publisher.publish(self._message(out, job_start))
        self.get_logger().error(f"job {job_id}: {what}: halt on the path at job time {now:.3f} s")
        return job_id

    def _on_silent(self, miss) -> None:
        what = (f"{miss.name} silent for {miss.silent_s * 1e3:.0f} ms "
                f"(deadline {miss.deadline_s * 1e3:.0f} ms)")
        job_id = self._halt_on_path(what)
        if job_id is None:
            return
        if miss.name.startswith(BRIDGE_PREFIX):   # a bridge's fault, for the ingest to fail the job
            motor = miss.name[len(BRIDGE_PREFIX):]
            status = DiagnosticStatus(level=DiagnosticStatus.ERROR, name=motor, message=what,
                                      hardware_id=miss.name)
            status.values = [KeyValue(key="job_id", value=job_id), KeyValue(key="node", value=self.get_name()),
                             KeyValue(key="kind", value="liveness"),
                             KeyValue(key="silent_ms", value=f"{miss.silent_s * 1e3:.1f}")]
            self.fault_publisher.publish(status)

    def _on_model(self, message: ModelParams) -> None:
        """A model on the exchange topic: adopted if newer and valid, else refused with the reason."""
        if message.version == self.model_version:
            return  # the model in use (our own nominal one comes back this way)
        problem = model_problem(message, self.machine, self.model_version)
        if problem:
            self.model_refusal = f"model version {message.version} ({message.origin}) refused: {problem}"
            self.get_logger().warning(self.model_refusal)
            return
        margin = self._margin_of(message)
        with self.lock:
            self.model_plant, self.model_version = plant_from_message(message), message.version
            self.model_margin = margin
            self.model_refusal = ""
        self.get_logger().info(f"model version {message.version} accepted ({message.origin}); "
                               f"margin {margin.value:.3f} ({margin.reason})")

    def _margin_of(self, message: ModelParams):
        """The current margin to plan a model with, by margin_rule (machine_models.margin)."""
        return current_margin(self.values["margin_rule"], float(self.machine.limits.model_margin),
                              [m.current_limit_a for m in message.motors], list(message.plan_error_a),
                              [m.name for m in message.motors], self.values["margin_sigmas"])

    # The planning thread

    def _work(self) -> None:
        try:
            planner, _ = planners.load_planner(self.planner_name, self.machine, self.values)
            self.warm_up_s = float(planner.warm_up())
            # The warm-up's traces and programs live as long as the process; left to the cyclic
            # collector, each full collection walks them again (85 ms here after the optimizer's
            # warm-up, several times that on a loaded machine: chunk gaps of 300 ms mid-job).
            gc.freeze()
        except Exception as error:  # the node cannot plan: say so where the run layer looks
            with self.lock:
                self.broken = f"warm-up of planner {self.planner_name}: {type(error).__name__}: {error}"
                self._fail(self.broken)
            return
        self.get_logger().info(f"{self.planner_name} planner ready (warm-up {self.warm_up_s:.3f} s)")
        period = self.values["replan_period_s"]
        next_cycle = time.monotonic()
        while not self._stop.is_set():
            self._plan_cycle(period)
            next_cycle = max(next_cycle + period, time.monotonic())
            self._stop.wait(next_cycle - time.monotonic())

    def _plan_cycle(self, period: float) -> None:
        with self.lock:
            schedule, job_start, error = self.schedule, self.job_start, self.error
            plant, version, margin = self.model_plant, self.model_version, self.model_margin.value
            adopt = schedule is not None and version != self.offered_version
            if adopt:
                self.offered_version = version
        control = self.control
        if schedule is None or error or not (control.mode == RUNNING or control.starved):
            return   # nothing to plan for a halted job; a paused one plans again once resumed
        started = time.perf_counter()
        try:
            if adopt:  # between cycles: the planner takes the model for what it has not made final
                self.get_logger().info(f"job {self.job_id}: {schedule.planner.adopt_model(plant, version, margin)}")
            job_time = None if job_start is None else self.control.plan_time(self._job_time(job_start))
            schedule.plan(job_time, self.values["lead_s"], period)
        except Exception as failure:  # a planner bug must fail the job loudly, not hang it
            with self.lock:
                if schedule is self.schedule:
                    self._fail(f"{type(failure).__name__}: {failure}")
        self.solve_time_s = time.perf_counter() - started

    # The timer (the executor's thread)

    def _fail(self, reason: str) -> None:
        """Fail the current job (call with self.lock held); the timer reports it at once."""
        self.error, self.error_reported = reason, False
        self.get_logger().error(f"job {self.job_id}: {reason}")

    def _release_cycle(self) -> None:
        self._notice_own_stall()
        with self.lock:
            schedule = self.schedule if not self.error else None
        if schedule is not None:
            self._release_due_chunks(schedule, held=self.held_since_ns is not None)
        self._watch_liveness()
        if not self.error_reported or time.monotonic() - self.last_status >= self.values["status_period_s"]:
            self._publish_status()

    def _notice_own_stall(self) -> None:
        """After this node was stopped or starved for OWN_STALL_S (SIGSTOP, a frozen machine),
        the plan it would release may belong to a job the ingest failed meanwhile: none of it goes
        out until a /job/status stamped after the stall has been read (the ingest sends one every
        status period). A stream still alive is kept alive meanwhile, as in an underrun: a moving
        machine stops on the path within what was sent, a resting one gets rest samples, only
        HELD_LEAD_S ahead (a bridge of a failed job refuses them), and the job goes on once that
        status says it runs. A stream that ran dry during the stall gets nothing: the drivers
        have stopped it, and anything sent now would be stale."""
        now = time.monotonic()
        gap, self.last_cycle = now - self.last_cycle, now
        if gap > OWN_STALL_S and self.schedule is not None:
            self.held_since_ns = self.get_clock().now().nanoseconds
            self.get_logger().warning(f"job {self.job_id}: this node stalled for {gap:.2f} s: releasing none "
                                      f"of the plan until a fresh job status")

    def _job_time(self, job_start) -> float:
        return (self.get_clock().now() - job_start).nanoseconds * 1e-9

    def _release_due_chunks(self, schedule: SetpointSchedule, held: bool = False) -> None:
        """Publish what is due: the schedule's chunks, or, while paused, resting or held (see
        _notice_own_stall), the samples that keep the drivers' stream alive."""
        lead = self.values["lead_s"]
        hold_lead = min(lead, HELD_LEAD_S) if held else lead
        while True:
            with self.lock:
                if schedule is not self.schedule or self.error:
                    return  # failed or replaced meanwhile: nothing more of it goes out
                if self.job_start is None:
                    if held or not schedule.ready:
                        return
                    self.job_start = self.get_clock().now() + Duration(seconds=lead)
                job_start = self.job_start
                control = self.control
                now = self._job_time(job_start)
                if held and (control.sent_until_s is None or control.sent_until_s <= now):
                    return   # the stream ran dry during the stall: nothing left to keep alive
                if control.mode == PAUSED and control.starved and schedule.ready and not held:
                    # the late path has arrived: start on the path again
                    self.get_logger().warning(f"job {self.job_id}: the plan caught up, resume at job time {now:.3f} s")
                    for out in control.resume(now):
                        self.setpoint_publisher.publish(self._message(out, job_start))
                if control.mode != RUNNING:   # paused: rest samples keep the stream alive
                    for out in control.hold_more(now, hold_lead, schedule.chunk_samples):
                        self.setpoint_publisher.publish(self._message(out, job_start))
                    return
                chunk = None if held else schedule.next_chunk(control.plan_time(now), lead)
                if chunk is None:   # the plan fell behind, rests at a pause point, or is held: no gap
                    underrun = control.underrun(now, hold_lead, schedule.chunk_samples, schedule.rest_sample)
                    for out in underrun:
                        self.setpoint_publisher.publish(self._message(out, job_start))
                    return
                out = control.release(chunk, now)
                self.last_lead_s = out.start_s - now
                self.setpoint_publisher.publish(self._message(out, job_start))

    def _message(self, out: Outgoing, job_start) -> SetpointChunk:
        """The message of a chunk going out (call with self.lock held: it numbers them)."""
        chunk = out.chunk
        message = SetpointChunk(job_id=self.job_id, sequence=self.sequence,
                                sample_interval_s=self.values["sample_interval_s"],
                                end_of_job=chunk.end_of_job, replace_from_start=out.replace)
        self.sequence += 1
        message.header.stamp = self.get_clock().now().to_msg()
        message.start_time = (job_start + Duration(seconds=out.start_s)).to_msg()
        message.actuator_names = list(self.machine.actuator_names)
        message.positions = chunk.positions.ravel().tolist()
        message.velocities = chunk.velocities.ravel().tolist()
        message.accelerations = chunk.accelerations.ravel().tolist()
        message.source_line = chunk.line.astype("uint32").tolist()
        return message

    def _publish_status(self) -> None:
        self.last_status = time.monotonic()
        with self.lock:
            schedule, job_start, error = self.schedule, self.job_start, self.error
            self.error_reported = True
        status = PlannerStatus(planner=self.planner_name, job_id=self.job_id, error=error,
                               solve_time_s=self.solve_time_s, lead_s=self.last_lead_s,
                               model_version=self.model_version, current_margin=self.model_margin.value)
        status.header.stamp = self.get_clock().now().to_msg()
        if schedule is not None:
            progress, planner = schedule.progress, schedule.planner
            status.model_version = planner.model_version
            status.current_margin = planner.current_margin
            status.cost = float(planner.cost)
            violation = planner.constraint_violation
            status.constraint_violation = 0.0 if violation is None else float(violation)
            status.fallbacks, status.last_fallback = int(planner.fallbacks), planner.last_fallback
            status.last_trajectory_sequence = progress.last_sequence
            status.setpoint_chunks = progress.published_chunks
            status.planned_time_s = progress.planned_time_s
            pending = planner.pending
            status.buffered_segments = pending
            status.horizon_fill = min(1.0, pending / planner.buffer_size)
            status.underruns = progress.underruns
            if job_start is not None:
                now = self._job_time(job_start)
                executed = max(0.0, self.control.plan_time(now))
                status.executed_time_s = min(executed, progress.planned_time_s)
                status.executing_line = schedule.line_at(status.executed_time_s)
                ran_out = self.control.mode == RUNNING and progress.end_time_s is not None
                status.job_finished = (ran_out and executed >= progress.end_time_s) or self.control.finished(now)
        else:
            status.last_trajectory_sequence = -1
        self.status_publisher.publish(status)
        self._publish_diagnostics(status)

    def _publish_diagnostics(self, status: PlannerStatus) -> None:
        values = {"planner": self.planner_name, "model_version": status.model_version,
                  "current_margin": status.current_margin,
                  "warm_up_s": self.warm_up_s if self.warm_up_s is not None else "",
                  "job_id": self.job_id, "setpoint_chunks": status.setpoint_chunks,
                  "planned_time_s": status.planned_time_s, "lead_s": status.lead_s,
                  "solve_time_s": status.solve_time_s, "underruns": status.underruns,
                  "fallbacks": status.fallbacks, "last_fallback": status.last_fallback,
                  "model_refused": self.model_refusal,
                  # matched endpoints, for `run`'s start: DDS drops what goes out before both sides matched
                  "setpoint_readers": self.setpoint_publisher.get_subscription_count(),
                  "trajectory_writers": self.trajectory_subscription.get_publisher_count()}
        if status.error:
            level, message = ERROR, status.error
        elif self.warm_up_s is None:
            level, message = OK, WARMING_UP
        else:
            level, message = (WARN if status.underruns or self.model_refusal else OK), READY
        self.diagnostics.publish(level, message, values)

