"""The fault campaign (issue 9 section 4): `motion-control run` on a simulated machine, one
fault injected a few seconds into its built-in job, then the evidence read from the recording
(motion_control.fault_evidence) and what was left running.

Each fault is injected from outside, as a user or the kernel would: a signal to one node's
process (found by its `__node:=` remap among run's children) or to `run` itself, an operator's
service call, `motion-control estop`. Used by test/test_faults_campaign_ros.py and
benchmarks/bench_faults.py; needs the project's venv (it starts `python -m motion_control.cli`).
"""
from __future__ import annotations

import glob
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from machine_models.config import load_machine
from motion_control.fault_evidence import StopEvidence, evidence, read_bag_groups
from motion_control.graph import BRIDGE_NODE_PREFIX
from motion_planner import job_states

START_S = 240.0          # to the job's first motion: the simulator may compile for tens of seconds
END_S = 120.0            # after the fault, for run to end (a job that goes on runs to its end)
GONE_WITHIN_S = 1.0      # issue 9 section 2: no node outlives run by more than this
PAUSE_S = 1.0            # pause then resume: held this long
SIGSTOP_S = 2.0          # a node stopped this long (past its watcher's 1 s deadline), then SIGCONT


@dataclass
class Context:
    """What an injection may act on."""
    run: subprocess.Popen
    nodes: dict            # node name -> pid
    env: dict
    machine: str
    operator: Operator | None = None
    marks: dict = field(default_factory=dict)   # times (ns): 'fault' when not the injection's start, 'resume'

    def signal_node(self, name: str, sig: int) -> None:
        os.kill(self.nodes[name], sig)


def bridge_of(machine: str, index: int) -> str:
    return BRIDGE_NODE_PREFIX + load_machine(machine).actuator_names[index]


class Operator:
    """The operator's side, in this process: a node of its own in the run's domain, its service
    clients and the emergency stop publisher made before the fault, so that the fault's time is
    the moment the request goes out (not a command's start-up)."""

    SERVICES = ("/gcode_ingest/cancel", "/gcode_ingest/pause", "/gcode_ingest/resume")

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Bool
        from std_srvs.srv import Trigger
        from motion_control.ros import qos
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")   # as the graph's nodes
        self.rclpy, self.request = rclpy, Trigger.Request
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("fault_campaign_operator", context=self.context)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clients = {name: self.node.create_client(Trigger, name) for name in self.SERVICES}
        self.estop = self.node.create_publisher(Bool, "/emergency_stop", qos.LATCHED)
        self.bool = Bool

    def ready(self, timeout_s: float, run: subprocess.Popen) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and run.poll() is None:
            if all(client.service_is_ready() for client in self.clients.values()):
                return True
            self._spin(0.05)
        return False

    def _spin(self, timeout_s: float) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def call(self, service: str, ctx: Context, mark: str) -> str:
        future = self.clients[service].call_async(self.request())
        ctx.marks.setdefault(mark, time.time_ns())
        deadline = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < deadline:
            self._spin(0.02)
        result = future.result() if future.done() else None
        return f"{service}: {result.message if result else 'no answer'}"

    def emergency_stop(self, ctx: Context) -> None:
        ctx.marks.setdefault("fault", time.time_ns())
        self.estop.publish(self.bool(data=True))
        self._spin(0.2)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _stopped_then_continued(node: Callable[[Context], str]) -> Callable[[Context], None]:
    """A node frozen (SIGSTOP) for SIGSTOP_S, then let go on: silent, not dead."""
    def inject(ctx: Context) -> None:
        name = node(ctx)
        ctx.signal_node(name, signal.SIGSTOP)
        time.sleep(SIGSTOP_S)
        ctx.signal_node(name, signal.SIGCONT)
    return inject


def _pause_then_resume(ctx: Context) -> None:
    answer = ctx.operator.call("/gcode_ingest/pause", ctx, "fault")
    end = time.monotonic() + PAUSE_S
    while time.monotonic() < end:
        ctx.operator._spin(0.02)
    ctx.marks["answer"] = answer + "; " + ctx.operator.call("/gcode_ingest/resume", ctx, "resume")


def _two_interrupts(ctx: Context) -> None:
    ctx.run.send_signal(signal.SIGINT)
    time.sleep(0.2)
    ctx.run.send_signal(signal.SIGINT)


def _planner(ctx: Context) -> str:
    return next(name for name in ctx.nodes if name.endswith("_planner"))


@dataclass(frozen=True)
class Fault:
    name: str
    inject: Callable[[Context], None]
    job_goes_on: bool = False        # the job is expected to end DONE (no stop)
    # A silent node is noticed by a deadline: the detection target counts from its miss, which
    # is this long after the fault (the watcher's deadline parameter's default).
    deadline_s: float = 0.0
    graph_dies: bool = False         # run itself is gone: nothing records a stop; orphans and the bag count


BRIDGE_DEADLINE_S = 1.0     # the planner's bridge_deadline_s
PLANNER_DEADLINE_S = 1.0    # the ingest's planner_deadline_s in config/nodes/gcode_ingest.yaml
INGEST_DEADLINE_S = 1.5     # the planner's ingest_deadline_s


