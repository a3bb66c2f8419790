# The node graph `motion-control run` starts (and launch/motion_control.launch.py on a full ROS
# install): one process per node, in this order, stopped in reverse. Parameter files are relative
# to config/; `parameters` are set on top of them; `motion-control run` adds the machine, the job
# and the bag path, and the drivers: the simulated machine (--driver sim, the default) or serial
# ports (--driver serial --port a=/dev/ttyACM0,...; then sim_machine is not started).
graph:
  name: printer_trapezoid
  nodes:
    - executable: sim_machine
      name: sim_machine
      params_files: [nodes/sim_machine.yaml]
    - executable: driver_bridge
      name: driver_bridge_a
      params_files: [nodes/driver_bridge.yaml]
      parameters: {motor: a}
    - executable: driver_bridge
      name: driver_bridge_b
      params_files: [nodes/driver_bridge.yaml]
      parameters: {motor: b}
    - executable: driver_bridge
      name: driver_bridge_z
      params_files: [nodes/driver_bridge.yaml]
      parameters: {motor: z}
    - executable: driver_bridge
      name: driver_bridge_e
      params_files: [nodes/driver_bridge.yaml]
      parameters: {motor: e}
    - executable: bag_recorder
      name: bag_recorder
      params_files: [nodes/bag_recorder.yaml]
    - executable: trapezoid_planner
      name: trapezoid_planner
      params_files: [nodes/trapezoid_planner.yaml]
    - executable: gcode_ingest
      name: gcode_ingest
      params_files: [nodes/gcode_ingest.yaml]
