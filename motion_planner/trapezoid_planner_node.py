"""trapezoid_planner: TargetTrajectory chunks in, SetpointChunks out, each published `lead_s`
before its first sample is due; PlannerStatus every cycle (flow control for the ingest, progress,
completion). The classic baseline: junction deviation + look-ahead over per-axis limits.

Subscribes /job/trajectory and /job/status (a job that failed elsewhere is no longer streamed);
publishes /planner/setpoints, /planner/status, /diagnostics.
"""
from __future__ import annotations

import time

from motion_control_msgs.msg import JobStatus, ModelParams, PlannerStatus, SetpointChunk, TargetTrajectory
from rclpy.duration import Duration
from rclpy.node import Node

from machine_models.config import load_machine, machine_problem
from motion_control.ros import qos
from motion_control.ros.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher
from motion_control.ros.model_messages import nominal_model_message
from motion_control.ros.parameters import ParamSpec, above, at_least, declare
from motion_control.ros.spin import run
from motion_planner.setpoint_schedule import SetpointSchedule
from motion_planner.trajectory_messages import from_message
from motion_planner.trapezoid import PlannerSettings, SetpointSampler, TrapezoidPlanner

SPECS = [
    ParamSpec("machine", "corexy_printer", "machine name (config/machines) or machine YAML path"),
    ParamSpec("sample_interval_s", 0.001, "setpoint sample interval, s", above(0.0)),
    ParamSpec("chunk_duration_s", 0.05, "time covered by one SetpointChunk, s", above(0.0)),
    ParamSpec("lead_s", 0.3, "publish a chunk this long before its first sample is due, s", above(0.0)),
    ParamSpec("buffer_blocks", 64, "look-ahead buffer, blocks", at_least(2)),
    ParamSpec("status_period_s", 0.1, "PlannerStatus and diagnostics period, s", above(0.0)),
]


def _check(values: dict) -> str | None:
    problem = machine_problem(values["machine"])
    if problem:
        return problem
    if values["chunk_duration_s"] < values["sample_interval_s"]:
        return "chunk_duration_s: must be at least one sample_interval_s"
    if values["lead_s"] < 2 * values["chunk_duration_s"]:
        return "lead_s: must be at least two chunk_duration_s, or chunks arrive late"
    return None


