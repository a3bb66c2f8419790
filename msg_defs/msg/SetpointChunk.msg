# Time-sampled actuator setpoints, the planner's output. All SI units.
# Sample i is due at start_time + i * sample_interval_s.

std_msgs/Header header
string job_id
uint32 sequence              # chunk number within the job, counting from 0
builtin_interfaces/Time start_time
float64 sample_interval_s    # s
string[] actuator_names      # columns of the arrays below
float64[] positions          # samples x actuators, row-major, rad
float64[] velocities         # rad/s
float64[] accelerations      # rad/s^2
uint32[] source_line         # per sample: job line being executed (0 while dwelling at rest)
bool end_of_job              # the last chunk of the job; its last sample is at rest
bool replace_from_start      # these samples replace every sample sent for start_time and later
                             # (a stop replanned along the path); start_time must lie on the
                             # job's sample grid, after the sample the drivers execute now
