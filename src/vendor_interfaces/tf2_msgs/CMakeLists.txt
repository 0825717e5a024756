# tf2_msgs, vendored: the interface definitions of ros2/geometry2's tf2_msgs (ROS 2 Jazzy),
# built only when the underlay has no tf2_msgs (tf2_msgs is not on PyPI). ./rpa skips this
# package (colcon --packages-skip) when the underlay provides it; see
# src/vendor_interfaces/README.md.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  "srv/FrameGraph.srv"
  "action/LookupTransform.action"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
