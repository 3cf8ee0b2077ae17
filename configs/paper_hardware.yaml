# The ESA ORGL platform and floor as they really are: the truth plant behind the paper's
# hardware runs (Table 2: line 32.5 cm / 23.8°, semicircle 44.4 cm / 51.2°, the reaction
# wheel saturating, fewer than 1–2 thruster firings per second). Only `plant:`, `floor:` and
# `sensors:` are set; the controller keeps the nominal `platform:`, so every value here is a
# model error the tracker does not know about.
#
# Use it with the paper's tracker:
#   flatfloor run line --config configs/paper_hardware.yaml --config configs/paper_tracker.yaml
#   flatfloor run semicircle --config configs/paper_hardware.yaml --config configs/paper_tracker.yaml
# What it gives, over 5 seeds × 3 roughness seeds, is in benchmarks/RESULTS.md,
# "Hardware reproduction" (benchmarks/bench_hardware_reproduction.py).
plant:
  mass: 228.3               # [kg] +3 % on the modules' 221.67 kg: cabling, payload, the gas
  inertia: 12.95            # [kg m²] +6 %: the same mass further out than the model assumes
  # per-thruster thrust [-]: regulator set-points and nozzle throats differ by a few per cent
  thruster_force_scale: [0.94, 1.05, 0.97, 1.08, 0.92, 1.03, 1.06, 0.95]
  # thrust vector misalignment [deg]: nozzles mounted by hand to within ±3°
  thruster_angle_error_deg: [2.0, -1.5, 3.0, -2.5, 1.0, -3.0, 2.5, -1.0]
  # [m] the centre of mass of three stacked modules (ACROBAT, SATSIM, RECAP), balanced by
  # hand, 2.5 cm off the geometric centre: every push of a thruster also turns the platform
  com_offset: [0.02, -0.015]
  valve_delay: [0.02, 0.015]         # [s] solenoid valve opening, closing
  wheel_friction_viscous: 0.0005     # [N m s/rad] bearing drag of the reaction wheel
  wheel_friction_coulomb: 0.01       # [N m] its static friction
  wheel_motor_time_constant: 0.05    # [s] the motor's current loop: the torque lags its command
  gas:
    # the cold-gas supply as it is (defaults: 18 l of nitrogen at 200 bar, 8 bar regulated,
    # 2 % droop per extra open valve, isothermal blow-down): thrust falls when several valves
    # fire, and mass and inertia fall as the gas is used
    enabled: true

floor:
  map: default              # the paper's height map, as flatfloor reconstructs it
  # [m] 0.8 mm peak to peak over the epoxy area: the facility's own figure. The issue's 2 mm
  # map gives the line's 32 cm only with a stiff tracker, at 2.3 firings/s where the paper
  # saw fewer than 1 (RESULTS.md, "Hardware reproduction"): the slope is kept as measured
  height_range: 0.0008
  contact: pads             # three air-bearing pads 120° apart: the floor can turn the platform
  # Unevenness at the scale of the pads, which the 1.8 cm map cannot hold: 0.05 mm RMS
  # (an epoxy floor levelled to ±0.1 mm) with a 0.1 m correlation length (about a pad's
  # diameter, over which an air bearing averages the floor). Independent slopes under the
  # three pads give floor torques of ≈ 0.2 N m RMS (0.44 N m per 0.1 mm): the wheel's
  # 2.95 N m s fill in tens of seconds, and it saturates as on the platform. The seed picks
  # one floor; the benchmark averages over three.
  roughness:
    rms: 0.00005
    correlation_length: 0.1
    seed: 0

sensors:
  latency: 0.03             # [s] motion capture to controller (network and processing)
