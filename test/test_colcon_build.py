"""The same tree builds with colcon as on a full ROS 2 Jazzy install: the interface package and
the ament_python package, console scripts where `ros2 run` looks, config in the share dir."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
VENV = Path(sys.prefix)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    if shutil.which("colcon", path=str(VENV / "bin")) is None:
        pytest.fail("colcon is not installed in the venv (requirements.txt pins it)")
    root = tmp_path_factory.mktemp("colcon_ws")
    env = dict(os.environ, CMAKE_PREFIX_PATH=str(VENV), AMENT_PREFIX_PATH=str(VENV),
               PATH=f"{VENV / 'bin'}{os.pathsep}{os.environ['PATH']}")
    completed = subprocess.run(
        [str(VENV / "bin" / "colcon"), "build", "--base-paths", str(REPO), str(REPO / "msg_defs"),
         "--build-base", str(root / "build"), "--install-base", str(root / "install"),
         "--cmake-args", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"],
        cwd=root, env=env, capture_output=True, text=True, timeout=900)
    assert completed.returncode == 0, completed.stdout[-3000:] + completed.stderr[-3000:]
    return root / "install"


def sourced(install: Path, command: str) -> subprocess.CompletedProcess:
    """Run command in bash after sourcing the workspace, as a ROS user would."""
    return subprocess.run(["bash", "-c", f"source {install}/setup.sh && {command}"], cwd="/",
                          capture_output=True, text=True, timeout=120)


def test_both_packages_build(workspace):
    assert (workspace / "motion_control_msgs" / "share" / "motion_control_msgs" / "msg" / "SetpointChunk.msg").is_file()
    share = workspace / "motion_control" / "share" / "motion_control"
    assert (share / "config" / "machines" / "corexy_printer.yaml").is_file()
    assert (share / "launch" / "motion_control.launch.py").is_file()


def test_nodes_are_where_ros2_run_looks(workspace):
    scripts = workspace / "motion_control" / "lib" / "motion_control"
    for node in ("gcode_ingest", "trapezoid_planner", "bag_recorder", "motion-control"):
        assert os.access(scripts / node, os.X_OK), node


def test_installed_node_runs_and_validates(workspace):
    ingest = workspace / "motion_control" / "lib" / "motion_control" / "gcode_ingest"
    completed = sourced(workspace, f"{ingest} --ros-args -p machine:=no_such_machine")
    assert completed.returncode == 2
    assert "no_such_machine" in completed.stderr


def test_installed_package_finds_its_share_dir(workspace):
    completed = sourced(workspace, f"{sys.executable} -c 'import motion_control.paths as p; print(p.config_dir())'")
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.strip() == str(workspace / "motion_control" / "share" / "motion_control" / "config")
