"""Sensor nodes: motion capture (with latency and dropouts) and the wheel encoder.

Noise as in the paper: additive white Gaussian noise on (x, y), (ẋ, ẏ) and θ̇; for the
orientation a noise angle δ ~ N(0, σ_angle) is turned into the unit quaternion of a rotation
about z and multiplied onto the true orientation, so the measured heading stays on the circle.

The motion capture tracks a marker ``sensors.marker_offset`` from the platform's geometric
centre (the point of the truth state), and reports it in its own frame, rotated
``sensors.frame_rotation_deg`` from the floor's and with the floor's origin at
``sensors.frame_offset`` (both zero by default: it sees the centre, in the floor's frame).
"""

from __future__ import annotations

import math
from bisect import insort
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from flatfloor.config import SensorFault, SensorsConfig
from flatfloor.messages import topics
from flatfloor.messages.types import Message, MocapPose, PlatformState, WheelEncoder
from flatfloor.runtime.node import EventSource, Node, Port, period_from_rate, seconds_to_ns
from flatfloor.sim.registry import SensorSpec, register_sensor

NOISE_BATCH = 256
"""Samples whose noise a sensor draws from its rng at once (the same numbers as one draw
per sample: numpy's generators fill an array one value after the other)."""


class MotionCapture(EventSource, Node):
    """Motion capture: noisy pose and twist at ``rate``, delivered ``latency`` later.

    Input ``state`` (:class:`PlatformState`, ``/truth/state``); output ``pose``
    (:class:`MocapPose`, ``/mocap/pose``), stamped with the time the sample was taken. A
    dropped sample is never delivered; between deliveries the topic keeps the last sample.

    Parameters
    ----------
    cfg : the ``sensors:`` section (σ, rate, latency, dropout probability)
    rng : the random generator this sensor owns (without dropouts, drawn
        :data:`NOISE_BATCH` samples ahead)
    """

    name = "mocap"
    inputs = {"state": Port(topics.TRUTH_STATE, PlatformState)}
    outputs = {"pose": Port(topics.MOCAP_POSE, MocapPose),
               "events": EventSource.events_port("mocap")}

    def __init__(self, cfg: SensorsConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.period_ns = period_from_rate(cfg.rate)
        self.latency_ns = seconds_to_ns(cfg.latency)
        self._sigma_angle = math.radians(cfg.sigma_angle_deg)
        self._sigmas = (cfg.sigma_position, cfg.sigma_velocity, cfg.sigma_angular_velocity)
        self._marker = (float(cfg.marker_offset[0]), float(cfg.marker_offset[1]))
        self._frame = (math.radians(cfg.frame_rotation_deg), float(cfg.frame_offset[0]),
                       float(cfg.frame_offset[1]))
        self._offsets = any(self._marker) or any(self._frame)
        self._seed_state = rng.bit_generator.state
        self.rng = rng
        self.dropped = 0
        self._queue: list[tuple[int, MocapPose]] = []
        # Without dropouts the rng only draws the samples' normals, so they are drawn
        # NOISE_BATCH samples at a time: the same numbers, in the same order.
        self._batched = not cfg.dropout_probability > 0
        self._faults = bool(cfg.fault_schedule)
        self._noise: list[float] = []
        self._noise_at = 0

    def reset(self, t_ns: int) -> dict[str, Message]:
        self.rng.bit_generator.state = self._seed_state
        self._noise = []
        self._noise_at = 0
        self._queue.clear()
        self.dropped = 0
        self.reset_events()
        self._announced: set[int] = set()
        return {}

    def _normals(self) -> list[float]:
        """The six standard normals of the next sample (from the rng, in order)."""
        if not self._batched:
            return self.rng.standard_normal(6).tolist()  # type: ignore[no-any-return]
        k = self._noise_at
        if k == len(self._noise):
            self._noise = self.rng.standard_normal(6 * NOISE_BATCH).tolist()
            k = 0
        self._noise_at = k + 6
        return self._noise[k : k + 6]

    def _active_faults(self, stamp_ns: int) -> list[SensorFault]:
        active = []
        for k, f in enumerate(self.cfg.fault_schedule):
            start = seconds_to_ns(f.start)
            end = seconds_to_ns(f.end) if f.end is not None else start + self.period_ns - 1
            if start <= stamp_ns <= end:
                active.append(f)
                if k not in self._announced:
                    self._announced.add(k)
                    until = f"until {f.end:g} s" if f.end is not None else "one sample"
                    what = {"dropout": "dropout", "nan": "NaN measurement",
                            "outlier": f"outlier of {f.magnitude:g} m",
                            "latency": f"latency spike to {f.magnitude:g} s"}[f.fault]
                    self.report(stamp_ns, f"{what} ({until})")
        return active

    def capture(self, x: tuple[float, ...]) -> tuple[float, float, float, float, float]:
        """The marker's (x, y, θ, ẋ, ẏ) in the capture frame, noise-free, from the true
        state ``x`` (of the geometric centre, length ≥ 6): the marker at p + R(θ) m moving at
        v + θ̇ ẑ × R(θ) m, then the capture frame's p_c = R(φ) p + o, θ_c = θ + φ,
        v_c = R(φ) v. θ̇ is the same in both frames."""
        x0, x1, th, v0, v1, w = x[:6]
        mx, my = self._marker
        phi, ox, oy = self._frame
        c, s = math.cos(th), math.sin(th)
        rx, ry = c * mx - s * my, s * mx + c * my
        px, py, vx, vy = x0 + rx, x1 + ry, v0 - w * ry, v1 + w * rx
        cf, sf = math.cos(phi), math.sin(phi)
        return (cf * px - sf * py + ox, sf * px + cf * py + oy, th + phi,
                cf * vx - sf * vy, sf * vx + cf * vy)

    def measure(self, state: PlatformState) -> MocapPose:
        """One noisy sample of the true state (draws from the rng)."""
        x0, x1, th, v0, v1, w, _ = state.x.tolist()
        if self._offsets:
            x0, x1, th, v0, v1 = self.capture((x0, x1, th, v0, v1, w))
        k = self._noise_at
        if self._batched and k < len(self._noise):
            self._noise_at = k + 6
            n0, n1, n2, n3, n4, n5 = self._noise[k : k + 6]
        else:
            n0, n1, n2, n3, n4, n5 = self._normals()
        # the true orientation times the unit quaternion of the noise angle (both about z):
        # quaternion_multiply and quaternion_yaw written out (the same operations, on floats)
        h, d = 0.5 * th, 0.5 * self._sigma_angle * n2
        aw, az, bw, bz = math.cos(h), math.sin(h), math.cos(d), math.sin(d)
        qw = aw * bw - 0.0 * 0.0 - 0.0 * 0.0 - az * bz
        qx = aw * 0.0 + 0.0 * bw + 0.0 * bz - az * 0.0
        qy = aw * 0.0 - 0.0 * bz + 0.0 * bw + az * 0.0
        qz = aw * bz + 0.0 * 0.0 - 0.0 * 0.0 + az * bw
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        sp, sv, sw = self._sigmas
        return MocapPose(
            stamp_ns=state.stamp_ns,
            position=np.array((x0 + sp * n0, x1 + sp * n1)),
            orientation=np.array((qw, qx, qy, qz)),
            theta=yaw if yaw < math.pi else -math.pi,
            velocity=np.array((v0 + sv * n3, v1 + sv * n4)),
            angular_velocity=w + sw * n5,
        )

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        state = inputs.get("state")
        if isinstance(state, PlatformState):
            sample = self.measure(state)
            latency = self.latency_ns
            dropped = not self._batched and (
                self.rng.random() < self.cfg.dropout_probability
            )
            if self._faults:
                for f in self._active_faults(state.stamp_ns):
                    if f.fault == "dropout":
                        dropped = True
                    elif f.fault == "latency":
                        latency = seconds_to_ns(f.magnitude)
                    else:
                        sample = _corrupt(sample, f)
            if dropped:
                self.dropped += 1
            elif not self._queue and state.stamp_ns + latency <= t_ns:
                return {"pose": sample, **self.take_events(t_ns)}  # due now, none waiting
            else:  # kept in delivery order (a latency spike reorders samples)
                insort(self._queue, (state.stamp_ns + latency, sample), key=lambda e: e[0])
        out: MocapPose | None = None
        while self._queue and self._queue[0][0] <= t_ns:
            out = self._queue.pop(0)[1]
        return ({"pose": out} if out is not None else {}) | self.take_events(t_ns)


def _corrupt(sample: MocapPose, fault: SensorFault) -> MocapPose:
    """A NaN or outlier version of a motion-capture sample."""
    if fault.fault == "nan":
        nan = np.full(2, np.nan)
        return replace(sample, position=nan, velocity=nan, theta=math.nan,
                       orientation=np.full(4, np.nan), angular_velocity=math.nan)
    return replace(sample, position=sample.position + np.array([fault.magnitude, 0.0]))


class WheelEncoderSensor(Node):
    """Wheel encoder: the wheel speed plus white noise, at the motion-capture rate.

    Input ``state`` (``/truth/state``); output ``speed`` (:class:`WheelEncoder`,
    ``/wheel/encoder``). Its rng is drawn :data:`NOISE_BATCH` samples ahead.
    """

    name = "wheel_encoder"
    inputs = {"state": Port(topics.TRUTH_STATE, PlatformState)}
    outputs = {"speed": Port(topics.WHEEL_ENCODER, WheelEncoder)}

    def __init__(self, cfg: SensorsConfig, rng: np.random.Generator) -> None:
        self.sigma = cfg.sigma_wheel
        self.period_ns = period_from_rate(cfg.rate)
        self._seed_state = rng.bit_generator.state
        self.rng = rng
        # the rng draws nothing else: its normals are drawn NOISE_BATCH at a time
        self._noise: list[float] = []
        self._noise_at = 0

    def reset(self, t_ns: int) -> dict[str, Message]:
        self.rng.bit_generator.state = self._seed_state
        self._noise = []
        self._noise_at = 0
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        state = inputs.get("state")
        if not isinstance(state, PlatformState):
            return {}
        k = self._noise_at
        if k == len(self._noise):
            self._noise = self.rng.standard_normal(NOISE_BATCH).tolist()
            k = 0
        self._noise_at = k + 1
        noise = self.sigma * self._noise[k]
        return {"speed": WheelEncoder(state.stamp_ns, float(state.x[6] + noise))}


def sensor_rngs(seed: int, count: int = 2) -> list[np.random.Generator]:
    """Independent generators for the sensors, derived from the run's seed."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(count)]


register_sensor(SensorSpec("mocap", lambda cfg, rng: MotionCapture(cfg.sensors, rng), stream=0))
register_sensor(SensorSpec("wheel_encoder", lambda cfg, rng: WheelEncoderSensor(cfg.sensors, rng),
                           stream=1))
