<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>contwrench_ros</name>
  <version>0.1.0</version>
  <description>
    Intrinsic wrench estimation for multi-segment continuum robots
    (Xu and Simaan, IEEE T-RO 2010): the tip wrench is estimated from the
    axial forces measured on the backbones. Provides a numpy/scipy core,
    ROS 2 nodes (wrench_estimator, load_cell_sim, haptic_bridge) and the
    contwrench command line tool.
  </description>
  <maintainer email="maintainer@contwrench.dev">contwrench maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags (bag reading/writing without rosbag2) is a pip dependency:
       `pip install rosbags`. It has no rosdep key, so it is not listed here. -->
  <!-- numba (optional, pip: requirements.txt) compiles the Cosserat rod's shooting
       kernels; without it the rod model runs on numpy, 10-100x slower, and says so. -->
  <!-- Optional, for `contwrench process DIR` (many recordings): tqdm draws its progress bar
       (without it, no bar), Dask distributed runs it on a cluster (the scheduler option; without it,
       local worker processes). pip: `pip install 'contwrench_ros[archive]'` or
       requirements.txt. -->
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>rosgraph_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
