sim_machine:
  ros__parameters:
    machine: corexy_printer
    port_dir: /tmp/motion_control_sim   # ttyMC_<motor> symlinks and ports.yaml (motion-control run: <run>/sim)
    seed: 0                   # sensor noise and encoder errors
    start_when_enabled: all   # keep still until these drivers are enabled (no end stops: Z would fall)
    setpoint_capacity: 2048   # samples each simulated driver buffers (2 s at 1 kHz: the planner leads by 1 s)
    diagnostics_period_s: 1.0
