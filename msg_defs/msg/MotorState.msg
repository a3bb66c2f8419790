# A batch of a driver's internal state samples (seed table 5.2), oldest first.
# Every array has the same length. Driver timestamps are the driver's own clock.

std_msgs/Header header       # stamp: host time the batch was received
string actuator_name
uint32 sequence              # batch number from this driver, counting from 0
bool clock_offset_known      # false until the bridge has scheduled a setpoint stream
int64 clock_offset_ns        # ROS time of a sample = timestamp_us * 1000 + clock_offset_ns: the
                             # mapping the bridge scheduled its last stream with (exact for its samples)
uint64[] timestamp_us        # driver time of each sample, microseconds
uint16[] encoder_raw         # raw encoder reading, 14 bit
float64[] maxl_position      # interpolated setpoint position, rad
float32[] maxl_velocity      # rad/s
float32[] maxl_accel         # rad/s^2
float32[] maxl_jerk          # rad/s^3
float64[] obsv_position      # observer (Kalman) estimate of unwrapped position, rad
float32[] obsv_velocity      # rad/s
float32[] obsv_accel         # rad/s^2
float32[] vcc_rails          # measured supply voltage, V
float32[] vcc_d              # voltage applied on the d axis, V
float32[] vcc_q              # voltage applied on the q axis, V
float32[] cur_cmd            # current target from the position/velocity loop, A
float32[] cur_d              # measured d-axis current, A
float32[] cur_q              # measured q-axis current, A
float32[] cur_q_avg          # mean q current over the position tick that starts at the sample, A
                             # (what made the torque; NaN from a protocol 1.2 driver)
