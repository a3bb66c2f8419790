# The node graph `motion-control run` starts (and launch/motion_control.launch.py on a full ROS
# install), for any machine: one process per node, started together, stopped in reverse order.
# - per_actuator: true makes one node per machine.actuator_names; "{actuator}" is its name.
# - "{planner}" is the planner's executable (run --planner NAME; motion_control/graph.py
#   PLANNER_EXECUTABLES: trapezoid -> trapezoid_planner, optimizer -> optimizing_planner).
# Parameter files are relative to config/; `parameters` are set on top of them (read with YAML 1.2
# booleans: `motor: y` is the string "y"). `motion-control run` adds the machine, the job and the
# bag path, and the drivers: the simulated machine (--driver sim, the default) or serial ports
# (--driver serial --port a=/dev/ttyACM0,...; then sim_machine is not started).
# `nice` (0-19) lowers a node's CPU priority. Only the recorder's: it works from queues and may
# lag, and a restarted recorder's start-up (seconds of CPU) must not starve the nodes that watch
# each other. The planner is not lowered: on a loaded machine a lowered planner starved its own
# status timer past the deadlines. On a real machine give the bridges real-time priority
# (chrt -f, or the launch file's prefix).
graph:
  name: motion_control
  nodes:
    - executable: sim_machine
      name: sim_machine
      params_files: [nodes/sim_machine.yaml]
    - executable: driver_bridge
      name: "driver_bridge_{actuator}"
      per_actuator: true
      params_files: [nodes/driver_bridge.yaml]
      parameters: {motor: "{actuator}"}
    - executable: bag_recorder
      name: bag_recorder
      params_files: [nodes/bag_recorder.yaml]
      nice: 5
    - executable: "{planner}"
      name: "{planner}"
      params_files: ["nodes/{planner}.yaml"]
    - executable: gcode_ingest
      name: gcode_ingest
      params_files: [nodes/gcode_ingest.yaml]
