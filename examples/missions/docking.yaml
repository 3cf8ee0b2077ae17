# An approach to a fixed docking pose: the dock's port at (1.5, 2.0) m faces -x, so the
# platform must arrive there heading 0 rad (along +x), slowly and at rest. From rest at
# (0.0, 1.2) m it moves to a pre-docking pose 0.4 m in front of the port, turning on the
# way, stops to line up, then closes the last 0.4 m at a steady 1.6 cm/s, slows over the
# last 4 cm and holds at the port for 10 s (headings in radians).
description: approach to a fixed docking pose
waypoints:
  - {t: 0,  pose: [0.0, 1.2, 1.5708]}
  - {t: 30, pose: [1.1, 2.0, 0.0]}
  - {t: 35, pose: [1.1, 2.0, 0.0]}
  - {t: 50, pose: [1.3, 2.0, 0.0], velocity: [0.016, 0.0, 0.0]}
  - {t: 60, pose: [1.46, 2.0, 0.0], velocity: [0.016, 0.0, 0.0]}
  - {t: 65, pose: [1.5, 2.0, 0.0]}
hold: 10
