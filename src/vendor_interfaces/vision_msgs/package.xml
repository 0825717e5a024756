<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vision_msgs</name>
  <!-- The upstream version whose definitions these are (ros-perception/vision_msgs, ROS 2 Jazzy). -->
  <version>4.1.1</version>
  <description>
    Vendored subset of vision_msgs (Classification, ObjectHypothesis, VisionInfo), built only
    when the underlay lacks vision_msgs. Field definitions identical to upstream, so the type
    hashes (RIHS01) match the real package.
  </description>
  <maintainer email="maintainers@rpa-vision.org">rpa-vision maintainers</maintainer>
  <license>Apache License 2.0</license>
  <url type="repository">https://github.com/ros-perception/vision_msgs</url>
  <author email="adam.d.allevato@gmail.com">Adam Allevato</author>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
