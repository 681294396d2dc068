<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hasel_ssm_ros</name>
  <version>0.1.0</version>
  <description>
    Slow-manifold (SM) and adiabatic spectral-submanifold (aSSM) reduced-order
    modelling of HASEL artificial muscles, with analytic plants, metrics and
    offline benchmarks, packaged for ROS 2 Jazzy.
  </description>
  <maintainer email="maintainers@hasel-ssm-ros.example">hasel_ssm_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hasel_ssm_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosbags (pure-Python rosbag2 reader/writer, pinned in requirements.txt) has no
       rosdep key: install it with pip, e.g. `pip install rosbags==0.11.9`. -->

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
