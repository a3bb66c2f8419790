# One driver_bridge per stepper; the graph sets `motor` (and motion-control run the mode, ports).
/**:
  ros__parameters:
    machine: corexy_printer
    mode: sim                 # sim: the pty sim_machine publishes in sim_port_dir; serial: `port`
    sim_port_dir: /tmp/motion_control_sim
    baud: 921600
    telemetry_rate_hz: 1000.0 # MotorState samples per second
    telemetry_batch: 13       # samples per TELEMETRY frame (the most a frame holds: fewer frames)
    setpoint_interval_s: 0.001   # must equal the planner's sample_interval_s
    lead_s: 0.05              # a chunk arriving later than this before it is due is a fault (a halt on the
                              # path replaces from halt_latency_s = 0.08 s after the request: it must pass)
    start_tolerance_rad: 0.2  # a job starting farther than this from the motor's position is refused
    current_bandwidth_hz: 1000.0
    position_bandwidth_hz: 40.0
    current_decoupling: true  # d-q decoupling and back-EMF feedforward in the current loop (CONFIGURE control_flags)
    watchdog_timeout_s: 1.0   # generous: the graph and the simulated machine share a busy computer
    hold_time_s: 0.5
    heartbeat_interval_s: 0.2
    retransmit_timeout_s: 0.03
    link_timeout_s: 2.0
    reconnect_period_s: 0.5
    state_period_s: 0.05      # MotorState period (each a batch of every sample since the last)
    joint_state_period_s: 0.01   # least JointState period (the latest sample; telemetry frames come every 13 ms)
    diagnostics_period_s: 1.0
    planner_deadline_s: 1.0   # while a job streams, /planner/status (10 Hz) silent this long is a fault (generous:
                              # on a loaded 2-core machine the whole graph stalls for 0.5 s at times)
