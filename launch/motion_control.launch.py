"""Launch the motion_control graph on a full ROS 2 install:

    ros2 launch motion_control motion_control.launch.py machine:=cartesian_mill [planner:=trapezoid]

It starts the nodes of config/graphs/motion_control.yaml for the machine, the same graph
`motion-control run` starts (both expand it through motion_control.graph.load_graph: one
driver_bridge per machine.actuator_names, the planner's executable by name), with the machine and
bag path given here. Every node watches its parent (motion_control/ros/spin.py), so none outlives
the launch process. Load a job afterwards with
    ros2 service call /gcode_ingest/load_job motion_control_msgs/srv/LoadJob "{path: part.gcode, start: true}"
"""
import os
import tempfile
import time

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from machine_models.config import load_machine, machine_path
from motion_control.graph import default_graph, load_graph, write_parameters_file


def _nodes(context):
    machine = machine_path(LaunchConfiguration("machine").perform(context))
    planner = LaunchConfiguration("planner").perform(context)
    bag = LaunchConfiguration("bag").perform(context) or os.path.join(
        "runs", time.strftime("%Y%m%d-%H%M%S"), "bag")
    actions = []
    folder = tempfile.mkdtemp(prefix="motion_control_launch_")
    for spec in load_graph(default_graph(), load_machine(machine).actuator_names, planner):
        extra = {**spec.parameters, "machine": machine}
        if spec.executable == "bag_recorder":
            extra["output"] = bag
        # Our own parameter file with every string quoted: launch_ros writes a dict's plain
        # strings unquoted, and rcl would read a motor named y or on as a boolean.
        own = write_parameters_file(extra, os.path.join(folder, f"{spec.name}.yaml"))
        parameters = [*spec.params_files, own]
        actions.append(Node(package="motion_control", executable=spec.executable, name=spec.name,
                            parameters=parameters, output="screen",
                            prefix=f"nice -n {spec.nice}" if spec.nice else None))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("machine", default_value="corexy_printer"),
        DeclareLaunchArgument("planner", default_value="optimizer"),   # as motion-control run
        DeclareLaunchArgument("bag", default_value=""),
        OpaqueFunction(function=_nodes),
    ])
