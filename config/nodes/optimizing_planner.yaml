optimizing_planner:
  ros__parameters:
    machine: corexy_printer
    sample_interval_s: 0.001  # setpoint sample interval (drivers interpolate between samples)
    chunk_duration_s: 0.05    # time covered by one /planner/setpoints message
    lead_s: 1.0               # a chunk goes out this long before its first sample is due
    replan_period_s: 0.1      # the receding horizon is re-solved at 10 Hz (seed 5.6.2), in a worker thread
    halt_latency_s: 0.08      # a halt or a pause replaces the setpoints from this long on: more than the bridges' lead_s (0.05)
    status_period_s: 0.1
    margin_rule: fixed        # current margin of an adopted model: fixed (limits.model_margin) or model_error
    margin_sigmas: 3.0        # model_error: least over motors of 1 - margin_sigmas x plan_error_a / current limit, in [0.5, 0.95]
    horizon_m: 0.0            # path per horizon; 0: the machine's limits.optimizer_horizon_m (printer 0.5, mill 0.3)
    n_points: 1536            # grid points per horizon: a fixed shape, so one compile at start-up
    max_ds_m: 0.0005          # longest grid step on lines (arcs: by turning, max_turn_deg)
    max_turn_deg: 3.0
    commit_fraction: 0.8      # at most this much of a horizon becomes final per solve; the rest is look-ahead
    solver:
      iterations: 20          # Adam steps per solve, all in one jitted lax.scan
      learning_rate: 0.01
      saturation: softplus    # softplus: within 0.02 A of the exact dq bound; tanh: the seed's eq. 5.6
