cmake_minimum_required(VERSION 3.8)
project(motion_control_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AxisParams.msg"
  "msg/JobStatus.msg"
  "msg/ModelParams.msg"
  "msg/MotorParams.msg"
  "msg/MotorState.msg"
  "msg/PlannerStatus.msg"
  "msg/SetpointChunk.msg"
  "msg/TargetTrajectory.msg"
  "srv/CommandCurrent.srv"
  "srv/LoadJob.srv"
  "srv/MeasureMotor.srv"
  "srv/SetFeedOverride.srv"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
