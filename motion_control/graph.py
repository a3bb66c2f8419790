"""The node graph of a machine, from one description (config/graphs/motion_control.yaml), started
as separate processes: what a launch file does, without depending on launch (absent from the PyPI
ROS wheels). launch/motion_control.launch.py builds the same graph through load_graph.

The description follows the machine: an entry with `per_actuator: true` becomes one node per
`machine.actuator_names` ("{actuator}" in its name and parameters is the actuator's name), and
"{planner}" is the executable the run's planner name maps to in PLANNER_EXECUTABLES.

Parameters are typed: the description is read with YAML 1.2 booleans (only true/false), so
`motor: y` or `motor: on` stays a string, and strings go to `-p name:=value` quoted, because ROS
reads those values as YAML 1.1 too (y, n, yes, no, on, off would arrive as booleans).
"""
from __future__ import annotations

import ctypes
import os
import re
import signal
import subprocess
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from importlib import metadata

import yaml

from motion_control.paths import config_dir

# Planner name (run --planner, the launch file's planner:=) -> its node executable. One line each.
PLANNER_EXECUTABLES = {
    "trapezoid": "trapezoid_planner",
    "optimizer": "optimizing_planner",
}
DEFAULT_GRAPH = "motion_control.yaml"
# A ROS name token: the bridge's node name and its /motors/<actuator>/... topics must be valid.
ROS_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
# The bridge executable's node (driver_bridge); config/graphs/motion_control.yaml names each
# bridge BRIDGE_NODE_PREFIX + its actuator.
BRIDGE_NODE = "driver_bridge"
BRIDGE_NODE_PREFIX = BRIDGE_NODE + "_"


class GraphError(RuntimeError):
    pass


@dataclass
class NodeSpec:
    executable: str
    name: str
    params_files: list[str] = field(default_factory=list)  # absolute paths
    parameters: dict = field(default_factory=dict)
    nice: int = 0   # added to the process's niceness (0-19): host-side work yields to the drivers' side


class TypedLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 booleans: only true/false (any case) are booleans."""


TypedLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:bool"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
TypedLoader.add_implicit_resolver("tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                                  list("tTfF"))


def typed_yaml(text: str):
    return yaml.load(text, Loader=TypedLoader)


def default_graph() -> str:
    return os.path.join(config_dir(), "graphs", DEFAULT_GRAPH)


def planner_executable(planner: str) -> str:
    """The node executable of a planner name; GraphError when unknown or not installed."""
    if planner not in PLANNER_EXECUTABLES:
        raise GraphError(f"planner {planner!r}: unknown (known: {', '.join(PLANNER_EXECUTABLES)})")
    executable = PLANNER_EXECUTABLES[planner]
    try:
        entry_point_module(executable)
    except GraphError:
        raise GraphError(f"planner {planner!r}: its node {executable} is not installed in this build "
                         f"(use --planner trapezoid)") from None
    return executable


def check_actuator_names(actuators) -> None:
    """Every actuator must name a node (driver_bridge_<actuator>) and topics (/motors/<actuator>/state)."""
    bad = [str(name) for name in actuators if not isinstance(name, str) or not ROS_TOKEN.match(name)]
    if bad:
        raise GraphError(f"machine.actuator_names: {', '.join(repr(b) for b in bad)} cannot name a ROS node or "
                         f"topic (driver_bridge_<actuator>, /motors/<actuator>/state): use letters, digits "
                         f"and _, not starting with a digit")


def load_graph(path: str, actuators=(), planner: str = "trapezoid") -> list[NodeSpec]:
    """The graph of `path` for a machine with these actuators and this planner."""
    with open(path, encoding="utf-8") as stream:
        try:
            document = typed_yaml(stream) or {}
        except yaml.YAMLError as error:
            raise GraphError(f"{path}: not YAML: {error}") from None
    nodes = (document.get("graph") or {}).get("nodes") if isinstance(document, dict) else None
    if not isinstance(nodes, list) or not nodes:
        raise GraphError(f"{path}: graph.nodes must be a non-empty list")
    substitutions = {"planner": planner_executable(planner) if _uses_planner(nodes) else ""}
    specs = []
    for index, entry in enumerate(nodes):
        where = f"{path}: graph.nodes[{index}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("executable"), str):
            raise GraphError(f"{where} needs an executable")
        if entry.get("per_actuator", False) is True:
            check_actuator_names(actuators)
            if not actuators:
                raise GraphError(f"{where}: per_actuator, but the machine has no actuators")
            specs += [_spec(entry, {**substitutions, "actuator": name}, where) for name in actuators]
        else:
            specs.append(_spec(entry, substitutions, where))
    names = [spec.name for spec in specs]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise GraphError(f"{path}: node names must be unique, got {', '.join(duplicates)} twice")
    return specs


def _uses_planner(nodes) -> bool:
    return any(isinstance(entry, dict) and "{planner}" in str(entry) for entry in nodes)


def _substitute(value, substitutions: dict, where: str):
    if isinstance(value, str):
        try:
            return value.format(**substitutions)
        except (KeyError, IndexError, ValueError) as error:
            raise GraphError(f"{where}: {value!r}: unknown placeholder {error} "
                             f"(known: {', '.join('{' + k + '}' for k in substitutions)})") from None
    if isinstance(value, list):
        return [_substitute(v, substitutions, where) for v in value]
    return value


def _spec(entry: dict, substitutions: dict, where: str) -> NodeSpec:
    executable = _substitute(entry["executable"], substitutions, where)
    name = _substitute(entry.get("name", entry["executable"]), substitutions, where)
    files = [f if os.path.isabs(f) else os.path.join(config_dir(), f)
             for f in _substitute(list(entry.get("params_files", [])), substitutions, where)]
    for file in files:
        if not os.path.isfile(file):
            raise GraphError(f"{where} ({name}): no parameter file {file}")
    parameters = entry.get("parameters") or {}
    if not isinstance(parameters, dict):
        raise GraphError(f"{where} ({name}): parameters must be a mapping")
    nice = entry.get("nice", 0)
    if isinstance(nice, bool) or not isinstance(nice, int) or not 0 <= nice <= 19:
        raise GraphError(f"{where} ({name}): nice must be an integer from 0 to 19, got {nice!r}")
    return NodeSpec(executable, name, files,
                    {key: _substitute(value, substitutions, where) for key, value in parameters.items()}, nice)


def entry_point_module(executable: str) -> str:
    """The module behind one of this package's console scripts."""
    for entry in metadata.entry_points(group="console_scripts"):
        if entry.name == executable and entry.module.split(".")[0] in _OWN_PACKAGES:
            return entry.module
    raise GraphError(f"no console script {executable!r} in motion_control")


_OWN_PACKAGES = {"motion_control", "motion_planner", "motor_driver_bridge", "model_fitting",
                 "recording", "machine_models"}


def _yaml_value(value) -> str:
    """One -p value as ROS reads it (YAML): strings single-quoted, so that they stay strings."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_yaml_value(v) for v in value) + "]"
    return repr(value) if isinstance(value, float) else str(value)


def parameter_argument(name: str, value) -> str:
    return f"{name}:={_yaml_value(value)}"


class _QuotedStrings(yaml.SafeDumper):
    """Writes every string quoted: rcl reads a parameter file's plain y/n/on/off as booleans."""


_QuotedStrings.add_representer(str, lambda dumper, value: dumper.represent_scalar(
    "tag:yaml.org,2002:str", value, style="'"))


def write_parameters_file(parameters: dict, path: str) -> str:
    """A ros__parameters file of these parameters (for any node), strings kept strings."""
    with open(path, "w", encoding="utf-8") as stream:
        yaml.dump({"/**": {"ros__parameters": parameters}}, stream, Dumper=_QuotedStrings)
    return path


def node_command(spec: NodeSpec) -> list[str]:
    command = [sys.executable, "-m", entry_point_module(spec.executable), "--ros-args",
               "-r", f"__node:={spec.name}"]
    for file in spec.params_files:
        command += ["--params-file", file]
    for name, value in spec.parameters.items():
        command += ["-p", parameter_argument(name, value)]
    return command


