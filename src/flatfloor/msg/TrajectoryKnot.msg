# One knot of a planned trajectory (see flatfloor_msgs/Trajectory).
float64 t                               # time on the plan [s]
flatfloor_msgs/PlanarState state        # x at t
flatfloor_msgs/PlanarState derivative   # ẋ at t (the fields are the rates of state's fields)
float64 torque                          # planned wheel torque [N m]
float64[] forces                        # planned thruster forces [N]
