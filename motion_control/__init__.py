"""motion_control: the command line, the run orchestration and ROS node support."""
