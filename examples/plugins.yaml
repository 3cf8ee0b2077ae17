# A user's own controller and observer in place of the built-in TVLQR and Kalman filter.
# Run from the repository root (the paths are relative to the current directory):
#
#   flatfloor run circle --config examples/plugins.yaml --out out/plugins
#   flatfloor run circle --config examples/plugins.yaml --runtime zenoh --out out/plugins-zenoh
#
# A class may also be named by module: `mypkg.control:MyController` (installed, or found
# from the current directory as with `python -m`).
controller:
  type: examples/my_controller.py:PDController
  params:
    position_frequency: 0.8   # [rad/s]
    position_damping: 0.9
    heading_frequency: 2.0    # [rad/s]
    heading_damping: 0.9
observer:
  type: examples/my_observer.py:BlendingObserver
  params:
    position_gain: 0.6
    velocity_gain: 0.4
