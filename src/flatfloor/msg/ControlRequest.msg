# The feedback controller's continuous request u = [τ, f_0 … f_{n-1}] for the relaxed model
# (flatfloor.runtime.messages.ControlRequest, topic /controller/request), before the modulator
# turns the forces into on/off valve commands.
std_msgs/Header header   # stamp: controller tick; frame_id "base_link"
float64 torque           # wheel motor torque τ [N m]
float64[] forces         # thruster forces [N], one per thruster, in [0, f_i] after allocation
