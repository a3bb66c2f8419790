"""Stops as ROS nodes: sim_machine and the bridges of a, b and z in processes of their own.
`motion-control estop` stops every driver and only `motion-control reset` brings them back;
a bridge killed by SIGTERM leaves Z holding, and its successor finds the hold and waits for a
reset. Z's position comes from its driver's telemetry (/motors/z/state)."""
from __future__ import annotations

import signal
import time

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from motion_control_msgs.msg import MotorState, PlannerStatus, SetpointChunk

from machine_models.config import load_machine
from motion_control.ros import qos
from ros_helpers import GRAPH_WATCHDOG, RosNode, fresh_domain_id, run_module, start_node, stop_process
from test_bridge_ros import move_chunks

SIM = "motor_driver_bridge.sim_machine_node"
BRIDGE = "motor_driver_bridge.driver_bridge_node"
CLI = "motion_control.cli"
MACHINE = load_machine("corexy_printer")
Z_RAD_PER_M = float(MACHINE.rads_per_m[MACHINE.actuator_names.index("z")])
MOTORS = ("a", "b", "z")


class Graph:
    def __init__(self, logs, domain: int):
        self.logs, self.domain = logs, domain
        self.port_dir = str(logs / "sim")
        self.processes = {"sim": start_node(SIM, {"port_dir": self.port_dir, "start_when_enabled": "a,b,z"},
                                            domain, logs / "sim.log")}
        for motor in MOTORS:
            self.start_bridge(motor)

    def start_bridge(self, motor: str, generation: int = 0):
        self.processes[motor] = start_node(BRIDGE, {"motor": motor, "mode": "sim", "sim_port_dir": self.port_dir,
                                                    **GRAPH_WATCHDOG},
                                           self.domain, self.logs / f"{motor}{generation}.log")

    def stop(self) -> list[int]:
        return [stop_process(p) for p in reversed(list(self.processes.values())) if p.poll() is None]


class Watcher:
    """The bridges' service states (diagnostics) and Z's observed position."""

    def __init__(self, ros: RosNode):
        self.ros = ros
        self.states: dict[str, str] = {}
        self.z_rad: float | None = None
        ros.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        ros.node.create_subscription(MotorState, "/motors/z/state", self._on_z, qos.TELEMETRY)

    def _on_diagnostics(self, array: DiagnosticArray) -> None:
        for status in array.status:
            values = {item.key: item.value for item in status.values}
            if values.get("motor") in MOTORS:
                self.states[values["motor"]] = status.message

    def _on_z(self, state: MotorState) -> None:
        self.z_rad = float(state.obsv_position[-1])

    def all(self, predicate) -> bool:
        return all(predicate(self.states.get(m, "")) for m in MOTORS)


def planner_falls_silent(ros: RosNode) -> None:
    """A job streams while PlannerStatus comes at 10 Hz, then the planner falls silent before
    its last chunk: the first bridge to notice (after planner_deadline_s, 1.0 s) faults the job
    and halts, and the others halt with it at once (its fault report), so a and b come to rest
    together, short of the move's end."""
    faults = []
    positions = {"a": [], "b": []}
    ros.node.create_subscription(DiagnosticStatus, "/motors/faults", faults.append, qos.STATUS)
    for motor, seen in positions.items():
        ros.node.create_subscription(MotorState, f"/motors/{motor}/state",
                                     lambda m, seen=seen: seen.append(np.asarray(m.obsv_position)), qos.TELEMETRY)
    setpoints = ros.node.create_publisher(SetpointChunk, "/planner/setpoints", qos.SETPOINTS)
    status = ros.node.create_publisher(PlannerStatus, "/planner/status", qos.STATUS)
    ros.spin_until(lambda: setpoints.get_subscription_count() >= 3 and status.get_subscription_count() >= 3,
                   "the bridges subscribed")
    messages, columns = move_chunks(ros, "watched", seconds=3.0, lead_s=0.8)
    for message in messages[:-1]:           # the job's end is still to come: the planner matters
        setpoints.publish(message)
    for k in range(5):
        if k:
            later = time.monotonic() + 0.1
            ros.spin_until(lambda: time.monotonic() > later, "the status period")
        status.publish(PlannerStatus(planner="test", job_id="watched"))
    silent_since = time.monotonic()
    ros.spin_until(lambda: any("planner silent" in f.message for f in faults), "a bridge's planner fault")
    noticed = time.monotonic() - silent_since
    print(f"planner silence noticed {noticed * 1e3:.0f} ms after its last status (deadline 1000 ms)")
    later = time.monotonic() + 0.6
    ros.spin_until(lambda: time.monotonic() > later, "the halts")
    for k, motor in enumerate(positions):
        position = np.concatenate(positions[motor])
        assert np.ptp(position[-300:]) < 0.002, motor                        # at rest
        assert abs(position[-1]) < 0.75 * abs(columns[0, -1, k]), motor      # short of the move's end
    assert all(f.level == DiagnosticStatus.ERROR for f in faults if "planner silent" in f.message)


def test_estop_and_reset_from_the_command_line_and_a_killed_bridge_leaves_z_held(tmp_path):
    domain = fresh_domain_id()
    graph = Graph(tmp_path, domain)
    try:
        with RosNode(domain) as ros:
            watch = Watcher(ros)
            ros.spin_until(lambda: watch.all(lambda s: s == "ready"), "every bridge ready", timeout_s=180)
            estop = run_module(CLI, ["estop"], domain, timeout_s=60)
            assert estop.returncode == 0, estop.stdout + estop.stderr
            assert sorted(line.split(":")[0] for line in estop.stdout.splitlines()) == list(MOTORS), estop.stdout
            ros.spin_until(lambda: watch.all(lambda s: "emergency stop" in s and "waiting" in s), "all stopped")
            later = time.monotonic() + 1.0
            ros.spin_until(lambda: time.monotonic() > later, "a second")
            assert watch.all(lambda s: s != "ready")                             # nobody re-enables alone
            reset = run_module(CLI, ["reset"], domain, timeout_s=60)
            assert reset.returncode == 0, reset.stdout + reset.stderr
            assert sorted(line.split(":")[0] for line in reset.stdout.splitlines()) == list(MOTORS), reset.stdout
            ros.spin_until(lambda: watch.all(lambda s: s == "ready"), "every bridge ready after the reset")

            ros.spin_until(lambda: watch.z_rad is not None, "Z telemetry")
            before = watch.z_rad
            assert stop_process(graph.processes["z"], signal.SIGTERM) == 0
            time.sleep(2.0)                          # watchdog (1 s in the node's config) and more
            watch.z_rad = None
            watch.states.pop("z", None)
            graph.start_bridge("z", generation=1)
            ros.spin_until(lambda: "holding" in watch.states.get("z", "") and watch.z_rad is not None,
                           "the new bridge finds Z holding", timeout_s=60)
            drift_m = abs(watch.z_rad - before) / Z_RAD_PER_M
            print(f"\nZ after SIGTERM of its bridge and 2 s: drift {drift_m * 1e3:.4f} mm")
            assert drift_m < 1e-4
            reset = run_module(CLI, ["reset", "--motor", "z"], domain, timeout_s=60)
            assert reset.returncode == 0, reset.stdout + reset.stderr
            ros.spin_until(lambda: watch.states.get("z") == "ready", "Z ready after the reset")
            planner_falls_silent(ros)
    finally:
        codes = graph.stop()
    assert all(code == 0 for code in codes)
