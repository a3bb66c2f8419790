import os

import pytest

from motion_control.graph import GraphError, load_graph, node_command, parameter_argument
from motion_control.paths import config_dir


def test_default_graph_names_real_executables_and_files():
    specs = load_graph(os.path.join(config_dir(), "graphs", "printer_trapezoid.yaml"))
    assert [s.executable for s in specs] == ["sim_machine"] + ["driver_bridge"] * 4 + [
        "bag_recorder", "trapezoid_planner", "gcode_ingest"]
    assert [s.parameters["motor"] for s in specs if s.executable == "driver_bridge"] == ["a", "b", "z", "e"]
    for spec in specs:
        command = node_command(spec)
        assert command[1] == "-m" and "--ros-args" in command
        assert all(os.path.isfile(f) for f in spec.params_files)


def test_parameter_arguments_are_ros_syntax():
    assert parameter_argument("start", True) == "start:=true"
    assert parameter_argument("topics", ["/a", "/b"]) == "topics:=[/a,/b]"
    assert parameter_argument("lead_s", 0.25) == "lead_s:=0.25"


def test_bad_graph_is_refused(tmp_path):
    path = tmp_path / "g.yaml"
    path.write_text("graph:\n  nodes: []\n")
    with pytest.raises(GraphError, match="non-empty"):
        load_graph(str(path))
    path.write_text("graph:\n  nodes:\n    - executable: gcode_ingest\n      params_files: [nope.yaml]\n")
    with pytest.raises(GraphError, match="no parameter file"):
        load_graph(str(path))
