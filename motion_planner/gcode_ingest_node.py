"""gcode_ingest: load a job, validate all of it, then stream it to the planner with flow control.

Topics: publishes /job/trajectory (TargetTrajectory) and /job/status (JobStatus, latched);
subscribes /planner/status (flow control, progress, completion), /job/path (nav_msgs/Path,
a job from points) and /motors/faults (a driver bridge's fault fails the job it hit).
Services: ~/load_job (LoadJob); job control ~/pause, ~/resume, ~/cancel (std_srvs/Trigger) and
~/set_feed_override (SetFeedOverride). The job's states are motion_planner.job_states: a cancel
or a fault first goes to STOPPING, while the planner halts on the path, and ends once the planner
reports the stop executed (or after stop_timeout_s). /emergency_stop (std_msgs/Bool, latched)
fails the running job at once: the drivers have halted by themselves.

Liveness: while a job is active and the planner has reported on it, a planner silent on
/planner/status past planner_deadline_s (killed, stopped) fails the job at once with fault
`planner` (it cannot halt on the path any more; the bridges halt their drivers for a FAILED job
and watch the planner themselves as well).

Flow control: at most `window_chunks` chunks beyond the newest one the planner reports taken in
(PlannerStatus.last_trajectory_sequence), so the planner is never starved and never flooded.

The program's own job control (motion_planner/program_points.py): at a pause point (M0, M600,
M601; M1 with optional_stop) the ingest holds the rest of the path back; the planner comes to
rest on the stop row and holds there; once it reports everything executed, the job is PAUSED
with the reason ("M600 filament change at part.gcode:123") until ~/resume. An M220 factor
becomes the job's feed override (JobStatus.feed_override, as ~/set_feed_override sets it) once
the planner has taken in every chunk before it, and before the chunk it applies to goes out.
"""
from __future__ import annotations

import os
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from motion_control_msgs.msg import JobStatus, PlannerStatus, TargetTrajectory
from motion_control_msgs.srv import LoadJob
from motion_control_msgs.srv import SetFeedOverride
from nav_msgs.msg import Path
from rclpy.node import Node
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from machine_models.config import load_machine, machine_problem
from motion_control.ros import qos
from motion_control.ros.diagnostics import ERROR, OK, DiagnosticsPublisher
from motion_control.ros.parameters import ParamSpec, above, at_least, declare, one_of, within
from motion_control.ros.spin import run
from motion_planner import ingest, job_states
from motion_planner.job_stream import chunks
from motion_planner.program_points import ProgramPoints
from motion_planner.trajectory_messages import to_message
from motor_driver_bridge.liveness import Deadlines

PLANNER = "planner"   # the watched /planner/status stream
WATCH_STALL_S = 0.05  # the pump runs every 10 ms; a longer gap: this node stalled, skip that check
# The planner reports on a job only once it has its first chunk: still reporting on another
# this long after that chunk went out, it did not get it (a reader matched late, so DDS dropped
# what came before: volatile QoS keeps nothing for it, and the writer's match count does not
# say whether the reader has matched the writer too). Then the window goes out again.
START_RESEND_S = 0.2

SPECS = [
    ParamSpec("machine", "corexy_printer", "machine name (config/machines) or machine YAML path"),
    ParamSpec("job", "", "job file to load at start-up ('' = wait for ~/load_job or /job/path)"),
    ParamSpec("start", True, "start streaming a valid job as soon as it is loaded"),
    ParamSpec("chunk_segments", 200, "segments per TargetTrajectory message", at_least(1)),
    ParamSpec("window_chunks", 4, "chunks sent beyond the newest one the planner has taken in",
              at_least(1)),
    ParamSpec("resend_s", 1.0, "chunks the planner has not acknowledged this long after they went out (or "
              "since its last acknowledgement) are sent again; it drops what it has. It acknowledges "
              "what it took in, after a solve of up to 0.4 s and a status period, s", above(0.0)),
    ParamSpec("chordal_tolerance_m", 2e-6, "arc linearisation tolerance, m", above(0.0)),
    ParamSpec("homing", "start", "G28: 'start' = rapid to the machine's start position (closed-loop "
              "drivers know where they are), 'error' = refuse jobs that home", one_of("start", "error")),
    ParamSpec("current_scale", 1.0, "fraction of available motor current the planner may use",
              within(0.0, 1.0)),
    ParamSpec("didt_scale", 1.0, "fraction of available dI/dt the planner may use", within(0.0, 1.0)),
    ParamSpec("path_feed_m_s", 0.05, "feed for jobs that arrive as nav_msgs/Path, m/s", above(0.0)),
    ParamSpec("status_period_s", 0.5, "JobStatus and diagnostics period while running, s", above(0.0)),
    ParamSpec("planner_deadline_s", 0.5, "while a job is active, /planner/status silent this long fails it "
              "(the planner publishes every 0.1 s; on a loaded 2-core machine it stalls 0.3 s at times), s",
              above(0.0)),
    ParamSpec("optional_stop", True, "M1 (optional stop) pauses the job like M0 (LinuxCNC's optional stop "
              "switch); false: the machine only comes to rest there"),
    ParamSpec("stop_timeout_s", 3.0, "a stop the planner has not confirmed by then fails the job, s",
              above(0.0)),
]


