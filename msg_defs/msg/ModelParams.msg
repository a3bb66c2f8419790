# The machine model the planners use: motors, axes and kinematics.
# Published (latched) on the model exchange topic; planners adopt a newer version while running.

std_msgs/Header header
uint32 version               # increases with every published model
string machine_name
string origin                # "nominal: <config file>" or "fitted: <recording path>"
string kinematics            # corexy | cartesian | linear
string[] axis_names
string[] actuator_names
float64[] kinematics_matrix  # actuators x axes, row-major: actuator rad = M @ axis m
MotorParams[] motors
AxisParams[] axes
float64 fit_error_a          # RMS error of predicted against measured motor current on held-out
                             # samples of the recording fitted, A (NaN for nominal models)
float64 fit_error_mae_a      # mean absolute error on the same held-out samples, A (NaN for nominal)
float64 prior_error_a        # RMS error of the model the fit started from, same samples, A (NaN for nominal)
float64 prior_error_mae_a    # its mean absolute error, A (NaN for nominal)
uint32 samples_used          # motor current samples fitted (held-out ones not counted)
float64[] plan_error_a       # per actuator (actuator_names order): RMS of the current the drivers'
                             # position loops asked for against this model's prediction from the
                             # setpoints they followed, moving samples of the recording, A (NaN: a
                             # motor that hardly moved; empty for nominal models). The margin rules read it.
                             # After samples_used, not after a float64: an empty
                             # float64[] there is padded by rosbags, not by Fast CDR
string[] fitted_parameters   # what the recording identified, e.g. "motors.a.kt_nm_per_a", "axes.x.coulomb_friction_n"
string[] degenerate          # combinations it could not separate, kept from the prior (e.g. "axes.z.viscous ~ motors.z.kd")
