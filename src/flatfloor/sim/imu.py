"""A body-frame IMU: gyro and accelerometer with constant bias, bias random walk and white
noise, at its own rate (``sensors.imu``, off by default).

The gyro reads the true yaw rate θ̇; the accelerometer the mean horizontal acceleration of
the platform's centre over the last sample period — the velocity increment Δv/Δt of the
truth, rotated into the body frame at the sample's heading (what an integrating MEMS
accelerometer delivers). Each reading adds its bias (``*_bias`` plus a random walk of
``*_bias_walk`` per √s) and white noise (``sigma_*``), all from the sensor's own generator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from flatfloor.config import ImuConfig
from flatfloor.messages import topics
from flatfloor.messages.registry import spec_of
from flatfloor.messages.types import ImuSample, Message, PlatformState
from flatfloor.runtime.node import NS_PER_S, Node, Port, period_from_rate
from flatfloor.sim.registry import SensorSpec, register_sensor


class Imu(Node):
    """Input ``state`` (``/truth/state``); output ``imu`` (:class:`ImuSample`, ``/imu/data``),
    stamped with the time of the truth it measured.

    Parameters
    ----------
    cfg : the ``sensors.imu`` section (rate [Hz], σ, biases)
    rng : the random generator this sensor owns
    """

    name = "imu"
    inputs = {"state": Port(topics.TRUTH_STATE, PlatformState)}
    outputs = {"imu": Port(spec_of(ImuSample).topic, ImuSample)}

    def __init__(self, cfg: ImuConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.period_ns = period_from_rate(cfg.rate)
        self.rng = rng
        self._seed_state = rng.bit_generator.state

    def reset(self, t_ns: int) -> dict[str, Message]:
        self.rng.bit_generator.state = self._seed_state
        self._bias = np.array([self.cfg.gyro_bias, *self.cfg.accel_bias], dtype=float)
        self._last: PlatformState | None = None
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        state = inputs.get("state")
        if not isinstance(state, PlatformState) or state is self._last:
            return {}
        cfg, last = self.cfg, self._last
        self._last = state
        accel = np.zeros(2)
        if last is not None and state.stamp_ns > last.stamp_ns:
            dt = (state.stamp_ns - last.stamp_ns) / NS_PER_S
            a_world = (state.x[3:5] - last.x[3:5]) / dt
            c, s = math.cos(state.x[2]), math.sin(state.x[2])
            accel = np.array([c * a_world[0] + s * a_world[1], -s * a_world[0] + c * a_world[1]])
            walk = np.array([cfg.gyro_bias_walk, cfg.accel_bias_walk, cfg.accel_bias_walk])
            self._bias += walk * math.sqrt(dt) * self.rng.standard_normal(3)
        noise = np.array([cfg.sigma_gyro, cfg.sigma_accel, cfg.sigma_accel]) * (
            self.rng.standard_normal(3))
        gyro = float(state.x[5] + self._bias[0] + noise[0])
        return {"imu": ImuSample(state.stamp_ns, gyro, accel + self._bias[1:] + noise[1:])}


register_sensor(SensorSpec("imu", lambda cfg, rng: Imu(cfg.sensors.imu, rng), stream=2,
                           enabled=lambda cfg: cfg.sensors.imu.enabled,
                           observed=Imu.outputs["imu"]))
