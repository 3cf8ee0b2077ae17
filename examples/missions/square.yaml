# A 0.5 m square, counter-clockwise from (0, 1.5) m: each side from rest to rest in 15 s,
# and a quarter turn on the spot at each corner in 8 s (headings in degrees), back to the
# start and a 5 s hold. No velocity given: at rest at every waypoint.
description: 0.5 m square with turns on the spot
waypoints:
  - {t: 0,  pose: [0.0, 1.5], theta_deg: 0}
  - {t: 15, pose: [0.5, 1.5], theta_deg: 0}
  - {t: 23, pose: [0.5, 1.5], theta_deg: 90}
  - {t: 38, pose: [0.5, 2.0], theta_deg: 90}
  - {t: 46, pose: [0.5, 2.0], theta_deg: 180}
  - {t: 61, pose: [0.0, 2.0], theta_deg: 180}
  - {t: 69, pose: [0.0, 2.0], theta_deg: 270}
  - {t: 84, pose: [0.0, 1.5], theta_deg: 270}
  - {t: 92, pose: [0.0, 1.5], theta_deg: 360}
hold: 5
