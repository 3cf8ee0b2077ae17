# What one node reports happened since its previous report (faults, a wheel at its speed
# limit, rejected measurements): flatfloor.messages.types.NodeEvents, on /NODE/events
# (e.g. /plant/events). events.json of a run collects them.
std_msgs/Header header   # stamp: the tick the node reported them in
string source            # the node's name
float64[] t              # when each happened [s since the start of the run]
string[] event           # what happened, one line each