FAULTS = {f.name: f for f in [
    # The last actuator's bridge (the printer's extruder, the mill's z): the others stay measured.
    Fault("bridge killed", lambda c: c.signal_node(bridge_of(c.machine, -1), signal.SIGKILL),
          deadline_s=BRIDGE_DEADLINE_S),
    # The second (the printer's b, as in the issue): x and y are then unmeasured (CoreXY).
    Fault("bridge b killed", lambda c: c.signal_node(bridge_of(c.machine, 1), signal.SIGKILL),
          deadline_s=BRIDGE_DEADLINE_S),
    Fault("simulator killed", lambda c: c.signal_node("sim_machine", signal.SIGKILL), deadline_s=BRIDGE_DEADLINE_S),
    Fault("planner killed", lambda c: c.signal_node(_planner(c), signal.SIGKILL), deadline_s=PLANNER_DEADLINE_S),
    Fault("planner SIGSTOP/SIGCONT", _stopped_then_continued(_planner), deadline_s=PLANNER_DEADLINE_S),
    # A frozen bridge: its driver runs out of host frames while the other motors go on.
    Fault("bridge b SIGSTOP/SIGCONT", _stopped_then_continued(lambda c: bridge_of(c.machine, 1)),
          deadline_s=BRIDGE_DEADLINE_S),
    Fault("ingest killed", lambda c: c.signal_node("gcode_ingest", signal.SIGKILL), deadline_s=INGEST_DEADLINE_S),
    Fault("recorder killed", lambda c: c.signal_node("bag_recorder", signal.SIGKILL), job_goes_on=True),
    Fault("run SIGKILL", lambda c: c.run.send_signal(signal.SIGKILL), graph_dies=True),
    Fault("run SIGHUP", lambda c: c.run.send_signal(signal.SIGHUP), graph_dies=True),
    Fault("one Ctrl-C", lambda c: c.run.send_signal(signal.SIGINT)),
    Fault("two Ctrl-C", _two_interrupts),
    Fault("operator cancel", lambda c: c.marks.update(answer=c.operator.call("/gcode_ingest/cancel", c, "fault"))),
    Fault("pause then resume", _pause_then_resume, job_goes_on=True),
    Fault("emergency stop", lambda c: c.operator.emergency_stop(c)),
]}


@dataclass
class FaultResult:
    fault: str
    machine: str
    evidence: StopEvidence | None
    orphans: int
    bag_ok: bool
    exit_code: int | None
    run_dir: str
    note: str = ""

    def row(self) -> dict:
        deadline = FAULTS[self.fault].deadline_s if self.fault in FAULTS else 0.0
        detection = self.evidence.detection_ms if self.evidence else math.nan
        miss = detection - deadline * 1e3
        data = {"detection_after_miss_ms": None if math.isnan(miss) else miss, "deadline_ms": deadline * 1e3}
        data.update({"fault": self.fault, "machine": self.machine, "orphans": self.orphans, "bag_ok": self.bag_ok,
                "exit_code": self.exit_code, "run_dir": self.run_dir, "note": self.note})
        data.update(self.evidence.as_dict() if self.evidence else {})
        return data


def _children(pid: int) -> set[int]:
    found = set()
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as stream:
                found |= {int(p) for p in stream.read().split()}
    except OSError:
        pass
    return found


