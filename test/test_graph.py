"""The graph description: it follows the machine, chooses the planner by name, and keeps its
parameters typed from the YAML through to the node (rcl's own parsing of -p and params files)."""
import glob
import os
import subprocess
import sys
import threading

import pytest
import rclpy
import yaml
from rclpy.signals import SignalHandlerOptions

from machine_models.config import load_machine
from motion_control import graph as graph_module
from motion_control.graph import (PLANNER_EXECUTABLES, GraphError, NodeSpec, RunningGraph, child_setup,
                                  default_graph, load_graph, node_command, parameter_argument, planner_executable,
                                  typed_yaml, write_parameters_file)
from motion_control.paths import config_dir

YAML11_WORDS = ["y", "n", "on", "off", "yes", "no", "Y", "N", "ON", "Off"]


def bridges(specs):
    return [s for s in specs if s.executable == "driver_bridge"]


def test_the_printer_graph_has_a_bridge_per_actuator_and_the_trapezoid_planner():
    specs = load_graph(default_graph(), load_machine("corexy_printer").actuator_names, "trapezoid")
    assert [s.executable for s in specs] == ["sim_machine"] + ["driver_bridge"] * 4 + [
        "bag_recorder", "trapezoid_planner", "gcode_ingest"]
    assert [s.parameters["motor"] for s in bridges(specs)] == ["a", "b", "z", "e"]
    assert [s.name for s in bridges(specs)] == ["driver_bridge_a", "driver_bridge_b", "driver_bridge_z",
                                                "driver_bridge_e"]
    for spec in specs:
        command = node_command(spec)
        assert command[1] == "-m" and "--ros-args" in command
        assert all(os.path.isfile(f) for f in spec.params_files)


def test_the_mill_graph_has_its_three_bridges():
    specs = load_graph(default_graph(), load_machine("cartesian_mill").actuator_names)
    assert [s.name for s in bridges(specs)] == ["driver_bridge_x", "driver_bridge_y", "driver_bridge_z"]
    assert [s.parameters["motor"] for s in bridges(specs)] == ["x", "y", "z"]


def test_the_planner_table_maps_names_to_executables():
    assert PLANNER_EXECUTABLES["trapezoid"] == "trapezoid_planner"
    assert planner_executable("trapezoid") == "trapezoid_planner"
    with pytest.raises(GraphError, match="unknown.*trapezoid"):
        planner_executable("fastest")


def test_a_planner_that_is_not_installed_is_refused_by_name():
    # The optimizing planner's node is added by the lead; until its console script exists the
    # refusal names the planner and the executable.
    from importlib import metadata
    installed = {e.name for e in metadata.entry_points(group="console_scripts")}
    if "optimizing_planner" in installed:
        pytest.skip("optimizing_planner is installed")
    with pytest.raises(GraphError, match="'optimizer'.*optimizing_planner is not installed"):
        load_graph(default_graph(), ("a",), "optimizer")


def test_yaml_1_1_words_stay_strings_in_the_graph_description(tmp_path):
    assert typed_yaml("a: y\nb: on\nc: off\nd: n\ne: true\nf: False\ng: 3\nh: 0.5") == {
        "a": "y", "b": "on", "c": "off", "d": "n", "e": True, "f": False, "g": 3, "h": 0.5}
    path = tmp_path / "g.yaml"
    path.write_text("graph:\n  nodes:\n    - executable: gcode_ingest\n      parameters: {motor: on, start: true}\n")
    (spec,) = load_graph(str(path))
    assert spec.parameters == {"motor": "on", "start": True}


def test_actuators_named_y_n_on_off_get_bridges_of_those_names():
    specs = load_graph(default_graph(), ("y", "n", "on", "off"))
    assert [s.parameters["motor"] for s in bridges(specs)] == ["y", "n", "on", "off"]
    assert [s.name for s in bridges(specs)] == ["driver_bridge_y", "driver_bridge_n", "driver_bridge_on",
                                                "driver_bridge_off"]


def test_parameter_arguments_are_ros_syntax_with_strings_quoted():
    assert parameter_argument("start", True) == "start:=true"
    assert parameter_argument("topics", ["/a", "/b"]) == "topics:=['/a','/b']"
    assert parameter_argument("lead_s", 0.25) == "lead_s:=0.25"
    assert parameter_argument("motor", "y") == "motor:='y'"
    assert parameter_argument("description", "it's") == "description:='it''s'"


