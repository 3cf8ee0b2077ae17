# flatfloor_msgs: flatfloor's own ROS 2 message types (the .msg files beside this file) and
# services (srv/*.srv; rosidl adds their service_msgs dependency itself).
# Copy or link this folder into a ROS 2 workspace's src/ and build it with colcon.
cmake_minimum_required(VERSION 3.8)
project(flatfloor_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(nav_msgs REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME}
  "PlanarState.msg"
  "PlatformState.msg"
  "StateEstimate.msg"
  "MocapPose.msg"
  "ThrusterCommand.msg"
  "ThrusterHealth.msg"
  "WheelCommand.msg"
  "ControlRequest.msg"
  "Reference.msg"
  "TrajectoryKnot.msg"
  "Trajectory.msg"
  "PlantStats.msg"
  "NodeEvents.msg"
  "srv/PlanTrajectory.srv"
  DEPENDENCIES std_msgs geometry_msgs nav_msgs
)
ament_package()
