# Motor torque command for the reaction wheel (flatfloor.runtime.messages.WheelCommand, topic
# /cmd/wheel), held until the next command. The motor torque τ accelerates the wheel and
# reacts on the body with −τ (paper eq. (1)).
std_msgs/Header header   # stamp: when the command takes effect; frame_id "base_link"
float64 torque           # τ [N m], within the wheel's torque limit
