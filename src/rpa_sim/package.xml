<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rpa_sim</name>
  <version>0.1.0</version>
  <description>Stand-ins for the world, in one home: the renderer and trajectories, the simulated camera source (registered with camera_node as source:=sim), the autopilot stand-in (sim_autopilot), synthetic calibration views, and sim_flight (./rpa sim). Nothing that flies depends on it.</description>
  <maintainer email="maintainers@rpa-vision.org">rpa-vision maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rpa_common</exec_depend>
  <exec_depend>rpa_interfaces</exec_depend>
  <exec_depend>rpa_camera</exec_depend>
  <exec_depend>rpa_mavlink_bridge</exec_depend>
  <!-- sim_flight runs the bring-up runner, the recorder, the flight monitor and the analysis -->
  <exec_depend>rpa_vision_bringup</exec_depend>
  <!-- sim_flight starts vps_node; the SITL camera puts the camera on the vehicle through vps's own frame chain -->
  <exec_depend>rpa_vps</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <!-- pip pymavlink: python3-pymavlink-pip (rosdistro #52833, 2026-07-22; python-pymavlink went in #51719) -->
  <exec_depend>python3-pymavlink-pip</exec_depend>
  <!-- the SITL flight's trajectory plot -->
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
