# The PD controller of examples/my_controller.py in place of the built-in TVLQR, with the
# built-in Kalman filter (docs/tutorials/own-controller.md):
#   flatfloor run line --config docs/tutorials/controller.yaml --out out/pd-line
controller:
  type: examples/my_controller.py:PDController
  params:
    position_frequency: 0.8   # [rad/s]
    position_damping: 0.9
    heading_frequency: 2.0    # [rad/s]
    heading_damping: 0.9
