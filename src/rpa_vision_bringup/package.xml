<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rpa_vision_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the rpa-vision suite: configuration, process runner, simulated flight, recording and post-flight analysis, deployment.</description>
  <maintainer email="maintainers@rpa-vision.org">rpa-vision maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rpa_common</exec_depend>
  <exec_depend>rpa_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <!-- the recorder imports the message classes of its default topic types by name at run time -->
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- config/pi_vps.yaml starts their executables (sim_flight, which also does, moved to rpa_sim) -->
  <exec_depend>rpa_camera</exec_depend>
  <exec_depend>rpa_vps</exec_depend>
  <exec_depend>rpa_mavlink_bridge</exec_depend>
  <!-- launch/*.launch.py (ros2 launch on an apt install; not on PyPI, unused by ./rpa) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- optional, only to read bags with lz4 / zstd chunks (no rosdep key): pip lz4, backports.zstd -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>python3-opencv</test_depend>
  <!-- mcap (an MCAP reader independent of ours): no rosdep key (pip only, requirements.in) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
