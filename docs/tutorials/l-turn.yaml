# An L-shaped mission with a turn on the spot (docs/tutorials/own-mission.md):
#   flatfloor run mission docs/tutorials/l-turn.yaml --floor default --out out/l-turn
description: 1 m along x, a quarter turn on the spot, 0.8 m along y
waypoints:
  - {t: 0, pose: [0.0, 1.5, 0.0]}                # t [s]; x, y [m], theta [rad]; at rest
  - {t: 30, pose: [1.0, 1.5, 0.0]}               # no velocity: at rest
  - {t: 45, pose: [1.0, 1.5], theta_deg: 90}     # the heading in degrees instead
  - {t: 75, pose: [1.0, 2.3], theta_deg: 90}
hold: 10                                         # rest at the last pose [s]