class TrapezoidPlannerNode(Node):
    planner_name = "trapezoid"

    def __init__(self):
        super().__init__("trapezoid_planner")
        self.values = declare(self, SPECS, extra_check=_check)
        self.machine = load_machine(self.values["machine"])
        self.setpoint_publisher = self.create_publisher(SetpointChunk, "/planner/setpoints", qos.SETPOINTS)
        self.status_publisher = self.create_publisher(PlannerStatus, "/planner/status", qos.STATUS)
        self.create_subscription(TargetTrajectory, "/job/trajectory", self._on_trajectory, qos.TRAJECTORY)
        self.create_subscription(JobStatus, "/job/status", self._on_job_status, qos.LATCHED)
        self.diagnostics = DiagnosticsPublisher(self)
        # The model the limits were derived from, latched on the exchange topic (and so recorded).
        self.model_publisher = self.create_publisher(ModelParams, "/model/params", qos.LATCHED)
        model = nominal_model_message(self.machine)
        model.header.stamp = self.get_clock().now().to_msg()
        self.model_publisher.publish(model)
        self.job_id = ""
        self.schedule = None
        self.job_start = None     # ROS time of job time 0
        self.error = ""
        self.solve_time_s = 0.0
        self.last_lead_s = 0.0
        self.last_status = 0.0
        self.create_timer(0.01, self._cycle)

    def _new_schedule(self) -> SetpointSchedule:
        interval = self.values["sample_interval_s"]
        planner = TrapezoidPlanner(self.machine, PlannerSettings(buffer_size=self.values["buffer_blocks"]))
        sampler = SetpointSampler(self.machine, interval)
        return SetpointSchedule(planner, sampler, max(1, round(self.values["chunk_duration_s"] / interval)))

    def _on_trajectory(self, message: TargetTrajectory) -> None:
        if message.job_id != self.job_id:
            if message.sequence != 0:
                return  # the tail of a job that was abandoned
            self.job_id, self.error = message.job_id, ""
            self.schedule, self.job_start = self._new_schedule(), None
            self.get_logger().info(f"job {self.job_id}: planning")
        if self.error or self.schedule is None:
            return
        try:
            self.schedule.offer(message.sequence, from_message(message), message.end_of_job)
        except ValueError as error:
            self._fail(str(error))

    def _on_job_status(self, message: JobStatus) -> None:
        """A job that failed elsewhere (a motor fault) is not streamed any further."""
        if message.state == JobStatus.FAILED and message.job_id == self.job_id and self.schedule is not None:
            self.get_logger().warning(f"job {self.job_id} failed ({message.reason}): no more setpoints for it")
            self.schedule, self.job_start = None, None

    def _fail(self, reason: str) -> None:
        self.error = reason
        self.get_logger().error(f"job {self.job_id}: {reason}")
        self._publish_status()

    def _cycle(self) -> None:
        if self.schedule is not None and not self.error:
            started = time.perf_counter()
            try:
                self.schedule.plan()
                self._release_due_chunks()
            except Exception as error:  # a planner bug must fail the job loudly, not hang it
                self._fail(f"{type(error).__name__}: {error}")
            self.solve_time_s = time.perf_counter() - started
        if time.monotonic() - self.last_status >= self.values["status_period_s"]:
            self._publish_status()

    def _job_time(self) -> float:
        return (self.get_clock().now() - self.job_start).nanoseconds * 1e-9

    def _release_due_chunks(self) -> None:
        lead = self.values["lead_s"]
        while True:
            if self.job_start is None:
                if not self.schedule.ready:
                    return
                self.job_start = self.get_clock().now() + Duration(seconds=lead)
            job_time = self._job_time()
            chunk = self.schedule.next_chunk(job_time, lead)
            if chunk is None:
                return
            self.last_lead_s = chunk.start_time_s - job_time
            self.setpoint_publisher.publish(self._message(chunk))

    def _message(self, chunk) -> SetpointChunk:
        message = SetpointChunk(job_id=self.job_id, sequence=self.schedule.progress.published_chunks - 1,
                                sample_interval_s=self.values["sample_interval_s"],
                                end_of_job=chunk.end_of_job)
        message.header.stamp = self.get_clock().now().to_msg()
        message.start_time = (self.job_start + Duration(seconds=chunk.start_time_s)).to_msg()
        message.actuator_names = list(self.machine.actuator_names)
        message.positions = chunk.positions.ravel().tolist()
        message.velocities = chunk.velocities.ravel().tolist()
        message.accelerations = chunk.accelerations.ravel().tolist()
        message.source_line = chunk.line.astype("uint32").tolist()
        return message

    def _publish_status(self) -> None:
        self.last_status = time.monotonic()
        status = PlannerStatus(planner=self.planner_name, job_id=self.job_id, error=self.error,
                               solve_time_s=self.solve_time_s, lead_s=self.last_lead_s)
        status.header.stamp = self.get_clock().now().to_msg()
        if self.schedule is not None:
            progress = self.schedule.progress
            planner = self.schedule.planner
            status.last_trajectory_sequence = progress.last_sequence
            status.setpoint_chunks = progress.published_chunks
            status.planned_time_s = progress.planned_time_s
            status.buffered_segments = planner.pending
            status.horizon_fill = planner.pending / planner.buffer_size
            status.underruns = progress.underruns
            if self.job_start is not None:
                executed = max(0.0, self._job_time())
                status.executed_time_s = min(executed, progress.planned_time_s)
                status.executing_line = self.schedule.line_at(status.executed_time_s)
                status.job_finished = progress.end_time_s is not None and executed >= progress.end_time_s
        else:
            status.last_trajectory_sequence = -1
        self.status_publisher.publish(status)
        level = ERROR if self.error else (WARN if status.underruns else OK)
        self.diagnostics.publish(level, self.error or "ok", {
            "job_id": self.job_id, "setpoint_chunks": status.setpoint_chunks,
            "planned_time_s": status.planned_time_s, "lead_s": status.lead_s,
            "solve_time_s": status.solve_time_s, "underruns": status.underruns})


def main(args=None) -> int:
    return run(TrapezoidPlannerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
