"""Where the package's shared files are: the ament share directory on a ROS install (colcon or
pip data_files), or the source tree for an editable install."""
from __future__ import annotations

import os
import sys

PACKAGE = "motion_control"
_SOURCE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def share_dir() -> str:
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(get_package_share_directory(PACKAGE))
    except Exception:  # not on an ament index: pip install or source tree
        pass
    candidates += [os.path.join(sys.prefix, "share", PACKAGE), _SOURCE_ROOT]
    for candidate in candidates:
        if os.path.isdir(os.path.join(candidate, "config")):
            return candidate
    raise FileNotFoundError(f"no config/ found for {PACKAGE} in: {', '.join(candidates)}")


def config_dir() -> str:
    return os.path.join(share_dir(), "config")


def data_dir() -> str:
    """motion_planner's package data: the built-in demo jobs."""
    return os.path.join(_SOURCE_ROOT, "motion_planner", "data")


def builtin_job(machine=None) -> str:
    """The machine's built-in demo job (machine.demo_job; the printer's without a machine).
    FileNotFoundError names the key when the machine has none or names a missing file."""
    if machine is None:
        return os.path.join(data_dir(), "demo_part.gcode")
    if not machine.demo_job:
        raise FileNotFoundError(f"machine {machine.name}: no built-in job (machine.demo_job); give --job FILE")
    path = os.path.join(data_dir(), machine.demo_job)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"machine {machine.name}: machine.demo_job: no file {path}")
    return path