PR_SET_PDEATHSIG = 1
_prctl = ctypes.CDLL(None, use_errno=True).prctl   # looked up here: the child only calls it


def die_with_parent() -> None:
    """In the child, before exec: the kernel sends SIGTERM when the parent (thread) dies, so no
    node outlives a `run` killed in any way (SIGKILL included)."""
    _prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def child_setup(nice: int):
    """What runs in a node's child process before exec."""
    def setup() -> None:
        die_with_parent()
        if nice:
            os.nice(nice)
    return setup


class RunningGraph:
    """The graph's processes; logs go to log_dir/<node>.log.

    on_exit, when set, is called (from a watcher thread) the moment any node's process ends, so
    a supervisor waiting on something else learns of it at once instead of at its next poll."""

    def __init__(self, log_dir: str, env: dict | None = None):
        self.log_dir = log_dir
        self.env = dict(os.environ if env is None else env)
        self.processes: list[tuple[NodeSpec, subprocess.Popen]] = []
        self.on_exit = None
        os.makedirs(log_dir, exist_ok=True)

    def start(self, spec: NodeSpec, log_name: str | None = None) -> subprocess.Popen:
        """Start one node. Its own session: a terminal's Ctrl-C reaches `run` only, which stops
        the graph in order; the parent-death signal covers a `run` that cannot."""
        log = open(os.path.join(self.log_dir, f"{log_name or spec.name}.log"), "wb")
        with warnings.catch_warnings():
            # Python warns that forking a process that runs JAX's threads may deadlock; the child
            # only sets its parent-death signal and niceness (no lock, no JAX) and then execs.
            warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
            process = subprocess.Popen(node_command(spec), stdout=log, stderr=subprocess.STDOUT,
                                       env=self.env, start_new_session=True, preexec_fn=child_setup(spec.nice))
        log.close()
        self.processes.append((spec, process))
        threading.Thread(target=self._watch, args=(process,), name=f"exit of {spec.name}", daemon=True).start()
        return process

    def _watch(self, process: subprocess.Popen) -> None:
        # Popen.wait holds the process's wait lock; poll() from the supervisor meanwhile reads
        # "running", and sees the exit code once this has reaped it.
        process.wait()
        if self.on_exit is not None:
            self.on_exit()

    def exited(self) -> list[tuple[str, int]]:
        return [(spec.name, p.returncode) for spec, p in self.processes if p.poll() is not None]

    def forget(self, name: str) -> None:
        """Drop an exited node (before it is started again)."""
        self.processes = [(s, p) for s, p in self.processes if s.name != name or p.poll() is None]

    def pids(self) -> dict[str, int]:
        return {spec.name: process.pid for spec, process in self.processes}

    def log_tail(self, name: str, lines: int = 20) -> str:
        try:
            with open(os.path.join(self.log_dir, f"{name}.log"), errors="replace") as stream:
                return "".join(stream.readlines()[-lines:])
        except OSError:
            return ""

    def stop(self, timeout_s: float = 10.0, names: set[str] | None = None) -> dict[str, int]:
        """SIGINT the nodes (all, or those named), last started first; escalate to SIGTERM, then SIGKILL."""
        codes = {}
        for spec, process in reversed(self.processes):
            if names is None or spec.name in names:
                codes[spec.name] = _stop_process(process, timeout_s)
        self.processes = [(s, p) for s, p in self.processes if s.name not in codes]
        return codes

    def kill(self) -> None:
        """SIGKILL every node at once (the emergency exit: the drivers' watchdogs take over)."""
        for _, process in self.processes:
            if process.poll() is None:
                process.kill()
        for _, process in self.processes:
            process.wait()
        self.processes.clear()


def _stop_process(process: subprocess.Popen, timeout_s: float) -> int:
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            break
        process.send_signal(sig)
        deadline = time.monotonic() + timeout_s
        while process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    return process.wait()
