"""motion_control: an ament_python package (also a plain pip-installable Python project)."""
import glob
import os

from setuptools import find_packages, setup

PACKAGE = "motion_control"


def share(subdir):
    """data_files entries that install subdir/** under share/motion_control/subdir."""
    entries = {}
    for path in glob.glob(os.path.join(subdir, "**", "*"), recursive=True):
        if os.path.isfile(path):
            entries.setdefault(os.path.join("share", PACKAGE, os.path.dirname(path)), []).append(path)
    return sorted(entries.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[
        "motion_control", "motion_control.*",
        "motion_planner", "motion_planner.*",
        "machine_models", "machine_models.*",
        "motor_driver_bridge", "motor_driver_bridge.*",
        "model_fitting", "model_fitting.*",
        "recording", "recording.*",
    ]),
    package_data={"motion_planner": ["data/*.gcode", "data/*.ngc"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *share("config"),
        *share("launch"),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="motion_control maintainers",
    maintainer_email="maintainers@motion-control.dev",
    description="G-code to motion with fitted machine models on ROS 2 Jazzy.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "motion-control = motion_control.cli:main",
            "gcode_ingest = motion_planner.gcode_ingest_node:main",
            "trapezoid_planner = motion_planner.trapezoid_planner_node:main",
            "optimizing_planner = motion_planner.optimizing_planner_node:main",
            "bag_recorder = recording.bag_recorder_node:main",
            "sim_machine = motor_driver_bridge.sim_machine_node:main",
            "driver_bridge = motor_driver_bridge.driver_bridge_node:main",
            "model_fitter = model_fitting.model_fitter_node:main",
            "bag_replay = recording.bag_replay_node:main",
        ],
    },
)
