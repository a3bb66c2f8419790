"""The front door of `motion-control run` and `check`: what cannot run is refused before any
node starts, with a message that says why (no ROS graph is started by these tests)."""
from __future__ import annotations

import json

import pytest

from machine_models.config import ConfigError, load_machine, machine_from_yaml
from motion_control import paths
from motion_control.run_job import main as run_main
from motion_planner import ingest
from motion_planner.ingest.check import main_check


@pytest.fixture
def empty_job(tmp_path):
    path = tmp_path / "empty.gcode"
    path.write_text("; nothing but settings\nG21\nG90\nM104 S200\n")
    return path


def test_an_empty_job_is_an_error_of_check(empty_job, capsys):
    assert main_check([str(empty_job)]) == 1
    assert "no moves" in capsys.readouterr().err
    assert main_check([str(empty_job), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is False and report["empty"] is True


def test_an_empty_job_is_refused_by_run_before_the_graph_starts(empty_job, tmp_path, capsys):
    assert run_main(["--job", str(empty_job), "--out", str(tmp_path / "run")]) == 1
    assert "no moves" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_the_optimizer_is_refused_with_a_clear_message_until_it_is_installed(tmp_path, capsys):
    from importlib import metadata
    if "optimizing_planner" in {e.name for e in metadata.entry_points(group="console_scripts")}:
        pytest.skip("optimizing_planner is installed")
    assert run_main(["--planner", "optimizer", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "planner 'optimizer'" in err and "optimizing_planner is not installed" in err


def test_a_machine_whose_actuators_cannot_name_nodes_is_refused(tmp_path, capsys):
    text = open(paths.config_dir() + "/machines/cartesian_mill.yaml").read()
    bad = tmp_path / "bad_mill.yaml"
    bad.write_text(text.replace("actuator_names: [x, y, z]", "actuator_names: [x-1, y, z]"))
    assert run_main(["--machine", str(bad), "--out", str(tmp_path / "run")]) == 2
    assert "'x-1'" in capsys.readouterr().err


def test_each_machine_names_its_demo_job():
    printer, mill = load_machine("corexy_printer"), load_machine("cartesian_mill")
    assert paths.builtin_job(printer).endswith("demo_part.gcode")
    assert paths.builtin_job(mill).endswith("demo_mill.ngc")


def test_a_bad_demo_job_key_is_refused_with_its_name():
    text = open(paths.config_dir() + "/machines/cartesian_mill.yaml").read()
    with pytest.raises(ConfigError, match="machine.demo_job"):
        machine_from_yaml(text.replace("demo_job: demo_mill.ngc", "demo_job: ../etc/passwd"))
    unnamed = machine_from_yaml(text.replace("demo_job: demo_mill.ngc", "demo_job: ''"))
    with pytest.raises(FileNotFoundError, match="machine.demo_job"):
        paths.builtin_job(unnamed)


def test_the_mill_demo_job_is_a_milling_program_inside_the_mill():
    machine = load_machine("cartesian_mill")
    job = paths.builtin_job(machine)
    result = ingest.validate_job(job, machine)
    assert result.ok, result.errors
    text = open(job).read()
    assert "G2" in text and "G3" in text and " E" not in text
    (low, high) = result.bounds_m
    assert all(machine.workspace_min_m[i] <= low[i] and high[i] <= machine.workspace_max_m[i] for i in range(3))
    assert low[2] < 0.0           # it cuts into the stock
    # a helical entry: an arc with a Z word on the same line
    assert any(line.startswith(("G2", "G3")) and " Z" in line for line in text.splitlines())
