<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>weed_eval</name>
  <version>0.1.0</version>
  <description>Every measuring and reliability tool of the weedbot graph: the paper's Tables 9-12 (accuracy, pipeline timing, pointing), wls-bench, simulated laser calibration, bad input, faults, soak, and the one-command evaluation report.</description>
  <maintainer email="weedbot@example.com">weedbot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>stereo_msgs</exec_depend>
  <exec_depend>laser_driver</exec_depend>
  <exec_depend>localizer</exec_depend>
  <exec_depend>stereo_depth</exec_depend>
  <exec_depend>weed_bag</exec_depend>
  <exec_depend>weed_bringup</exec_depend>
  <exec_depend>weed_common</exec_depend>
  <exec_depend>weed_detector</exec_depend>
  <exec_depend>weed_graph</exec_depend>
  <exec_depend>weed_msgs</exec_depend>
  <exec_depend>weed_sim</exec_depend>
  <exec_depend>wls_refiner</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>geometry_msgs</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
