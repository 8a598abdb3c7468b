<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneu_ros</name>
  <version>0.1.0</version>
  <description>
    Computational design, fabrication and ROS 2 actuation of soft pneumatic objects: from a rest
    shape and target shapes to chambers, a multi-material frame, printable files and valve timing
    for an Arduino valve array.
  </description>
  <maintainer email="maintainers@pneu-ros.org">pneu_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <depend>rclpy</depend>
  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>shape_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>lifecycle_msgs</depend>
  <depend>action_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>rcl_interfaces</depend>
  <depend>pneu_msgs</depend>

  <!-- The launch file. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <!-- The Python libraries of requirements.txt (which holds the tested pins), by rosdep key:
       python3-NAME where Debian and Ubuntu package the library, python3-NAME-pip where rosdep
       installs it with pip. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-trimesh</exec_depend>
  <exec_depend>python3-charset-normalizer</exec_depend>
  <exec_depend>python3-meshio</exec_depend>
  <exec_depend>python3-tetgen-pip</exec_depend>
  <exec_depend>python3-scikit-sparse-pip</exec_depend>
  <exec_depend>python3-manifold3d-pip</exec_depend>
  <exec_depend>python3-pymcubes-pip</exec_depend>
  <exec_depend>python3-fast-simplification-pip</exec_depend>
  <exec_depend>python3-pymeshlab-pip</exec_depend>
  <exec_depend>python3-libigl-pip</exec_depend>
  <exec_depend>python3-rtree</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
