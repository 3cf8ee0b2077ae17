# Valve commands of the platform's on/off thrusters (flatfloor.runtime.messages.ThrusterCommand,
# topic /cmd/thrusters), held until the next command.
#
# Entry i is thruster i of the platform description (position, direction and force in the body
# frame; the ESA platform's eight in flatfloor DESIGN §1). An open valve gives the thruster's
# full force along its direction.
std_msgs/Header header   # stamp: when the commands take effect; frame_id "base_link"
bool[] on                # one per thruster: true = valve open
