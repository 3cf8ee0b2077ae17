# What the simulated actuators delivered since the start of the run (topic /plant/stats, the
# truth): the figures behind metrics.json's impulse_Ns, valve_open_s, wheel_saturated_s,
# gas_used_kg and endurance_s. A recording from the real platform has no such topic; flatfloor
# then estimates them from the commands.
std_msgs/Header header   # stamp: the time the sums reach
float64 impulse          # thrust impulse delivered, all thrusters [N s]
float64 valve_open       # valve-open time summed over the thrusters [s]
float64 wheel_saturated  # time the reaction wheel spent at its speed limit [s]
float64 gas_used         # gas drawn from the thrusters' tank [kg]
float64 gas_usable       # gas a filled tank delivers [kg] (0: not known)
