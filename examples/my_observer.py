"""A user's own state observer, plugged into flatfloor through the config.

A fixed-gain predictor–corrector (an α–β filter on the 7-state model): between calls it
predicts with the commands actually sent (the platform's B(θ) at the current heading), and
blends each measurement in with constant gains, the heading innovation wrapped. Simpler than
the built-in Kalman filter (no covariance propagation, a measurement's latency ignored), and a
fair baseline to compare it with.

It fits the ``observer`` role (:mod:`flatfloor.control.roles`) through its constructor
``(platform, period_s, sensors_cfg, cfg)``, with ``reset(x0, P0, t0)``,
``step(t, y, y_time, u_sent) -> x_hat`` and the attributes ``x`` and ``P``. Its settings are
``observer.params``::

    observer:
      type: examples/my_observer.py:BlendingObserver
      params: {position_gain: 0.6, velocity_gain: 0.4}
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from flatfloor.model.platform import NX, Platform


class BlendingParams(BaseModel):
    """``observer.params`` of :class:`BlendingObserver`: the share of each innovation taken."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    position_gain: float = Field(0.6, gt=0, le=1)  # x, y and θ
    velocity_gain: float = Field(0.4, gt=0, le=1)  # ẋ, ẏ and θ̇
    wheel_gain: float = Field(0.5, gt=0, le=1)  # ω_w


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class BlendingObserver:
    """Fixed-gain predictor–corrector on [x, y, θ, ẋ, ẏ, θ̇, ω_w].

    Parameters
    ----------
    platform : the controller's model (mass, inertia, thruster geometry)
    period_s : the controller period [s] (unused: any interval is integrated exactly enough)
    sensors_cfg : the ``sensors:`` section; its σ's are reported as the covariance ``P``
    cfg : the ``observer:`` section; its ``params`` are :class:`BlendingParams`
    """

    def __init__(self, platform: Platform, period_s: float, sensors_cfg: Any, cfg: Any) -> None:
        self.platform = platform
        params = BlendingParams.model_validate(cfg.params)
        self.gain = np.array(
            [params.position_gain] * 3 + [params.velocity_gain] * 3 + [params.wheel_gain]
        )
        s = sensors_cfg
        sigma = [s.sigma_position, s.sigma_position, math.radians(s.sigma_angle_deg),
                 s.sigma_velocity, s.sigma_velocity, s.sigma_angular_velocity, s.sigma_wheel]
        self._p = np.diag(np.square(sigma))
        self._x = np.zeros(NX)
        self._t = 0.0

    @property
    def x(self) -> NDArray[np.float64]:
        """The estimate, shape (7,)."""
        return self._x.copy()

    @property
    def P(self) -> NDArray[np.float64]:
        """A nominal covariance (the measurement's), shape (7, 7): this filter keeps none."""
        return self._p.copy()

    def reset(self, x0: ArrayLike, P0: ArrayLike | None = None, t0: float = 0.0) -> None:
        """Start over from ``x0`` at ``t0`` [s] (``P0`` is ignored)."""
        self._x = np.array(x0, dtype=float).reshape(NX)
        self._t = float(t0)

    def step(
        self, t: float, y: ArrayLike | None, y_time: float | None, u_sent: ArrayLike
    ) -> NDArray[np.float64]:
        """Predict to ``t`` with ``u_sent`` held since the last call, then blend in ``y``."""
        dt = float(t) - self._t
        x = self._x
        if dt > 0:
            acc = self.platform.input_matrix(float(x[2])) @ np.asarray(u_sent, dtype=float)
            x[0:3] += dt * x[3:6] + 0.5 * dt * dt * acc[3:6]
            x[3:7] += dt * acc[3:7]
            self._t = float(t)
        if y is not None:
            innovation = np.asarray(y, dtype=float) - x
            innovation[2] = _wrap(float(innovation[2]))
            if np.all(np.isfinite(innovation)):  # a corrupt sample is skipped
                x += self.gain * innovation
        x[2] = _wrap(float(x[2]))
        return x.copy()
