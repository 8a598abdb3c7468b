cmake_minimum_required(VERSION 3.16)
project(pneu_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(shape_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Design.msg"
  "msg/PoseTarget.msg"
  "msg/ChamberPressures.msg"
  "msg/ValveCommand.msg"
  "msg/ValveState.msg"
  "msg/LinkStatus.msg"
  "msg/PredictedSurface.msg"
  "msg/VolumeCurve.msg"
  "srv/Simulate.srv"
  "srv/GetVolumeCurves.srv"
  "action/Design.action"
  "action/PlaySequence.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs shape_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
