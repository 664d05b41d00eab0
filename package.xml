<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>twowheel_ros</name>
  <version>0.1.0</version>
  <description>
    ROS 2 stack for a two-wheeled self-balancing vehicle with a payload-lifting linear
    actuator: MD25, SCA3000 and stepper drivers with register-accurate emulators, a
    physics simulator, an accelerometer-only tilt estimator, PD and LQR balance control,
    and the paper's test scenarios with scoring.
  </description>
  <maintainer email="twowheel-ros@example.com">twowheel_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/*.launch.py; not pip-installable here, so only a real ROS machine runs them -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-smbus2</exec_depend>
  <exec_depend>python3-spidev</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the fault matrix (twowheel_ros.ros.fault_matrix) generates its bad input with it -->
  <exec_depend>python3-hypothesis</exec_depend>
  <!-- PyPI-only (mcap==1.6.0): a '-pip' rosdep key; see README if rosdep lacks it -->
  <exec_depend>python3-mcap-pip</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-sympy</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-catkin-pkg</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
