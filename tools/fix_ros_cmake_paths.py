"""Point the ROS wheels' exported CMake include paths at this interpreter.

The PyPI ROS 2 wheels carry two include directories from the machine that built them
(/opt/python/cp311-cp311/...). CMake refuses to configure an interface package against them,
so rewrite them to this Python's include dir and numpy's. Idempotent.
"""
import pathlib
import sys
import sysconfig

import numpy

BUILD_MACHINE_PYTHON_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
BUILD_MACHINE_NUMPY_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"


def main(venv: str) -> int:
    replacements = {
        BUILD_MACHINE_PYTHON_INCLUDE: sysconfig.get_paths()["include"],
        BUILD_MACHINE_NUMPY_INCLUDE: numpy.get_include(),
    }
    changed = 0
    for path in pathlib.Path(venv, "share").glob("*/cmake/*.cmake"):
        text = path.read_text()
        new = text
        for old, replacement in replacements.items():
            new = new.replace(old, replacement)
        if new != text:
            path.write_text(new)
            changed += 1
    print(f"fix_ros_cmake_paths: rewrote {changed} CMake files")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