class GcodeIngestNode(Node):
    def __init__(self):
        super().__init__("gcode_ingest")
        self.values = declare(self, SPECS, extra_check=lambda values: machine_problem(values["machine"]))
        self.machine = load_machine(self.values["machine"])
        self.trajectory_publisher = self.create_publisher(TargetTrajectory, "/job/trajectory", qos.TRAJECTORY)
        self.status_publisher = self.create_publisher(JobStatus, "/job/status", qos.LATCHED)
        self.create_subscription(PlannerStatus, "/planner/status", self._on_planner_status, qos.STATUS)
        self.create_subscription(Path, "/job/path", self._on_path, qos.TRAJECTORY)
        self.create_subscription(DiagnosticStatus, "/motors/faults", self._on_motor_fault, qos.STATUS)
        self.create_subscription(Bool, "/emergency_stop", self._on_emergency_stop, qos.LATCHED)
        self.create_service(LoadJob, "~/load_job", self._on_load_job)
        for event in ("pause", "resume", "cancel"):
            self.create_service(Trigger, f"~/{event}", self._job_request(event))
        self.create_service(SetFeedOverride, "~/set_feed_override", self._on_feed_override)
        self.diagnostics = DiagnosticsPublisher(self)
        self.status = JobStatus(state=JobStatus.IDLE, feed_override=1.0)
        self.stop_cause = ""          # "cancel" or "fault" while STOPPING
        self.stopping_since = 0.0
        self.emergency_stop = False
        self.stream = None
        self.points = None            # the job's pause points and M220 factors
        self.next_chunk = None        # a chunk taken from the stream, not sent yet (an M220 waits)
        self.held_back = None         # the pause point whose stop row ends what was sent
        self.sent_sequence = -1
        self.acked_sequence = -1
        self.unacked: list[TargetTrajectory] = []   # sent, not acknowledged by the planner yet
        self.progress_at = 0.0        # when the planner last acknowledged (or the first chunk went out)
        self.planner_elsewhere_at = 0.0   # when the planner last reported on another job while ours had begun
        self.last_status_time = 0.0
        self.liveness = Deadlines()
        self.last_watch_s = time.monotonic()
        self.create_timer(0.01, self._pump)
        self._publish_status()
        if self.values["job"]:
            self.load_file(self.values["job"], self.values["start"])

    # --- loading -------------------------------------------------------------------------
    def _options(self) -> ingest.IngestOptions:
        return ingest.IngestOptions(chordal_tolerance_m=self.values["chordal_tolerance_m"],
                                    homing=self.values["homing"],
                                    current_scale=self.values["current_scale"],
                                    didt_scale=self.values["didt_scale"])

    def _busy(self) -> str | None:
        if self.emergency_stop:
            return "the emergency stop is engaged: reset it first"
        if self.status.state in job_states.ACTIVE:
            return f"job {self.status.job_id} is {job_states.NAMES[self.status.state]}"
        return None

    def load_file(self, path: str, start: bool) -> JobStatus:
        if busy := self._busy():
            return self._refuse(busy)
        job_id = f"{os.path.splitext(os.path.basename(path))[0]}-{int(time.time())}"
        self.status = JobStatus(job_id=job_id, source=path, feed_override=self.status.feed_override)
        try:
            result = ingest.validate_job(path, self.machine, self._options())
        except OSError as error:
            return self._fail(f"cannot read {path}: {error.strerror or error}")
        self.status.total_lines = result.line_count
        self.status.path_length_m = float(result.path_length_m)
        self.status.errors = [str(e) for e in result.errors]
        if not result.ok:
            return self._fail(f"{len(result.errors)} error(s) in {path}; nothing was run")
        if result.move_count == 0:
            return self._fail(f"{path} holds no moves; nothing to run")
        self.get_logger().info(f"job {job_id}: {path} valid, {result.move_count} moves, "
                               f"{result.path_length_m:.3f} m")
        moves = ingest.iter_moves(path, self.machine, self._options())
        self.points = ProgramPoints.from_check(result.pauses, result.feed_overrides, os.path.basename(path),
                                               self.values["optional_stop"])
        return self._loaded(moves, start)

    def load_points(self, positions: np.ndarray, source: str) -> JobStatus:
        if busy := self._busy():
            return self._refuse(busy)
        self.status = JobStatus(job_id=f"path-{int(time.time())}", source=source,
                                feed_override=self.status.feed_override)
        self.points = None
        try:
            moves = ingest.moves_from_points(positions, self.values["path_feed_m_s"], self.machine,
                                             self._options())
        except ingest.JobError as error:
            self.status.errors = [str(e) for e in error.errors]
            return self._fail(f"{len(error.errors)} error(s) in {source}; nothing was run")
        self.status.path_length_m = float(sum(float(np.sum(b.xyz_length())) for b in moves))
        return self._loaded(iter(moves), start=True)

    def _loaded(self, moves, start: bool) -> JobStatus:
        self.status.state = JobStatus.LOADED
        self.pending_moves = moves
        self.stream = None
        if start:
            self._start()
        self._publish_status()
        return self.status

    def _start(self) -> None:
        self.stream = chunks(self.pending_moves, self.values["chunk_segments"], self.points)
        self.next_chunk, self.held_back = None, None
        self.sent_sequence = -1
        self.acked_sequence = -1
        self.unacked = []
        self.status.state = JobStatus.RUNNING

    def _refuse(self, reason: str) -> JobStatus:
        refused = JobStatus(state=JobStatus.FAILED, reason=reason)
        self.get_logger().warning(f"load refused: {reason}")
        return refused

    def _fail(self, reason: str, fault: str = "") -> JobStatus:
        self.status.state = JobStatus.FAILED
        self.status.reason = reason
        self.status.fault = fault or self.status.fault
        self.stream = None
        self.get_logger().error(f"job {self.status.job_id} failed: {reason}")
        for error in self.status.errors[:20]:
            self.get_logger().error(f"  {error}")
        self._publish_status()
        return self.status

    # --- ROS callbacks ---------------------------------------------------------------------
    def _on_load_job(self, request, response):
        status = self.load_file(request.path, request.start)
        response.accepted = status.state in (JobStatus.LOADED, JobStatus.RUNNING)
        response.job_id = status.job_id if response.accepted else ""
        response.message = status.reason or f"job {status.job_id} {'running' if request.start else 'loaded'}"
        response.errors = list(status.errors)
        return response

    def _on_path(self, message: Path) -> None:
        positions = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                              for p in message.poses])
        self.load_points(positions, source="/job/path")

    def _on_planner_status(self, message: PlannerStatus) -> None:
        if self.status.state not in job_states.ACTIVE:
            return
        if message.job_id != self.status.job_id:
            if self.unacked and self.unacked[0].sequence == 0:
                self.planner_elsewhere_at = time.monotonic()
            return
        now = time.monotonic()
        if not self.liveness.watching(PLANNER):
            self.liveness.watch(PLANNER, self.values["planner_deadline_s"], now)
        self.liveness.heard(PLANNER, now)
        if message.last_trajectory_sequence > self.acked_sequence:
            self.acked_sequence = message.last_trajectory_sequence
            self.unacked = [m for m in self.unacked if m.sequence > self.acked_sequence]
            self.progress_at = now
        self.status.current_line = message.executing_line
        if self.status.total_lines:
            self.status.progress = min(1.0, message.executing_line / self.status.total_lines)
        if message.error:
            self._fail(f"planner: {message.error}", fault=message.planner or "planner")
        elif self._at_pause_point(message):
            self.status.state = job_states.next_state(self.status.state, "pause")
            self.status.reason = self.held_back.reason
            self.get_logger().warning(f"job {self.status.job_id} paused: {self.status.reason}; ~/resume goes on")
            self._publish_status()
        elif message.job_finished and self.status.state == JobStatus.STOPPING:
            self._end_stop()
        elif message.job_finished and self.status.state == JobStatus.RUNNING:
            self.status.state = job_states.next_state(self.status.state, "finished")
            self.status.progress = 1.0
            self.get_logger().info(f"job {self.status.job_id} done")
            self._publish_status()

    def _at_pause_point(self, message: PlannerStatus) -> bool:
        """The machine rests at the held-back pause point: the planner has taken in its chunk,
        planned all of it and executed every setpoint it sent."""
        return (self.held_back is not None and self.status.state == JobStatus.RUNNING
                and message.last_trajectory_sequence >= self.sent_sequence and message.buffered_segments == 0
                and message.setpoint_chunks > 0 and message.executed_time_s >= message.planned_time_s)

    def _on_motor_fault(self, message: DiagnosticStatus) -> None:
        """A driver bridge's fault (level ERROR) stops the job it hit, or the active job when it
        hit none yet: that motor cannot follow. The faulted driver holds by itself; the planner
        halts the others on the path (STOPPING), then the job is FAILED."""
        if message.level != DiagnosticStatus.ERROR or self.status.state not in job_states.ACTIVE:
            return
        job_id = next((item.value for item in message.values if item.key == "job_id"), "")
        if job_id not in ("", self.status.job_id):
            return
        if message.name == PLANNER:   # the planner exited (the run layer says so): as its silence
            self._fail(f"{message.message}: it cannot halt on the path; the drivers halt", fault=PLANNER)
        else:
            subject = f"motor {message.name}" if message.name in self.machine.actuator_names else message.name
            self.stop_job("fault", f"{subject}: {message.message}", fault=message.name)

    def _on_emergency_stop(self, message: Bool) -> None:
        self.emergency_stop = bool(message.data)
        if self.emergency_stop and self.status.state in job_states.ACTIVE + (JobStatus.LOADED,):
            self._fail("emergency stop", fault="emergency_stop")

    # --- job control ---------------------------------------------------------------------
    def _job_request(self, event: str):
        def serve(_request, response):
            response.success, response.message = self.control(event)
            return response
        return serve

    def control(self, event: str) -> tuple[bool, str]:
        """An operator's pause, resume or cancel: (accepted, what happened or why not)."""
        if event == "cancel":
            return self.stop_job("cancel", "cancelled by the operator")
        try:
            self.status.state = job_states.next_state(self.status.state, event)
        except job_states.TransitionError as error:
            return False, str(error)
        if event == "pause":
            self.status.reason = "paused by the operator"
        elif event == "resume":
            if self.held_back is not None and self.status.reason == self.held_back.reason:
                self.held_back = None    # past the pause point: the rest of the path goes out
            self.status.reason = ""
        self.get_logger().info(f"job {self.status.job_id}: {event}")
        self._publish_status()
        return True, f"job {self.status.job_id} {job_states.NAMES[self.status.state]}"

    def stop_job(self, cause: str, reason: str, fault: str = "") -> tuple[bool, str]:
        """Halt the job on its path (cause 'cancel' or 'fault'); it ends once the planner has
        brought the machine to rest. A job that never started ends at once."""
        try:
            state = job_states.next_state(self.status.state, cause)
        except job_states.TransitionError as error:
            return False, str(error)
        if self.status.state != JobStatus.STOPPING:
            self.stop_cause, self.stopping_since = cause, time.monotonic()
            self.status.reason, self.status.fault = reason, fault
        self.status.state = state
        self.stream = None
        self.get_logger().warning(f"job {self.status.job_id}: {reason}")
        if state != JobStatus.STOPPING:
            self._publish_status()
            return True, f"job {self.status.job_id} {job_states.NAMES[state]}"
        self._publish_status()
        return True, f"job {self.status.job_id} stopping on its path"

    def _end_stop(self) -> None:
        self.status.state = job_states.stopped_state(self.stop_cause)
        self.get_logger().warning(f"job {self.status.job_id} {job_states.NAMES[self.status.state]}: "
                                  f"{self.status.reason}")
        self._publish_status()

    def _on_feed_override(self, request, response):
        factor = float(request.factor)
        if not 0.0 <= factor <= 2.0:
            response.accepted, response.message = False, f"factor must be within [0, 2], got {factor!r}"
            return response
        self.status.feed_override = factor
        self._publish_status()
        response.accepted, response.message = True, f"feed override {factor * 100:.0f}%"
        return response

    # --- streaming -------------------------------------------------------------------------
    def _pump(self) -> None:
        if self.stream is not None:
            self._send_window()
        self._resend_unacked()
        self._watch_planner()
        if (self.status.state == JobStatus.STOPPING
                and time.monotonic() - self.stopping_since > self.values["stop_timeout_s"]):
            self._fail(f"{self.status.reason}; the planner did not confirm the stop within "
                       f"{self.values['stop_timeout_s']} s", fault=self.status.fault or "planner")
        now = time.monotonic()
        if now - self.last_status_time >= self.values["status_period_s"]:
            self._publish_status()

    def _resend_unacked(self) -> None:
        now = time.monotonic()
        if not self.unacked or self.status.state not in job_states.ACTIVE:
            return
        missed_start = self.planner_elsewhere_at - self.progress_at >= START_RESEND_S
        if not missed_start and now - self.progress_at < self.values["resend_s"]:
            return
        why = ("the planner reports on another job" if missed_start else
               f"the planner has not acknowledged chunk {self.unacked[0].sequence} within {self.values['resend_s']:g} s")
        self.get_logger().warning(f"job {self.status.job_id}: {why}: sending {len(self.unacked)} chunk(s) again")
        for message in self.unacked:
            self.trajectory_publisher.publish(message)
        self.progress_at = now

    def _watch_planner(self) -> None:
        """The planner, once it has reported on the active job, must go on reporting."""
        now = time.monotonic()
        stalled = now - self.last_watch_s > WATCH_STALL_S
        self.last_watch_s = now
        if self.status.state not in job_states.ACTIVE:
            self.liveness.forget(PLANNER)
            return
        if stalled:
            return   # this node was not looking: the planner's reports may still be queued
        for miss in self.liveness.check(now):
            self._fail(f"{miss.name} silent for {miss.silent_s * 1e3:.0f} ms (deadline "
                       f"{miss.deadline_s * 1e3:.0f} ms): it cannot halt on the path; the drivers halt",
                       fault=PLANNER)

    def _send_window(self) -> None:
        if self.trajectory_publisher.get_subscription_count() == 0:
            return  # nobody listens yet: a chunk sent now would be lost (volatile QoS)
        while self.held_back is None and self.sent_sequence < self.acked_sequence + self.values["window_chunks"]:
            if self.next_chunk is None:
                try:
                    self.next_chunk = next(self.stream)
                except StopIteration:
                    self.stream = None
                    return
                except ingest.JobError as error:  # validated already; only a file changed under us
                    self.status.errors = [str(e) for e in error.errors]
                    self._fail("the job file changed while running")
                    return
            chunk = self.next_chunk
            if chunk.feed_override is not None and not self._apply_program_override(chunk.feed_override):
                return
            self.next_chunk = None
            message = to_message(chunk.moves, self.status.job_id, chunk.sequence, chunk.end_of_job,
                                 self.machine.axis_names)
            message.header.stamp = self.get_clock().now().to_msg()
            self.trajectory_publisher.publish(message)
            if not self.unacked:
                self.progress_at = time.monotonic()
            self.unacked.append(message)
            self.sent_sequence = chunk.sequence
            if chunk.end_of_job:
                self.stream = None
                return
            if chunk.pause is not None:
                self.held_back = chunk.pause   # the path after it waits for the pause and the resume

    def _apply_program_override(self, factor: float) -> bool:
        """An M220 factor becomes the job's feed override once the planner has taken in every
        chunk before it (so none of those is planned with it); the status goes out now, the chunk
        it applies to on the next pump (the planner then has it). True once applied."""
        if abs(self.status.feed_override - factor) < 1e-6:
            return True
        if self.acked_sequence < self.sent_sequence:
            return False
        self.status.feed_override = factor
        self.get_logger().info(f"job {self.status.job_id}: M220 feed override {factor * 100:.0f}%")
        self._publish_status()
        return False

    def _publish_status(self) -> None:
        self.last_status_time = time.monotonic()
        self.status.header.stamp = self.get_clock().now().to_msg()
        self.status_publisher.publish(self.status)
        failed = self.status.state == JobStatus.FAILED
        self.diagnostics.publish(ERROR if failed else OK, self.status.reason or "ok", {
            "state_name": job_states.NAMES[self.status.state], "fault": self.status.fault,
            "job_id": self.status.job_id, "state": self.status.state,
            "sent_sequence": self.sent_sequence, "acked_sequence": self.acked_sequence,
            "progress": float(self.status.progress)})


def main(args=None) -> int:
    return run(GcodeIngestNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
