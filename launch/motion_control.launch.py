"""Launch the motion_control graph on a full ROS 2 install:

    ros2 launch motion_control motion_control.launch.py machine:=corexy_printer planner:=trapezoid

It starts the nodes of config/graphs/printer_<planner>.yaml, the same graph `motion-control run`
starts (both read it through motion_control.graph.load_graph), with the machine and bag path
given here. Load a job afterwards with
    ros2 service call /gcode_ingest/load_job motion_control_msgs/srv/LoadJob "{path: part.gcode, start: true}"
"""
import os
import time

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from machine_models.config import machine_path
from motion_control.graph import load_graph
from motion_control.paths import config_dir


def _nodes(context):
    machine = machine_path(LaunchConfiguration("machine").perform(context))
    planner = LaunchConfiguration("planner").perform(context)
    bag = LaunchConfiguration("bag").perform(context) or os.path.join(
        "runs", time.strftime("%Y%m%d-%H%M%S"), "bag")
    actions = []
    for spec in load_graph(os.path.join(config_dir(), "graphs", f"printer_{planner}.yaml")):
        parameters = [*spec.params_files, {**spec.parameters, "machine": machine}]
        if spec.executable == "bag_recorder":
            parameters.append({"output": bag})
        actions.append(Node(package="motion_control", executable=spec.executable, name=spec.name,
                            parameters=parameters, output="screen"))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("machine", default_value="corexy_printer"),
        DeclareLaunchArgument("planner", default_value="trapezoid"),
        DeclareLaunchArgument("bag", default_value=""),
        OpaqueFunction(function=_nodes),
    ])
