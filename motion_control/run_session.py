"""The live part of `motion-control run`: an rclpy node that starts the graph (every node at
once), waits until every node is connected and every driver bridge reports its driver ready,
loads the job through ~/load_job, follows /job/status to the end, and stops the graph (SIGINT,
last started first).

Interrupts (SIGINT, SIGTERM, counted by run_job.Interrupts): the first halts the job on its
path (the ingest's cancel) and lets the stop end, then the run is summarised; the second is an
emergency stop (/emergency_stop) and the run ends at once. A crashed recorder is restarted into the next
bag folder (bag.1, bag.2, ...) unless recorder_fatal; any other node that exits ends the run.

The refit run (run_refit.py) runs several passes in one session: new_pass() swaps in the next
pass's graph, side graphs (model_fitter) live across passes, start_refit() asks model_fitter
for a refit and wait_refit() waits for its outcome.
"""
from __future__ import annotations

import copy
import sys
import time
from dataclasses import dataclass, field

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from motion_control_msgs.msg import JobStatus, ModelParams
from motion_control_msgs.srv import LoadJob
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from motion_control.graph import BRIDGE_NODE_PREFIX, NodeSpec, RunningGraph
from motion_control.ros import qos
from motion_control.run_drivers import bridge_names

READY_TIMEOUT_S = 120.0   # the simulated machine compiles its loops first (tens of seconds, once)
RESPONSE_MATCH_S = 1.0
HALT_TIMEOUT_S = 5.0      # a halt on the path the ingest has not confirmed by then: stop the graph anyway
SETTLE_S = 1.0            # after the end, for the recorder to take the last messages
RECORDER = "bag_recorder"
ACTIVE_STATES = (JobStatus.RUNNING, JobStatus.PAUSED, JobStatus.STOPPING)
RECORDER_RESTARTS = 5


class Interrupted(Exception):
    """Raised out of a wait when a new interrupt arrives."""


class NodeFailed(RuntimeError):
    pass


@dataclass
class Outcome:
    done: bool
    message: str
    job_id: str = ""
    wall_time_s: float = 0.0
    exit_codes: dict | None = None
    interrupted: bool = False
    emergency: bool = False
    failed_at_ns: int | None = None          # ROS time the job FAILED (its setpoints after it are stale)
    bags: list[str] = field(default_factory=list)
    crashed_bags: list[str] = field(default_factory=list)   # cut short: to recover
    ready_ns: int | None = None      # wall time every node was connected and ready (start-up's parts)
    loaded_ns: int | None = None     # wall time the ingest accepted the job


@dataclass
class RefitOutcome:
    """What model_fitter said of one requested refit."""
    published: bool
    version: int            # the newest model version model_fitter knows (the published one)
    message: str
    values: dict


