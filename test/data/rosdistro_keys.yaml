# rosdep keys and ROS 2 Jazzy packages this workspace's package.xml files name (and the keys one
# might guess for its pip-only modules), as a ros/rosdistro checkout defines them. Written by
#   python tools/rosdistro_keys.py <rosdistro clone>
# (do not edit by hand); read by test/test_package_xml_rosdep.py. Each file's commit is the last
# one that changed it before the checkout's HEAD.
provenance:
  repo: ros/rosdistro
  head_commit: 8468e88ccd523427f9131e39d2af0938f1c298b2
  head_date_utc: '2026-08-22T17:22:07Z'
  files:
    rosdep/python.yaml:
      commit: b045bb798698b128867db5a3a81e515ecf32d38e
      date_utc: '2026-08-14T19:23:58Z'
    rosdep/base.yaml:
      commit: 86734b04f97de54e91450ba05ea1bdd83e6322c0
      date_utc: '2026-08-13T21:09:37Z'
    jazzy/distribution.yaml:
      commit: 59a60b439beeab613f446d41d437d33f30114910
      date_utc: '2026-08-22T17:21:52Z'
rosdep_keys:
  python-pytorch-pip:
    file: rosdep/python.yaml
    ubuntu: pip torch torchvision
  python3-matplotlib:
    file: rosdep/python.yaml
    ubuntu: apt python3-matplotlib
  python3-numpy:
    file: rosdep/python.yaml
    ubuntu: apt python3-numpy
  python3-onnxruntime-pip:
    file: rosdep/python.yaml
    ubuntu: pip onnxruntime
  python3-opencv:
    file: rosdep/python.yaml
    ubuntu: apt python3-opencv
  python3-pymavlink-pip:
    file: rosdep/python.yaml
    ubuntu: pip pymavlink
  python3-pytest:
    file: rosdep/python.yaml
    ubuntu: apt python3-pytest
  python3-pytorch-pip:
    file: rosdep/python.yaml
    ubuntu: pip torch torchvision
  python3-rosbags-pip:
    file: rosdep/python.yaml
    ubuntu: pip rosbags
  python3-ruamel.yaml:
    file: rosdep/python.yaml
    ubuntu: apt python3-ruamel.yaml
  python3-torch:
    file: rosdep/python.yaml
    ubuntu: apt python3-torch
  python3-tqdm:
    file: rosdep/python.yaml
    ubuntu: apt python3-tqdm
  python3-yaml:
    file: rosdep/python.yaml
    ubuntu: apt python3-yaml
ros_packages:
  ament_cmake:
  - ament_cmake
  ament_index:
  - ament_index_python
  common_interfaces:
  - diagnostic_msgs
  - geometry_msgs
  - sensor_msgs
  - std_msgs
  geometry2:
  - tf2_msgs
  launch:
  - launch
  launch_ros:
  - launch_ros
  rcl_interfaces:
  - action_msgs
  - builtin_interfaces
  - rcl_interfaces
  - rosgraph_msgs
  rclpy:
  - rclpy
  rosidl_defaults:
  - rosidl_default_generators
  - rosidl_default_runtime
  vision_msgs:
  - vision_msgs
absent_keys:
- python-lz4
- python-mcap-pip
- python-pymavlink
- python-rosbags-pip
- python3-efficientnet-lite-pytorch-pip
- python3-lz4
- python3-mcap
- python3-mcap-pip
- python3-pymavlink
- python3-zstandard
- python3-zstd
