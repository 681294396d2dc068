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
  <!-- The address every commit of this repository is made with; the repository names no
       public host, so the <url>s below sit on the same reserved .example domain and must be
       replaced where the repository is published. -->
  <maintainer email="maintainers@users.noreply.haselssmros.example">hasel_ssm_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <url type="website">https://haselssmros.example/hasel_ssm_ros</url>
  <url type="repository">https://haselssmros.example/hasel_ssm_ros.git</url>
  <url type="bugtracker">https://haselssmros.example/hasel_ssm_ros/issues</url>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>hasel_ssm_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the main job (bench.workflow) and the benchmarks plot -->
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags (pure-Python rosbag2 reader/writer, pinned in requirements.txt): its rosdep
       key installs it with pip -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- ruamel.yaml (rosbags' own YAML library): io.bag_storage writes metadata.yaml as rosbags
       does -->
  <exec_depend>python3-ruamel.yaml</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
