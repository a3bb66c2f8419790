"""Helpers for tests that talk over DDS: a domain of the test's own, a node in the test process,
node processes started like `ros2 run` would, and waiting on the graph.

Every wait has a bound only so that a broken test fails instead of hanging; none measures speed.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from motion_control.graph import parameter_argument

WAIT_S = 30.0  # bound on any single wait (the machine may be busy: only a hang should hit it)


def _graph_watchdog() -> dict:
    """The driver watchdog of the graph's bridges (config/nodes/driver_bridge.yaml): a bridge
    started by a test with the node's defaults (0.25 s) trips it whenever a busy CI machine
    stalls the bridge process that long."""
    from machine_models.config import read_parameters_file
    from motion_control.paths import config_dir
    values = read_parameters_file(os.path.join(config_dir(), "nodes", "driver_bridge.yaml"))
    return {key: values[key] for key in ("watchdog_timeout_s", "heartbeat_interval_s")}


GRAPH_WATCHDOG = _graph_watchdog()
_domains = itertools.count(1)


def fresh_domain_id() -> int:
    """A ROS_DOMAIN_ID in 1..100 for one test: derived from the pid, different on every call
    (for 99 calls) and from the session's domain (1 + pid % 100, see conftest.py)."""
    return 1 + (os.getpid() + next(_domains)) % 100


def ros_env(domain_id: int) -> dict:
    """The environment for a node process in that domain, DDS kept on this machine."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")


class RosNode:
    """An rclpy node in its own context and domain, in the test process."""

    def __init__(self, domain_id: int, name: str = "test_node"):
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def __enter__(self) -> RosNode:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def spin_until(self, condition: Callable[[], bool], what: str, timeout_s: float = WAIT_S) -> None:
        """Spin until condition() holds; AssertionError naming `what` if it never does."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"gave up waiting for {what} after {timeout_s:g} s")
            self.executor.spin_once(timeout_sec=0.05)

    def wait_for_topic(self, topic: str, timeout_s: float = WAIT_S) -> list[str]:
        """The types of `topic` once a publisher of it is in the graph."""
        self.spin_until(lambda: bool(self.node.get_publishers_info_by_topic(topic)),
                        f"a publisher on {topic}", timeout_s)
        return sorted({info.topic_type for info in self.node.get_publishers_info_by_topic(topic)})

    def wait_for_subscriber(self, publisher, timeout_s: float = WAIT_S) -> None:
        self.spin_until(lambda: publisher.get_subscription_count() > 0,
                        f"a subscriber on {publisher.topic_name}", timeout_s)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def start_module(module: str, args: list[str], domain_id: int, output_path: Path,
                 errors_path: Path | None = None) -> subprocess.Popen:
    """`python -m module args...` in the domain; stdout to output_path, stderr too unless
    errors_path is given."""
    with open(output_path, "wb") as output, open(errors_path or os.devnull, "wb") as errors:
        return subprocess.Popen([sys.executable, "-m", module, *args], stdout=output,
                                stderr=errors if errors_path else subprocess.STDOUT, env=ros_env(domain_id))


def start_node(module: str, parameters: dict, domain_id: int, log_path: Path) -> subprocess.Popen:
    """A node process, `python -m module --ros-args -p name:=value ...`, as graph.py starts them."""
    arguments = ["--ros-args"]
    for name, value in parameters.items():
        arguments += ["-p", parameter_argument(name, value)]
    return start_module(module, arguments, domain_id, log_path)


def run_module(module: str, args: list[str], domain_id: int, timeout_s: float = WAIT_S) -> subprocess.CompletedProcess:
    """Run `python -m module args...` in the domain to completion, output captured."""
    return subprocess.run([sys.executable, "-m", module, *args], env=ros_env(domain_id),
                          capture_output=True, text=True, timeout=timeout_s)


def stop_process(process: subprocess.Popen, sig: int = signal.SIGINT, timeout_s: float = WAIT_S) -> int:
    """Send sig and return the exit code; a process that outlives timeout_s is killed and fails."""
    if process.poll() is None:
        process.send_signal(sig)
    try:
        return process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        raise AssertionError(f"process {process.args[:3]} did not exit on signal {sig}") from None


def diagnostic_values(array, status_name: str) -> dict | None:
    """{key: value} of the status named status_name in a DiagnosticArray, None if absent."""
    for status in array.status:
        if status.name == status_name:
            return {item.key: item.value for item in status.values}
    return None
