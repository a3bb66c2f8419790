"""The live part of `motion-control run`: an rclpy node that starts the graph, waits until every
node is connected and every driver bridge reports its driver ready, loads the job through
~/load_job, follows /job/status to the end, and stops the graph (SIGINT, last started first)."""
from __future__ import annotations

import time
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from motion_control_msgs.msg import JobStatus
from motion_control_msgs.srv import LoadJob

from motion_control.graph import RunningGraph
from motion_control.ros import qos
from motion_control.run_drivers import bridge_names

READY_TIMEOUT_S = 120.0   # the simulated machine compiles its loops first (tens of seconds, once)
RESPONSE_MATCH_S = 1.0


@dataclass
class Outcome:
    done: bool
    message: str
    job_id: str = ""
    wall_time_s: float = 0.0
    exit_codes: dict | None = None


class RunSession:
    def __init__(self, graph: RunningGraph):
        self.graph = graph
        self.status: JobStatus | None = None
        self.bridge_states: dict[str, str] = {}   # driver_bridge node -> its diagnostics message

    def __enter__(self):
        rclpy.init()
        self.node = rclpy.create_node("motion_control_run")
        self.node.create_subscription(JobStatus, "/job/status", self._on_status, qos.LATCHED)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, qos.MATCHING_DEPTH)
        return self

    def __exit__(self, *exc):
        self.graph.stop()
        self.node.destroy_node()
        rclpy.try_shutdown()
        return False

    def _on_status(self, message: JobStatus) -> None:
        self.status = message

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            self.bridge_states[status.name] = status.message

    def _spin_until(self, condition, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            crashed = [(name, code) for name, code in self.graph.exited()]
            if crashed:
                name, code = crashed[0]
                raise RuntimeError(f"node {name} exited with code {code}:\n{self.graph.log_tail(name)}")
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return False

    def _connected(self, expected_nodes: set[str], bridges: set[str]) -> bool:
        names = set(self.node.get_node_names())
        if not expected_nodes <= names:
            return False
        # The recorder, the planner and every bridge must be listening before the first chunk
        # goes out, and every bridge's driver must be ready to take it.
        return (self.node.count_subscribers("/job/trajectory") >= 2
                and self.node.count_subscribers("/planner/setpoints") >= 1 + len(bridges)
                and all(self.bridge_states.get(name) == "ready" for name in bridges))

    def _not_ready(self, bridges: set[str]) -> str:
        waiting = sorted(f"{name} ({self.bridge_states.get(name, 'silent')})" for name in bridges
                         if self.bridge_states.get(name) != "ready")
        return f"; drivers not ready: {', '.join(waiting)}" if waiting else ""

    def execute(self, specs, job_path: str, timeout_s: float) -> Outcome:
        started = time.monotonic()
        try:
            for spec in specs:
                self.graph.start(spec)
            expected, bridges = {spec.name for spec in specs}, bridge_names(specs)
            if not self._spin_until(lambda: self._connected(expected, bridges), READY_TIMEOUT_S):
                return Outcome(False, f"the graph did not connect within {READY_TIMEOUT_S:.0f} s"
                               f"{self._not_ready(bridges)}")
            job_id = self._load(job_path)
            print(f"job {job_id} running")
            finished = self._spin_until(lambda: self._ended(job_id), timeout_s)
        except RuntimeError as error:
            return Outcome(False, str(error), wall_time_s=time.monotonic() - started)
        wall = time.monotonic() - started
        self._spin_until(lambda: False, 1.0)  # let the recorder take the last messages
        codes = self.graph.stop()
        if not finished:
            return Outcome(False, f"job {job_id} did not finish within {timeout_s:.0f} s", job_id, wall, codes)
        if self.status.state == JobStatus.FAILED:
            return Outcome(False, f"job {job_id} failed: {self.status.reason}", job_id, wall, codes)
        return Outcome(True, f"job {job_id} done", job_id, wall, codes)

    def _load(self, job_path: str) -> str:
        client = self.node.create_client(LoadJob, "/gcode_ingest/load_job")
        if not self._spin_until(client.service_is_ready, READY_TIMEOUT_S):
            raise RuntimeError("gcode_ingest's load_job service did not appear")
        # Ready means the request topic matched; the response topic may match a moment later,
        # and a response sent before that is lost (a DDS discovery race). Give it that moment.
        self._spin_until(lambda: False, RESPONSE_MATCH_S)
        future = client.call_async(LoadJob.Request(path=job_path, start=True))
        self._spin_until(future.done, READY_TIMEOUT_S)
        response = future.result()
        if response is None or not response.accepted:
            errors = "\n".join(response.errors) if response else ""
            raise RuntimeError(f"job refused: {response.message if response else 'no answer'}\n{errors}")
        return response.job_id

    def _ended(self, job_id: str) -> bool:
        status = self.status
        return (status is not None and status.job_id == job_id
                and status.state in (JobStatus.DONE, JobStatus.FAILED))
