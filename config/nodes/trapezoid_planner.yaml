trapezoid_planner:
  ros__parameters:
    machine: corexy_printer
    sample_interval_s: 0.001  # setpoint sample interval (drivers interpolate between samples)
    chunk_duration_s: 0.05    # time covered by one /planner/setpoints message
    lead_s: 1.0               # a chunk goes out this long before its first sample is due (bridges need >= 0.05;
                              # the rest is slack for a busy computer)
    replan_period_s: 0.01     # planning cycle (a worker thread); at most lead_s / 2
    halt_latency_s: 0.08      # a halt or a pause replaces the setpoints from this long on: more than the bridges' lead_s (0.05)
    buffer_blocks: 64         # look-ahead planner buffer (GRBL: 16-36; more costs nothing here)
    status_period_s: 0.1
    margin_rule: fixed        # current margin of an adopted model: fixed (limits.model_margin) or model_error
    margin_sigmas: 3.0        # model_error: least over motors of 1 - margin_sigmas x plan_error_a / current limit, in [0.5, 0.95]
