<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flatfloor_msgs</name>
  <version>0.1.0</version>
  <description>Message types of flatfloor (air-bearing platforms on flat-floor testbeds): thruster
    and wheel commands, control requests, references, trajectories, states and estimates, and the
    planner's service (srv/PlanTrajectory.srv). Build this folder in a ROS 2 workspace to play
    and echo flatfloor's MCAP logs with ros2 bag and to call the planner.</description>
  <maintainer email="flatfloor@example.invalid">flatfloor</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
