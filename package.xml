<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vineyard_nav</name>
  <version>0.1.0</version>
  <description>GPS-free NMPC row navigation in vineyards from one RGB-D camera: row fitting,
    NMPC (CasADi + IPOPT), target approach, fallback controller and a py_trees supervisor.</description>
  <maintainer email="vineyard-nav@example.org">vineyard_nav developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every runtime dependency by its rosdep key, so that
       rosdep install --from-paths src --ignore-src -y
       installs what the nodes, the CLI and the launch file import on a rover. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>py_trees</exec_depend>
  <!-- Not packaged by apt: rosdep installs them with pip (requirements/rover.txt lists the
       same two for a machine without rosdep). -->
  <exec_depend>casadi-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- Open3D serves only the built-in simulator and the paper's literal baseline, which
       import it lazily; the nodes never do, so a rover does not need it. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
