<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fjr_control</name>
  <version>0.1.0</version>
  <description>Adaptive sliding control of a single-link flexible-joint robot with the function approximation technique (FAT): controller node, simulated rig, recorder and analysis.</description>
  <maintainer email="maintainers@fjr-control.invalid">fjr_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every ROS package the code imports (test/test_package_xml.py checks the list against the imports). -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <!-- Python libraries, by their rosdep keys (ros/rosdistro rosdep/python.yaml). -->
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- fjr tune (Optuna), and the scheduler option of tune and sweep (Dask distributed). -->
  <exec_depend>python3-optuna</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <!-- rosdep knows no system package of rosbags: this key installs it with pip. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- fjr export's MCAP writer: rosdep has no key of mcap itself; this key's pip package depends on it. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
