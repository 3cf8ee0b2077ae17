# A planned trajectory (flatfloor.runtime.messages.PlannedTrajectory, topic
# /planner/trajectory): knots in time order. Between knots the state is the cubic Hermite
# interpolant of (state, derivative) and the input is held first-order (linear).
std_msgs/Header header                  # stamp: when it was published; frame_id "world"
flatfloor_msgs/TrajectoryKnot[] knots
