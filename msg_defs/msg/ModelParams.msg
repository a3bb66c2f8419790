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
float64 fit_error_a          # RMS current residual of the fit, A (NaN for nominal models)
