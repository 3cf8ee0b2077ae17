# The point of the planned trajectory the controller tracks at header.stamp
# (flatfloor.runtime.messages.ReferenceState, topic /controller/reference): the planned state
# and the planned input u_ref = [τ, f_0 … f_{n-1}]. Tracking errors are the true (or
# motion-capture) pose against state.
std_msgs/Header header             # stamp: the time on the plan; frame_id "world"
flatfloor_msgs/PlanarState state   # x_ref
float64 torque                     # planned wheel torque [N m]
float64[] forces                   # planned thruster forces [N]
