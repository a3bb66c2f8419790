gcode_ingest:
  ros__parameters:
    machine: corexy_printer
    start: true               # stream a valid job as soon as it is loaded
    chunk_segments: 200       # segments per /job/trajectory message
    window_chunks: 4          # chunks ahead of the newest one the planner has taken in
    resend_s: 1.0             # unacknowledged chunks go out again after this long (a reader that matched late lost them)
    chordal_tolerance_m: 2.0e-6   # arc linearisation (GRBL/LinuxCNC default 0.002 mm)
    homing: start             # G28 = rapid to the machine's start position; error = refuse G28
    current_scale: 1.0        # effort fractions carried to the optimizing planner
    didt_scale: 1.0
    path_feed_m_s: 0.05       # feed for jobs arriving as nav_msgs/Path on /job/path
    status_period_s: 0.5
    planner_deadline_s: 1.0   # /planner/status silent this long fails the job (generous: the planner stalls 0.5 s at times here)
