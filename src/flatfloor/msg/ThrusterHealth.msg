# Which thrusters the tracker uses (flatfloor.messages.types.ThrusterHealth, topic
# /controller/thruster_health): its fault isolation, published when it changes.
#
# Entry i is thruster i of the platform description, as in flatfloor_msgs/ThrusterCommand.
std_msgs/Header header   # stamp: when the isolation was decided; frame_id "base_link"
bool[] usable            # one per thruster: false = found failed, no longer commanded
