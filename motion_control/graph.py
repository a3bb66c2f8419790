"""Start a node graph from its YAML as separate processes: what a launch file does, without
depending on launch (absent from the PyPI ROS wheels). launch/motion_control.launch.py reads the
same YAML through load_graph, so both start the same graph."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata

import yaml

from motion_control.paths import config_dir


class GraphError(RuntimeError):
    pass


@dataclass
class NodeSpec:
    executable: str
    name: str
    params_files: list[str] = field(default_factory=list)  # absolute paths
    parameters: dict = field(default_factory=dict)


def load_graph(path: str) -> list[NodeSpec]:
    with open(path, encoding="utf-8") as stream:
        document = yaml.safe_load(stream) or {}
    nodes = (document.get("graph") or {}).get("nodes")
    if not isinstance(nodes, list) or not nodes:
        raise GraphError(f"{path}: graph.nodes must be a non-empty list")
    specs = []
    for index, entry in enumerate(nodes):
        if not isinstance(entry, dict) or "executable" not in entry:
            raise GraphError(f"{path}: graph.nodes[{index}] needs an executable")
        files = [f if os.path.isabs(f) else os.path.join(config_dir(), f)
                 for f in entry.get("params_files", [])]
        for file in files:
            if not os.path.isfile(file):
                raise GraphError(f"{path}: graph.nodes[{index}]: no parameter file {file}")
        specs.append(NodeSpec(entry["executable"], entry.get("name", entry["executable"]),
                              files, dict(entry.get("parameters") or {})))
    return specs


def entry_point_module(executable: str) -> str:
    """The module behind one of this package's console scripts."""
    for entry in metadata.entry_points(group="console_scripts"):
        if entry.name == executable and entry.module.split(".")[0] in _OWN_PACKAGES:
            return entry.module
    raise GraphError(f"no console script {executable!r} in motion_control")


_OWN_PACKAGES = {"motion_control", "motion_planner", "motor_driver_bridge", "model_fitting",
                 "recording", "machine_models"}


def parameter_argument(name: str, value) -> str:
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, (list, tuple)):
        text = "[" + ",".join(yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()
                              for v in value) + "]"
    else:
        text = str(value)
    return f"{name}:={text}"


def node_command(spec: NodeSpec) -> list[str]:
    command = [sys.executable, "-m", entry_point_module(spec.executable), "--ros-args",
               "-r", f"__node:={spec.name}"]
    for file in spec.params_files:
        command += ["--params-file", file]
    for name, value in spec.parameters.items():
        command += ["-p", parameter_argument(name, value)]
    return command


class RunningGraph:
    """The graph's processes; logs go to log_dir/<node>.log."""

    def __init__(self, log_dir: str, env: dict | None = None):
        self.log_dir = log_dir
        self.env = dict(os.environ if env is None else env)
        self.processes: list[tuple[NodeSpec, subprocess.Popen]] = []
        os.makedirs(log_dir, exist_ok=True)

    def start(self, spec: NodeSpec) -> subprocess.Popen:
        log = open(os.path.join(self.log_dir, f"{spec.name}.log"), "wb")
        process = subprocess.Popen(node_command(spec), stdout=log, stderr=subprocess.STDOUT,
                                   env=self.env, start_new_session=True)
        log.close()
        self.processes.append((spec, process))
        return process

    def exited(self) -> list[tuple[str, int]]:
        return [(spec.name, p.returncode) for spec, p in self.processes if p.poll() is not None]

    def log_tail(self, name: str, lines: int = 20) -> str:
        try:
            with open(os.path.join(self.log_dir, f"{name}.log"), errors="replace") as stream:
                return "".join(stream.readlines()[-lines:])
        except OSError:
            return ""

    def stop(self, timeout_s: float = 10.0) -> dict[str, int]:
        """SIGINT each node, last started first; escalate to SIGTERM, then SIGKILL."""
        codes = {}
        for spec, process in reversed(self.processes):
            codes[spec.name] = _stop_process(process, timeout_s)
        self.processes.clear()
        return codes


def _stop_process(process: subprocess.Popen, timeout_s: float) -> int:
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            break
        process.send_signal(sig)
        deadline = time.monotonic() + timeout_s
        while process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    return process.wait()