def parameters_as_a_node_gets_them(arguments: list[str], names: list[str]) -> dict:
    """rcl's own parse of --ros-args: the node's parameter overrides, with their types."""
    context = rclpy.Context()
    rclpy.init(args=["node", "--ros-args", *arguments], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("typed", context=context, automatically_declare_parameters_from_overrides=True)
        try:
            return {name: node.get_parameter(name).value for name in names}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_a_node_receives_yaml_1_1_words_as_strings_from_the_command_line():
    arguments = []
    for index, word in enumerate(YAML11_WORDS):
        arguments += ["-p", parameter_argument(f"motor{index}", word)]
    arguments += ["-p", parameter_argument("start", True), "-p", parameter_argument("lead_s", 0.25),
                  "-p", parameter_argument("names", ["y", "on"])]
    names = [f"motor{i}" for i in range(len(YAML11_WORDS))] + ["start", "lead_s", "names"]
    values = parameters_as_a_node_gets_them(arguments, names)
    assert [values[f"motor{i}"] for i in range(len(YAML11_WORDS))] == YAML11_WORDS
    assert values["start"] is True and values["lead_s"] == 0.25 and list(values["names"]) == ["y", "on"]


def test_a_node_receives_yaml_1_1_words_as_strings_from_a_written_parameters_file(tmp_path):
    words = {f"motor{i}": word for i, word in enumerate(YAML11_WORDS)}
    path = write_parameters_file({**words, "start": False, "count": 3}, str(tmp_path / "p.yaml"))
    values = parameters_as_a_node_gets_them(["--params-file", path], [*words, "start", "count"])
    assert values == {**words, "start": False, "count": 3}


def test_an_actuator_that_cannot_name_a_node_is_refused():
    with pytest.raises(GraphError, match="'x-1'.*cannot name a ROS node"):
        load_graph(default_graph(), ("x-1", "y"))
    with pytest.raises(GraphError, match="'2a'"):
        load_graph(default_graph(), ("2a",))


def test_bad_graph_is_refused(tmp_path):
    path = tmp_path / "g.yaml"
    path.write_text("graph:\n  nodes: []\n")
    with pytest.raises(GraphError, match="non-empty"):
        load_graph(str(path))
    path.write_text("graph:\n  nodes:\n    - executable: gcode_ingest\n      params_files: [nope.yaml]\n")
    with pytest.raises(GraphError, match="no parameter file"):
        load_graph(str(path))
    path.write_text("graph:\n  nodes:\n    - executable: driver_bridge\n      name: b_{motor}\n      per_actuator: true\n")
    with pytest.raises(GraphError, match="unknown placeholder"):
        load_graph(str(path), ("a",))
    path.write_text("graph:\n  nodes:\n    - executable: driver_bridge\n      per_actuator: true\n")
    with pytest.raises(GraphError, match="unique.*driver_bridge"):
        load_graph(str(path), ("a", "b"))


def test_only_the_recorder_yields_the_cpu_to_the_nodes_that_watch_each_other():
    specs = {s.executable: s for s in load_graph(default_graph(), load_machine("corexy_printer").actuator_names,
                                                 "optimizer")}
    assert specs["bag_recorder"].nice > 0
    assert all(spec.nice == 0 for name, spec in specs.items() if name != "bag_recorder")


def test_a_node_process_gets_its_niceness():
    process = subprocess.Popen([sys.executable, "-c", "import os; print(os.nice(0))"], stdout=subprocess.PIPE,
                               text=True, preexec_fn=child_setup(7))
    assert int(process.communicate(timeout=30)[0]) == min(19, os.nice(0) + 7)


@pytest.mark.parametrize("nice", ["5", -1, 20, 2.5, True])
def test_a_bad_niceness_is_refused_with_the_reason(tmp_path, nice):
    path = tmp_path / "g.yaml"
    path.write_text(f"graph:\n  nodes:\n    - executable: gcode_ingest\n      nice: {nice!r}\n")
    with pytest.raises(GraphError, match="nice must be an integer from 0 to 19"):
        load_graph(str(path))


class UniqueKeyLoader(yaml.SafeLoader):
    """Refuses a mapping that names a key twice (PyYAML keeps the last one silently)."""

    def construct_mapping(self, node, deep=False):
        keys = [self.construct_object(key, deep=deep) for key, _ in node.value]
        twice = sorted({str(k) for k in keys if keys.count(k) > 1})
        if twice:
            raise yaml.constructor.ConstructorError(None, None, f"{', '.join(twice)} given twice", node.start_mark)
        return super().construct_mapping(node, deep=deep)


def test_no_config_file_gives_a_key_twice():
    """A key given twice in a YAML file keeps only its last value, whatever the comment on the
    first one says (driver_bridge.yaml once had planner_deadline_s twice: 1.0, then 0.3)."""
    files = sorted(glob.glob(os.path.join(config_dir(), "**", "*.yaml"), recursive=True))
    assert files
    for file in files:
        with open(file, encoding="utf-8") as stream:
            yaml.load(stream, Loader=UniqueKeyLoader)


def test_a_node_exit_is_told_the_moment_it_happens(tmp_path, monkeypatch):
    """The supervisor's on_exit is called from the graph's watcher as the process ends, and the
    exit code is then there for exited()."""
    monkeypatch.setattr(graph_module, "node_command", lambda spec: [sys.executable, "-c", "raise SystemExit(3)"])
    running, told = RunningGraph(str(tmp_path)), threading.Event()
    running.on_exit = told.set
    running.start(NodeSpec("gcode_ingest", "short_lived", [], {}))
    assert told.wait(30)
    assert running.exited() == [("short_lived", 3)]
