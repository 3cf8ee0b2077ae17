# The IMU on, fused by a user's observer. From the repository root:
#
#   flatfloor run circle --config examples/imu.yaml --out out/imu
sensors:
  imu:
    enabled: true
    rate: 100            # [Hz]
    sigma_gyro: 8.7e-4   # [rad/s] per sample
    sigma_accel: 0.01    # [m/s^2] per sample
observer:
  type: examples/imu_observer.py:GyroAidedKalman
