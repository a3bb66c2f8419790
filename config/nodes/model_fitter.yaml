# model_fitter: refits the planner's model from the machine's ordinary work (docs/refitting.md).
model_fitter:
  ros__parameters:
    machine: corexy_printer
    window_s: 60.0              # sliding window of operation fitted (host time of the MotorState stamps)
    min_moving_samples: 3000    # minimum excitation: moving motor samples (1 kHz, all motors) in the window
    refit_period_s: 10.0        # automatic refits; 0: only on /model_fitter/refit (std_srvs/Trigger)
    motion_source: encoder      # encoder | setpoint | observer: the motion paired with the current
    min_speed_rad_s: 1.0        # motor samples slower than this are not fitted
    prior_relative_std: 0.0     # > 0: the current model enters the fit as a prior, +- this fraction
    min_improvement: 0.0        # the held-out RMS current error must drop by this fraction to publish
    max_relative_std: 0.5       # a fitted value with a larger standard deviation (fraction of it) is refused
    output_dir: ""              # accepted models as machine YAML + report in <output_dir>/model-v<version>/