class RunSession:
    def __init__(self, graph: RunningGraph, interrupts, recorder_fatal: bool = False):
        self.graph = graph
        self.side_graphs: list[RunningGraph] = []   # nodes that outlive a pass (model_fitter)
        self.interrupts = interrupts
        self.recorder_fatal = recorder_fatal
        self.refit_outcome: DiagnosticStatus | None = None
        self.exit_seen = None     # guard condition, set on entering the session
        self.model_versions: set[int] = set()
        self._reset_pass()

    def _reset_pass(self) -> None:
        self.status: JobStatus | None = None
        self.bridge_states: dict[str, str] = {}   # driver_bridge node -> its diagnostics message
        self.node_values: dict[str, dict] = {}    # node -> its latest diagnostics values
        self.seen_interrupts = 0
        self.bags: list[str] = []
        self.crashed_bags: list[str] = []
        self.recorder: NodeSpec | None = None
        self.reported_failure = False
        self.node_lost: float | None = None   # when a node exited while the job was active
        self.ready_ns: int | None = None
        self.loaded_ns: int | None = None
        self.load_ready_at: float | None = None   # when this pass first saw the ingest's load_job service

    def __enter__(self):
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("motion_control_run")
        self.node.create_subscription(JobStatus, "/job/status", self._on_status, qos.LATCHED)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, qos.MATCHING_DEPTH)
        self.fault_publisher = self.node.create_publisher(DiagnosticStatus, "/motors/faults", qos.STATUS)
        self.node.create_subscription(DiagnosticStatus, "/model_fitter/outcome", self._on_refit_outcome, qos.LATCHED)
        self.node.create_subscription(ModelParams, "/model/params",
                                      lambda m: self.model_versions.add(int(m.version)), qos.LATCHED)
        # A node's exit wakes the spin at once (the supervision pass runs then), instead of
        # waiting out spin_once's timeout: an exit is reported as a fault within milliseconds.
        self.exit_seen = self.node.create_guard_condition(lambda: None)
        # Made before the graph starts, so that their discovery overlaps the nodes' start-up
        # instead of delaying a load, a halt or an emergency stop.
        self.load_client = self.node.create_client(LoadJob, "/gcode_ingest/load_job")
        self.cancel_client = self.node.create_client(Trigger, "/gcode_ingest/cancel")
        self.estop_publisher = self.node.create_publisher(Bool, "/emergency_stop", qos.LATCHED)
        self.interrupts.wake = self._wake
        self._supervised(self.graph)
        return self

    def _supervised(self, graph: RunningGraph) -> RunningGraph:
        graph.on_exit = self._wake
        return graph

    def _wake(self) -> None:
        guard = self.exit_seen      # read once: __exit__ clears it before the node goes
        if guard is not None:
            guard.trigger()

    def __exit__(self, *exc):
        self.exit_seen = None     # the watchers of the nodes stopped below have nobody to wake
        self.graph.stop()
        for graph in self.side_graphs:
            graph.stop()
        self.node.destroy_node()
        rclpy.try_shutdown()
        return False

    def _on_status(self, message: JobStatus) -> None:
        self.status = message
        if message.state == JobStatus.FAILED and not self.reported_failure:
            # Said the moment it is known, not after the graph's shutdown.
            self.reported_failure = True
            print(f"job {message.job_id} FAILED: {message.reason}", file=sys.stderr, flush=True)

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            self.bridge_states[status.name] = status.message
            self.node_values[status.name] = {item.key: item.value for item in status.values}

    def _spin_until(self, condition, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.interrupts.count > self.seen_interrupts:
                self.seen_interrupts = self.interrupts.count
                raise Interrupted()
            if condition():
                return True
            self._supervise()
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return False

    def _on_refit_outcome(self, message: DiagnosticStatus) -> None:
        self.refit_outcome = message

    def new_pass(self, graph: RunningGraph) -> None:
        """The next pass runs on graph (the last pass's is stopped); side graphs stay."""
        self.graph = self._supervised(graph)
        self._reset_pass()

    def start_side_node(self, spec: NodeSpec, graph: RunningGraph, service: str, timeout_s: float) -> None:
        """Start a node that outlives the passes and wait until it offers service."""
        self.side_graphs.append(self._supervised(graph))
        graph.start(spec)
        client = self.node.create_client(Trigger, service)
        if not self._spin_until(client.service_is_ready, timeout_s):
            raise NodeFailed(f"{spec.name}: its service {service} did not appear within {timeout_s:.0f} s")

    def start_refit(self) -> int:
        """Ask model_fitter for a refit of its window (it fits in its own worker thread); returns
        the number of the last refit before it, for wait_refit."""
        seen = self._refit_number()
        client = self.node.create_client(Trigger, "/model_fitter/refit")
        if not self._spin_until(client.service_is_ready, RESPONSE_MATCH_S * 5):
            raise NodeFailed("model_fitter's refit service is gone")
        self._spin_until(lambda: False, RESPONSE_MATCH_S)    # the response topic's match (see _load)
        future = client.call_async(Trigger.Request())
        self._spin_until(future.done, READY_TIMEOUT_S)
        answer = future.result()
        if answer is None or not answer.success:
            raise NodeFailed(f"model_fitter refused the refit: {answer.message if answer else 'no answer'}")
        return seen

    def wait_refit(self, seen: int, timeout_s: float) -> RefitOutcome:
        """The outcome of the refit after number seen (and, when it published, the model seen
        on /model/params)."""
        if not self._spin_until(lambda: self._refit_number() > seen, timeout_s):
            raise NodeFailed(f"model_fitter's refit did not end within {timeout_s:.0f} s")
        values = {item.key: item.value for item in self.refit_outcome.values}
        published, version = values.get("published") == "true", int(values.get("version", 0))
        if published:
            self._spin_until(lambda: version in self.model_versions, RESPONSE_MATCH_S * 5)
        return RefitOutcome(published, version, self.refit_outcome.message, values)

    def _refit_number(self) -> int:
        if self.refit_outcome is None:
            return 0
        values = {item.key: item.value for item in self.refit_outcome.values}
        return int(values.get("refit", 0))

    def _supervise(self) -> None:
        for graph in self.side_graphs:
            for name, code in graph.exited():
                print(f"node {name} exited with code {code}: stopping the run", file=sys.stderr, flush=True)
                raise NodeFailed(f"node {name} exited with code {code}:\n{graph.log_tail(name)}")
        for name, code in self.graph.exited():
            if name == RECORDER and not self.recorder_fatal and len(self.bags) <= RECORDER_RESTARTS:
                self._restart_recorder(code)
            elif self._stop_under_way(name, code):
                continue
            else:
                print(f"node {name} exited with code {code}: stopping the run", file=sys.stderr, flush=True)
                raise NodeFailed(f"node {name} exited with code {code}:\n{self.graph.log_tail(name)}")

    def _stop_under_way(self, name: str, code: int) -> bool:
        """A node died while a job is active: the others notice (liveness) and stop it on its
        path; stopping the graph at once would cut that stop (and its recording) short. So the
        run waits until the job has ended, at most HALT_TIMEOUT_S."""
        now = time.monotonic()
        if self.node_lost is None:
            active = self.status is not None and self.status.state in ACTIVE_STATES
            if not active:
                return False
            self.node_lost = now
            self._report_exit(name, code)
            print(f"node {name} exited with code {code}: waiting for the job to stop on its path",
                  file=sys.stderr, flush=True)
        active = self.status is not None and self.status.state in ACTIVE_STATES
        return active and now - self.node_lost < HALT_TIMEOUT_S

    def _report_exit(self, name: str, code: int) -> None:
        """A node that exits is a fault the moment run sees it (within one supervision pass),
        not only when the others' liveness deadlines run out: the ingest fails the job and the
        planner halts it on its path. A silent node (stopped, not exited) is left to those deadlines."""
        subject = self._fault_subject(name)
        fault = DiagnosticStatus(level=DiagnosticStatus.ERROR, name=subject, hardware_id=name,
                                 message=f"{name} exited with code {code}")
        fault.values = [KeyValue(key="job_id", value=self.status.job_id), KeyValue(key="node", value="run")]
        self.fault_publisher.publish(fault)

    def _fault_subject(self, name: str) -> str:
        """Who a node's exit fault names, as the others' own faults do: a bridge's motor, the
        planner (whichever runs: the ingest fails the job at once), else the node (the planner
        halts on the path when that is the ingest)."""
        executable = next((spec.executable for spec, _ in self.graph.processes if spec.name == name), "")
        if name.startswith(BRIDGE_NODE_PREFIX):
            return name[len(BRIDGE_NODE_PREFIX):]
        return "planner" if executable.endswith("_planner") else name

    def _restart_recorder(self, code: int) -> None:
        """The job goes on; the recording goes on in the next folder beside the first."""
        self.crashed_bags.append(self.bags[-1])
        self.graph.forget(RECORDER)
        spec = copy.deepcopy(self.recorder)
        first = self.bags[0]
        spec.parameters["output"] = f"{first}.{len(self.bags)}"
        self.bags.append(spec.parameters["output"])
        print(f"{RECORDER} exited with code {code}: recording goes on in {spec.parameters['output']}",
              file=sys.stderr, flush=True)
        self.graph.start(spec, log_name=f"{RECORDER}.{len(self.bags) - 1}")

    def _connected(self, expected_nodes: set[str], bridges: set[str], planners: set[str]) -> bool:
        if self.load_ready_at is None and self.load_client.service_is_ready():
            self.load_ready_at = time.monotonic()
        names = set(self.node.get_node_names())
        if not expected_nodes <= names:
            return False
        # The recorder, the planner and every bridge must be listening before the first chunk
        # goes out, every bridge's driver must be ready to take it, and the planner warmed up
        # (the optimizer compiles its solver first), so the job's clock starts with the motion.
        # Listening is judged by each endpoint's own matched count (its diagnostics), not by the
        # graph's view: a bridge listed as subscribed had, at times, not matched the planner's
        # writer yet and lost the job's first chunks.
        return (self.node.count_subscribers("/job/trajectory") >= 2
                and all(self.bridge_states.get(name) == "ready" for name in bridges | planners)
                and all(self._matched(name, "setpoint_writers", 1) for name in bridges)
                and all(self._matched(name, "setpoint_readers", len(bridges) + (self.recorder is not None)) and
                        self._matched(name, "trajectory_writers", 1) for name in planners))

    def _matched(self, node: str, key: str, at_least: int) -> bool:
        """Whether a node's diagnostics report at least at_least matched endpoints under key."""
        return int(self.node_values.get(node, {}).get(key, -1)) >= at_least

    def _not_ready(self, bridges: set[str]) -> str:
        waiting = sorted(f"{name} ({self.bridge_states.get(name, 'silent')})" for name in bridges
                         if self.bridge_states.get(name) != "ready")
        return f"; not ready: {', '.join(waiting)}" if waiting else ""

    def execute(self, specs: list[NodeSpec], job_path: str, timeout_s: float, before_load=None) -> Outcome:
        """Start the graph, run the job, stop the graph. before_load: called once the graph is
        connected, before the job is loaded (the refit run waits there for its refit)."""
        started = time.monotonic()
        job_id = ""
        self.recorder = next((spec for spec in specs if spec.name == RECORDER), None)
        if self.recorder is not None:
            self.bags.append(self.recorder.parameters["output"])
        try:
            for spec in specs:          # all at once: they find each other over DDS
                self.graph.start(spec)
            expected, bridges = {spec.name for spec in specs}, bridge_names(specs)
            planners = {spec.name for spec in specs if spec.executable.endswith("_planner")}
            if not self._spin_until(lambda: self._connected(expected, bridges, planners), READY_TIMEOUT_S):
                return self._outcome(False, f"the graph did not connect within {READY_TIMEOUT_S:.0f} s"
                                     f"{self._not_ready(bridges | planners)}", job_id, started)
            self.ready_ns = time.time_ns()
            if before_load is not None:
                before_load()
            job_id = self._load(job_path)
            self.loaded_ns = time.time_ns()
            print(f"job {job_id} running", flush=True)
            finished = self._spin_until(lambda: self._ended(job_id), timeout_s)
            self._spin_until(lambda: False, SETTLE_S)
        except Interrupted:
            return self._interrupted(job_id, started)
        except NodeFailed as error:
            return self._outcome(False, str(error), job_id, started)
        if not finished:
            return self._outcome(False, f"job {job_id} did not finish within {timeout_s:.0f} s", job_id, started)
        if self.status.state == JobStatus.FAILED:
            return self._outcome(False, f"job {job_id} failed: {self.status.reason}", job_id, started)
        return self._outcome(True, f"job {job_id} done", job_id, started)

    def _interrupted(self, job_id: str, started: float) -> Outcome:
        """First interrupt: halt the job on its path, let it end, stop the graph. A second one
        while that goes on: the emergency stop."""
        print("interrupted: halting the job (interrupt again for an emergency stop)", file=sys.stderr, flush=True)
        try:
            if job_id:
                self._halt_job(job_id)
        except Interrupted:
            print("emergency stop", file=sys.stderr, flush=True)
            self._emergency_stop()
            return self._outcome(False, f"job {job_id or '(not loaded)'}: emergency stop", job_id, started,
                                 interrupted=True, emergency=True)
        except NodeFailed:
            pass                 # the halt stops nodes; the graph is stopped next anyway
        return self._outcome(False, f"job {job_id or '(not loaded)'} halted by an interrupt", job_id, started,
                             interrupted=True)

    def _outcome(self, done: bool, message: str, job_id: str, started: float, **flags) -> Outcome:
        wall = time.monotonic() - started
        codes = self.graph.stop()
        failed_at = None
        if self.status is not None and self.status.job_id == job_id and self.status.state == JobStatus.FAILED:
            failed_at = self.status.header.stamp.sec * 1_000_000_000 + self.status.header.stamp.nanosec
        crashed = list(self.crashed_bags)
        if codes.get(RECORDER, 0) not in (0, None) and self.bags and self.bags[-1] not in crashed:
            crashed.append(self.bags[-1])
        return Outcome(done, message, job_id, wall, codes, failed_at_ns=failed_at, bags=list(self.bags),
                       crashed_bags=crashed, ready_ns=self.ready_ns, loaded_ns=self.loaded_ns, **flags)

    def _load(self, job_path: str) -> str:
        client = self.load_client
        if not self._spin_until(client.service_is_ready, READY_TIMEOUT_S):
            raise NodeFailed("gcode_ingest's load_job service did not appear")
        # Ready means the request topic matched; the response topic may match a moment later,
        # and a response sent before that is lost (a DDS discovery race). Give it that moment,
        # counted from when the service appeared: usually long past, during the start-up (the
        # fixed wait here cost every run a second).
        if self.load_ready_at is None:
            self.load_ready_at = time.monotonic()
        self._spin_until(lambda: time.monotonic() - self.load_ready_at >= RESPONSE_MATCH_S, RESPONSE_MATCH_S)
        future = client.call_async(LoadJob.Request(path=job_path, start=True))
        self._spin_until(future.done, READY_TIMEOUT_S)
        response = future.result()
        if response is None or not response.accepted:
            errors = "\n".join(response.errors) if response else ""
            raise NodeFailed(f"job refused: {response.message if response else 'no answer'}\n{errors}")
        return response.job_id

    def _ended(self, job_id: str) -> bool:
        status = self.status
        return (status is not None and status.job_id == job_id
                and status.state in (JobStatus.DONE, JobStatus.FAILED, JobStatus.CANCELLED))

    def _halt_job(self, job_id: str) -> None:
        """The halt of an interrupted run: the ingest's cancel, so the planner stops the machine
        on its path (JobStatus STOPPING), then waits until the stop is executed (CANCELLED)."""
        client = self.cancel_client
        if not self._spin_until(client.service_is_ready, 1.0):
            raise NodeFailed("gcode_ingest's cancel service is gone: the drivers hold when their setpoints end")
        future = client.call_async(Trigger.Request())
        self._spin_until(future.done, 2.0)
        self._spin_until(lambda: self._ended(job_id), HALT_TIMEOUT_S)

    def _emergency_stop(self) -> None:
        """The emergency stop of a second interrupt: /emergency_stop, latched; every bridge
        stops its driver at once (held position, full current) until a reset."""
        self.estop_publisher.publish(Bool(data=True))
        self._spin_until(lambda: False, 0.2)   # let the latched sample reach the bridges
