# rosdep key names and ROS 2 Jazzy package names this workspace's package.xml files may use, copied
# (names only, not the files) from the real ros/rosdistro repository, for test/test_package_xml_rosdep.py.
#
# Read through the session's code-index tool (read_file on repo ros/rosdistro) on 2026-12-18 (UTC):
#   rosdep/python.yaml       commit 000730dc5f916eb05b15d3f183bd1c17bf1b4722 (233588 characters; read
#                            from offset 48000 to the end, i.e. every python-* key from python-gst on
#                            and every python3-* key)
#   jazzy/distribution.yaml  commit 0006cdad667d515a8328dae16964acbaf8fe1ad7 (the repositories listed
#                            under `ros_packages` below, each read with its `release: packages:` list)
#   rosdep/base.yaml         commit 8f8e55cd3a6f055e591c8911156d447c3fcc5595 listed, not needed: no
#                            key below is defined there
# To add a key: look it up in those files (or a newer rosdistro), add it here with what it installs
# on Ubuntu, and keep this header's commits current.
provenance:
  repo: ros/rosdistro
  date_utc: "2026-12-18"
  python_yaml_commit: 000730dc5f916eb05b15d3f183bd1c17bf1b4722
  distribution_yaml_commit: 0006cdad667d515a8328dae16964acbaf8fe1ad7
  base_yaml_commit: 8f8e55cd3a6f055e591c8911156d447c3fcc5595

# key -> what rosdistro installs for it on Ubuntu (apt package, or "pip <names>")
python_yaml_keys:
  python3-numpy: apt python3-numpy
  python3-yaml: apt python3-yaml
  python3-matplotlib: apt python3-matplotlib
  python3-opencv: apt python3-opencv
  python3-tqdm: apt python3-tqdm
  python3-pytest: apt python3-pytest
  python3-ruamel.yaml: apt python3-ruamel.yaml
  python3-onnxruntime-pip: pip onnxruntime
  python-pymavlink: pip pymavlink
  # python3-pytorch-pip is only an alias of this one (anchor migrate_eol_2025_04_30_python3_pytorch_pip)
  python-pytorch-pip: pip torch, torchvision

# Names that look like keys but are NOT defined in python.yaml at the commit above (checked in the
# sorted key list where each would sit). A package.xml must not use them: rosdep would fail.
absent_keys:
  - python3-pymavlink-pip   # the issue's guess; the real key is python-pymavlink
  - python3-pymavlink
  - python3-rosbags-pip     # rosbags has no key at all
  - python-rosbags-pip
  - python3-torch           # torch: python-pytorch-pip
  - python3-mcap-pip        # mcap (Python): no key
  - python-mcap-pip
  - python3-lz4             # lz4 (Python): no key
  - python-lz4
  - python3-zstandard       # zstandard / backports.zstd: no key
  - python3-efficientnet-lite-pytorch-pip

# jazzy/distribution.yaml: repository -> the packages it releases (only the repositories we use)
ros_packages:
  ament_cmake: [ament_cmake, ament_cmake_python, ament_cmake_pytest]
  ament_index: [ament_index_cpp, ament_index_python]
  common_interfaces: [actionlib_msgs, common_interfaces, diagnostic_msgs, geometry_msgs, nav_msgs, sensor_msgs,
                      sensor_msgs_py, shape_msgs, std_msgs, std_srvs, stereo_msgs, trajectory_msgs, visualization_msgs]
  geometry2: [tf2, tf2_msgs, tf2_ros, tf2_ros_py]
  launch: [launch, launch_xml, launch_yaml]
  launch_ros: [launch_ros, ros2launch]
  rcl_interfaces: [action_msgs, builtin_interfaces, composition_interfaces, lifecycle_msgs, rcl_interfaces,
                   rosgraph_msgs, service_msgs, statistics_msgs, type_description_interfaces]
  rclpy: [rclpy]
  rosidl_defaults: [rosidl_default_generators, rosidl_default_runtime]
  vision_msgs: [vision_msgs]