def _node_name(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as stream:
            words = stream.read().decode(errors="replace").split("\0")
    except OSError:
        return None
    return next((w.split(":=", 1)[1] for w in words if w.startswith("__node:=")), None)


def alive(pid: int) -> bool:
    """Running (a zombie waiting for whoever adopted it does not count)."""
    try:
        with open(f"/proc/{pid}/stat") as stream:
            return stream.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait_gone(pids, within_s: float) -> set[int]:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        left = {p for p in pids if alive(p)}
        if not left:
            return set()
        time.sleep(0.02)
    return {p for p in pids if alive(p)}


class _Lines:
    """run's stdout, read in a thread so the campaign never blocks on it."""

    def __init__(self, stream):
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            self.lines.append(line)

    def wait_for(self, text: str, timeout_s: float, process: subprocess.Popen) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(text in line for line in self.lines):
                return True
            if process.poll() is not None:
                return False
            time.sleep(0.05)
        return False


def bags_to_read(run_dir: str) -> list[str]:
    """The run's bags, each as run left it or recovered (by run, or here when run was killed)."""
    from recording.recover import recover
    paths = []
    for bag in sorted(glob.glob(os.path.join(run_dir, "bag")) + glob.glob(os.path.join(run_dir, "bag.[0-9]*"))):
        if bag.endswith(".recovered"):
            continue
        recovered = bag + ".recovered"
        if os.path.exists(os.path.join(bag, "metadata.yaml")):
            paths.append(bag)
        elif os.path.isdir(recovered):
            paths.append(recovered)
        else:
            recover(bag, recovered)
            paths.append(recovered)
    return paths


def run_fault(fault_name: str, run_dir: str, domain_id: int, machine: str = "corexy_printer",
              at_s: float = 3.0) -> FaultResult:
    """One run with one fault about at_s into the job (None: no fault, the job runs to its end)."""
    fault = FAULTS[fault_name] if fault_name else None
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    log = open(os.path.join(os.path.dirname(run_dir) or ".", os.path.basename(run_dir) + ".stderr"), "w")
    # SIGHUP as a terminal's run gets it: not ignored, even when the campaign runs under nohup.
    run = subprocess.Popen([sys.executable, "-m", "motion_control.cli", "run", "--machine", machine, "--out", run_dir],
                           env=env, stdout=subprocess.PIPE, stderr=log, text=True,
                           preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
    lines = _Lines(run.stdout)
    nodes: dict[str, int] = {}
    operator = None
    try:
        if not lines.wait_for("running", START_S, run):
            return FaultResult(fault_name, machine, None, 0, False, run.poll(), run_dir,
                               note="the job did not start: " + "".join(lines.lines[-5:]))
        nodes = {name: pid for pid in _children(run.pid) if (name := _node_name(pid))}
        operator = Operator(domain_id)
        started = time.monotonic()
        if not operator.ready(START_S, run):
            return FaultResult(fault_name, machine, None, 0, False, run.poll(), run_dir,
                               note="the ingest's job services did not appear")
        time.sleep(max(0.0, at_s - (time.monotonic() - started)))
        ctx = Context(run, nodes, env, machine, operator)
        fault_ns = time.time_ns()
        if fault is not None:
            fault.inject(ctx)
        fault_ns = ctx.marks.get("fault", fault_ns)
        try:
            code = run.wait(timeout=END_S)
        except subprocess.TimeoutExpired:
            run.kill()
            code = run.wait()
        orphans = _wait_gone(set(nodes.values()), GONE_WITHIN_S)
        note = ctx.marks.get("answer", "")
        try:
            groups = read_bag_groups(bags_to_read(run_dir))
            bag_ok = bool(groups["setpoints"]) and bool(groups["telemetry"])
        except Exception as error:   # what the campaign reports: a bag that does not read back
            return FaultResult(fault_name, machine, None, len(orphans), False, code, run_dir,
                               note=f"bag unreadable: {type(error).__name__}: {error}")
        found = evidence(load_machine(machine), fault_ns, groups, resume_ns=ctx.marks.get("resume"))
        return FaultResult(fault_name, machine, found, len(orphans), bag_ok, code, run_dir, note=note)
    finally:
        if operator is not None:
            operator.close()
        for pid in [run.pid, *nodes.values()]:
            if alive(pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
        run.wait()
        log.close()


TARGETS = {"detection_after_miss_ms": 50.0, "rest_ms": 250.0, "deviation_mm": 0.5, "z_drift_mm": 0.1}


def shortfalls(result: FaultResult) -> list[str]:
    """What a result misses of the issue's targets (nan figures, unmeasured, are not counted)."""
    problems = []
    if result.orphans:
        problems.append(f"{result.orphans} orphan process(es)")
    if not result.bag_ok:
        problems.append("the bag does not read back")
    if result.evidence is None:
        return problems + ["no evidence"]
    ev, fault = result.evidence, FAULTS.get(result.fault)
    if ev.stale_executed:
        problems.append(f"{ev.stale_executed} stale setpoint samples executed")
    if fault is not None and fault.job_goes_on and ev.final_state != job_states.DONE:
        problems.append(f"the job did not go on to its end (state {ev.final_state})")
    stops = fault is not None and not fault.job_goes_on and not fault.graph_dies
    if stops and math.isnan(ev.detection_ms):
        problems.append("no reaction to the fault was recorded")
    figures = dict(result.row())
    for key, limit in TARGETS.items():
        value = figures.get(key)
        if value is not None and not math.isnan(value) and value > limit:
            problems.append(f"{key} {value:.1f} > {limit:g}")
    return problems


TABLE_COLUMNS = [("fault", "{:<24}"), ("detection_ms", "{:>9.1f}"), ("detection_after_miss_ms", "{:>9.1f}"), ("rest_ms", "{:>8.1f}"),
                 ("deviation_mm", "{:>9.3f}"), ("z_drift_mm", "{:>8.3f}"), ("orphans", "{:>7}"),
                 ("stale_samples", "{:>6}"), ("stale_executed", "{:>5}"), ("bag_ok", "{!s:>6}"), ("final_state", "{:>5}")]
HEADER = f"{'fault':<24} {'detect ms':>9} {'(miss) ms':>9} {'rest ms':>8} {'dev mm':>9} {'z mm':>8} {'orphans':>7} {'stale':>6} {'exec':>5} {'bag':>6} {'state':>5}"


def format_row(row: dict) -> str:
    cells = []
    for key, fmt in TABLE_COLUMNS:
        value = row.get(key)
        if value is None:
            width = int(fmt.strip("{}:<>!sf").split(".")[0] or 1)
            cells.append(f"{'n/a':>{width}}")
        else:
            cells.append(fmt.format(value))
    return " ".join(cells)


def as_json_row(result: FaultResult) -> dict:
    row = result.row()
    row["shortfalls"] = shortfalls(result)
    return row

