# The platform's full state (flatfloor.runtime.messages.PlatformState; in simulation the truth,
# topic /truth/state).
#
# odometry is the state as ROS tools expect it (REP 105): header.frame_id "world",
# child_frame_id "base_link", the twist expressed in base_link, zero covariance (exact).
# state holds the same state exactly as flatfloor uses it: the heading not wrapped, the
# velocity in the world frame, and the reaction-wheel speed, which Odometry has no field for.
# Readers that only know nav_msgs/Odometry lose nothing but the wheel speed and the laps.
nav_msgs/Odometry odometry
flatfloor_msgs/PlanarState state
