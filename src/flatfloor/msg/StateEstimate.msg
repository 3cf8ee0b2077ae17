# The observer's state estimate and its covariance (flatfloor.runtime.messages.StateEstimate,
# topic /observer/estimate).
#
# odometry: as for flatfloor_msgs/PlatformState, with the covariances ROS tools read:
# pose.covariance over (x, y, z, roll, pitch, yaw) holds the x, y and θ block; twist.covariance
# over (vx, vy, vz, wx, wy, wz) holds the velocity block rotated into base_link. Cross terms
# between pose and twist, and everything about the wheel, are only in covariance below.
nav_msgs/Odometry odometry
flatfloor_msgs/PlanarState state
float64[49] covariance  # 7 × 7, row major, over the fields of state in order [SI units²]
