"""A user's observer that fuses the IMU: the built-in Kalman filter, with its yaw-rate
estimate taken from the gyro (the mean of its samples since the previous step).

Turn the IMU on and name the class in the config (``examples/imu.yaml``)::

    sensors:
      imu: {enabled: true, rate: 100}
    observer:
      type: examples/imu_observer.py:GyroAidedKalman

The observer node hands every new IMU sample to ``measure(port, message)`` before each step.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor.control.observer import KalmanFilter
from flatfloor.messages.types import ImuSample


class GyroAidedKalman(KalmanFilter):
    """:class:`~flatfloor.control.observer.KalmanFilter` whose θ̇ [rad/s] is the gyro's."""

    def reset(self, x0: ArrayLike, P0: ArrayLike | None = None, t0: float = 0.0) -> None:
        super().reset(x0, P0, t0)
        self._rates: list[float] = []
        self._gyro: float | None = None
        self.imu_samples = 0

    def measure(self, port: str, msg: Any) -> None:
        """Take one sample of a further sensor (here: the IMU's)."""
        if isinstance(msg, ImuSample):
            self._rates.append(float(msg.angular_velocity))
            self.imu_samples += 1

    def step(self, t: float, y: ArrayLike | None, y_time: float | None,
             u_sent: ArrayLike) -> NDArray[np.float64]:
        super().step(t, y, y_time, u_sent)
        if self._rates:
            self._gyro = sum(self._rates) / len(self._rates)
            self._rates = []
        return self.x

    @property
    def x(self) -> NDArray[np.float64]:
        x = np.array(super().x, dtype=float)
        if self._gyro is not None:
            x[5] = self._gyro
        return x
