# A figure-eight (lemniscate of Gerono, x = a sin φ, y = a sin φ cos φ, a = 0.5 m)
# about (0.5, 1.5) m, heading along the path, one lap in 80 s: from rest at the
# crossing and back to rest there, 16 waypoints on the way with their velocities.
description: figure-eight, heading along the path
waypoints:
  - {t: 0, pose: [0.5, 1.5], theta_deg: 45}
  - {t: 5, pose: [0.6913, 1.6768, 0.6533], velocity: [0.03628, 0.02777, -0.06011]}
  - {t: 10, pose: [0.8536, 1.7500, 0.0000], velocity: [0.02777, 0.00000, -0.22214]}
  - {t: 15, pose: [0.9619, 1.6768, -1.0747], velocity: [0.01503, -0.02777, -0.14512]}
  - {t: 20, pose: [1.0000, 1.5000, -1.5708], velocity: [0.00000, -0.03927, -0.07854]}
  - {t: 25, pose: [0.9619, 1.3232, -2.0669], velocity: [-0.01503, -0.02777, -0.14512]}
  - {t: 30, pose: [0.8536, 1.2500, -3.1416], velocity: [-0.02777, -0.00000, -0.22214]}
  - {t: 35, pose: [0.6913, 1.3232, 2.4883], velocity: [-0.03628, 0.02777, -0.06011]}
  - {t: 40, pose: [0.5000, 1.5000, 2.3562], velocity: [-0.03927, 0.03927, -0.00000]}
  - {t: 45, pose: [0.3087, 1.6768, 2.4883], velocity: [-0.03628, 0.02777, 0.06011]}
  - {t: 50, pose: [0.1464, 1.7500, 3.1416], velocity: [-0.02777, 0.00000, 0.22214]}
  - {t: 55, pose: [0.0381, 1.6768, -2.0669], velocity: [-0.01503, -0.02777, 0.14512]}
  - {t: 60, pose: [0.0000, 1.5000, -1.5708], velocity: [-0.00000, -0.03927, 0.07854]}
  - {t: 65, pose: [0.0381, 1.3232, -1.0747], velocity: [0.01503, -0.02777, 0.14512]}
  - {t: 70, pose: [0.1464, 1.2500, -0.0000], velocity: [0.02777, -0.00000, 0.22214]}
  - {t: 75, pose: [0.3087, 1.3232, 0.6533], velocity: [0.03628, 0.02777, 0.06011]}
  - {t: 80, pose: [0.5, 1.5], theta_deg: 45}
hold: 5
