# The node graph `motion-control run` starts (and launch/motion_control.launch.py on a full ROS
# install): one process per node, in this order, stopped in reverse. Parameter files are relative
# to config/; `parameters` are set on top of them; `motion-control run` adds the machine, the job
# and the bag path.
graph:
  name: printer_trapezoid
  nodes:
    - executable: bag_recorder
      name: bag_recorder
      params_files: [nodes/bag_recorder.yaml]
    - executable: trapezoid_planner
      name: trapezoid_planner
      params_files: [nodes/trapezoid_planner.yaml]
    - executable: gcode_ingest
      name: gcode_ingest
      params_files: [nodes/gcode_ingest.yaml]
