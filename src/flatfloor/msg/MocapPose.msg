# One motion-capture sample (flatfloor.runtime.messages.MocapPose, topic /mocap/pose).
#
# pose.header.stamp is when the sample was taken; the log time of the message is when it
# was delivered (later by the latency). Frame "world". The heading is the yaw of
# pose.pose.orientation. A recording of a real motion-capture system may instead carry a plain
# geometry_msgs/PoseStamped on /mocap/pose: flatfloor reads that too (velocity unknown).
geometry_msgs/PoseStamped pose     # position (z = 0) and orientation as measured
geometry_msgs/TwistStamped twist   # world-frame velocity (linear.x, linear.y) [m/s] and yaw rate (angular.z) [rad/s]
