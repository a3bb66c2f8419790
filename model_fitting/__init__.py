"""Model fitting: characterisation routines (what to run on the machine) and the fits that read
their recordings (seed 5.5). The model side of every fit is machine_models, unchanged: the
functions the planners and the simulator use. Only the *_node.py files import rclpy."""
