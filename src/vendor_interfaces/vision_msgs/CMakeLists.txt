# vision_msgs, vendored: the subset of ros-perception/vision_msgs 4.x (ROS 2 Jazzy) that the
# suite uses, built only when the underlay has no vision_msgs (vision_msgs is not on PyPI).
# ./rpa skips this package (colcon --packages-skip) when the underlay provides it; see
# src/vendor_interfaces/README.md.
cmake_minimum_required(VERSION 3.16)
project(vision_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ObjectHypothesis.msg"
  "msg/Classification.msg"
  "msg/VisionInfo.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
