<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>weed_bringup</name>
  <version>0.1.0</version>
  <description>weedbot bring-up: the graph runner (launch from one YAML file), bag record/play/info for rosbag2 MCAP bags, relay and topic monitor nodes, the live view and Foxglove bridge, and the main replay job.</description>
  <maintainer email="weedbot@example.com">weedbot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>stereo_msgs</exec_depend>
  <exec_depend>laser_driver</exec_depend>
  <exec_depend>localizer</exec_depend>
  <exec_depend>stereo_depth</exec_depend>
  <exec_depend>weed_bag</exec_depend>
  <exec_depend>weed_common</exec_depend>
  <exec_depend>weed_detector</exec_depend>
  <exec_depend>weed_graph</exec_depend>
  <exec_depend>weed_msgs</exec_depend>
  <exec_depend>wls_refiner</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>diagnostic_msgs</test_depend>
  <test_depend>geometry_msgs</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
