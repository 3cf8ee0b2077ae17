# A truth plant with the model errors a real platform has, to study the drop from simulation
# to hardware that the paper reports (Table 2: 3.3 cm in simulation, 32.5 cm / 44.4 cm on the
# platform). The controller keeps the nominal `platform:`; only the `plant:` is off.
# Use: flatfloor run line --config configs/hardware_like.yaml
plant:
  mass: 228.3              # +3 % (payload, cabling, air in the tanks)
  inertia: 12.95           # +6 %
  wheel_inertia: 0.047
  # per-thruster thrust: regulator pressure and nozzle differences (±8 %)
  thruster_force_scale: [0.94, 1.05, 0.97, 1.08, 0.92, 1.03, 1.06, 0.95]
  # thrust vector misalignment [deg]
  thruster_angle_error_deg: [2.0, -1.5, 3.0, -2.5, 1.0, -3.0, 2.5, -1.0]
  # centre of mass offset and mounting tolerance seen as thruster position errors [m]
  thruster_position_error:
    - [0.01, 0.005]
    - [0.01, 0.005]
    - [0.005, 0.01]
    - [0.005, 0.01]
    - [0.01, -0.005]
    - [0.01, -0.005]
    - [-0.005, 0.01]
    - [-0.005, 0.01]
  valve_delay: [0.02, 0.015]   # [s] opening, closing
  wheel_friction_viscous: 0.0005   # [N m s/rad]
  wheel_friction_coulomb: 0.01     # [N m]

floor:
  map: default
  contact: pads

sensors:
  latency: 0.03            # [s] motion capture to controller
  dropout_probability: 0.01
