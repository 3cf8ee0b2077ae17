# The ESA ORGL floating platform (ACROBAT + SATSIM + RECAP), docs/design.md §1.
# SI units and radians, except keys ending in _deg.
platform:
  mass: 221.67             # [kg] paper Table 1
  inertia: 12.223          # [kg m^2] whole system about z, paper Table 1
  wheel_inertia: 0.047     # [kg m^2] paper Table 1
  radius: 0.35             # [m] paper Table 1
  thruster_force: 10.0     # [N] per thruster, on/off (paper; later ESA code: 10.36 N)
  thruster_arm: 0.35       # [m] ESA REACSA constants
  wheel_torque_limit: 1.44         # [N m] ESA REACSA constants
  wheel_speed_limit: 62.83185307   # [rad/s] = 600 rpm
  pad_radius: 0.25         # [m] circle of the three air-bearing pads
  # Thruster layout (body frame): four counter-facing pairs; it reproduces every column of
  # the paper's B matrix. Listed explicitly so a platform with another layout can copy it.
  thrusters:
    - {position: [0.35, 0.0], direction: [0.0, 1.0]}
    - {position: [0.35, 0.0], direction: [0.0, -1.0]}
    - {position: [0.0, 0.35], direction: [-1.0, 0.0]}
    - {position: [0.0, 0.35], direction: [1.0, 0.0]}
    - {position: [-0.35, 0.0], direction: [0.0, -1.0]}
    - {position: [-0.35, 0.0], direction: [0.0, 1.0]}
    - {position: [0.0, -0.35], direction: [1.0, 0.0]}
    - {position: [0.0, -0.35], direction: [-1.0, 0.0]}

floor:
  map: default             # flat | default | path/to/heightmap.png
  size: 9.0                # [m] side of the square height map, centred on the origin
  height_range: 0.0008     # [m] white above black: 0.8 mm peak to peak
  area: [4.8, 9.0]         # [m] usable epoxy floor, centred on the origin
  contact: pads            # pads (three air bearings) | single (the paper's model)

sensors:
  rate: 10.0               # [Hz] motion capture
  latency: 0.0             # [s]
  sigma_position: 0.005    # [m]
  sigma_velocity: 0.005    # [m/s]
  sigma_angle_deg: 0.5
  sigma_angular_velocity: 0.0087266  # [rad/s] = 0.5 deg/s
  sigma_wheel: 0.1         # [rad/s]

controller:
  rate: 10.0               # [Hz] ESA REACSA simulation

planner:
  max_speed: 1.0           # [m/s] ESA REACSA constants
  max_angular_rate_deg: 30.0

modulator:
  min_on: 0.1              # [s] valve minimum on time
  min_off: 0.2             # [s] valve minimum off time
