"""Typed messages exchanged by nodes on named topics: the one definition of each.

Every class declares, with :func:`~flatfloor.messages.registry.message`, the ROS 2 type it is
encoded as, its default topic (:mod:`flatfloor.messages.topics`) and the shape of each field;
the registry (:mod:`flatfloor.messages.registry`) serves that to the codec, the transport,
the log and the recorder. The table of all of them is in :mod:`flatfloor.messages`.

Times are integer nanoseconds (``stamp_ns``) on the executor's clock. Shapes: ``n`` is the
platform's number of thrusters, ``N`` a trajectory's number of knots.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flatfloor.messages import topics
from flatfloor.messages.registry import message
from flatfloor.model.platform import STANDARD_GRAVITY


@dataclass(frozen=True, slots=True)
class Message:
    """Base of every message: ``stamp_ns`` is when the content is valid [ns]."""

    stamp_ns: int


@message("flatfloor_msgs/PlatformState", topics.TRUTH_STATE, {"x": (7,)},
         alternates=("nav_msgs/Odometry",))
@dataclass(frozen=True, slots=True)
class PlatformState(Message):
    """A full state x, shape (7,) — [x, y, θ, ẋ, ẏ, θ̇, ω_w]
    in [m, m, rad, m/s, m/s, rad/s, rad/s]."""

    x: NDArray[np.float64]


@message("flatfloor_msgs/MocapPose", topics.MOCAP_POSE,
         {"position": (2,), "orientation": (4,), "theta": (), "velocity": (2,),
          "angular_velocity": ()},
         alternates=("geometry_msgs/PoseStamped",), every_sample=True)
@dataclass(frozen=True, slots=True)
class MocapPose(Message):
    """A motion-capture sample, taken at ``stamp_ns`` (delivered later by the latency).

    position : (2,) [m]; orientation : unit quaternion (w, x, y, z) about the world z axis;
    theta : heading from the quaternion [rad] in [−π, π); velocity : (2,) world frame [m/s];
    angular_velocity : [rad/s].
    """

    position: NDArray[np.float64]
    orientation: NDArray[np.float64]
    theta: float
    velocity: NDArray[np.float64]
    angular_velocity: float

    def as_vector(self) -> NDArray[np.float64]:
        """[x, y, θ, ẋ, ẏ, θ̇], shape (6,)."""
        return np.array(
            [self.position[0], self.position[1], self.theta, self.velocity[0],
             self.velocity[1], self.angular_velocity]
        )

    def as_list(self) -> list[float]:
        """[x, y, θ, ẋ, ẏ, θ̇] as Python floats (the values of :meth:`as_vector`)."""
        p = np.asarray(self.position, dtype=float).tolist()
        v = np.asarray(self.velocity, dtype=float).tolist()
        return [p[0], p[1], float(self.theta), v[0], v[1], float(self.angular_velocity)]


@message("sensor_msgs/JointState", topics.WHEEL_ENCODER, {"speed": ()})
@dataclass(frozen=True, slots=True)
class WheelEncoder(Message):
    """Measured reaction-wheel speed [rad/s]."""

    speed: float


@message("flatfloor_msgs/StateEstimate", topics.OBSERVER_ESTIMATE,
         {"x": (7,), "covariance": (7, 7)})
@dataclass(frozen=True, slots=True)
class StateEstimate(Message):
    """Estimated state x̂, shape (7,), and its covariance, shape (7, 7)."""

    x: NDArray[np.float64]
    covariance: NDArray[np.float64]


@message("flatfloor_msgs/Reference", topics.CONTROLLER_REFERENCE,
         {"x": (7,), "u": ("1+n",)})
@dataclass(frozen=True, slots=True)
class ReferenceState(Message):
    """The planned state, shape (7,), and input, shape (1 + n,), at ``stamp_ns``."""

    x: NDArray[np.float64]
    u: NDArray[np.float64]


@message("flatfloor_msgs/ControlRequest", topics.CONTROLLER_REQUEST, {"u": ("1+n",)})
@dataclass(frozen=True, slots=True)
class ControlRequest(Message):
    """Continuous control of the relaxed model u = [τ, f_0 … f_{n-1}] in [N m, N …]."""

    u: NDArray[np.float64]


@message("flatfloor_msgs/ThrusterCommand", topics.CMD_THRUSTERS, {"on": ("n",)})
@dataclass(frozen=True, slots=True)
class ThrusterCommand(Message):
    """Valve commands, shape (n,), True = open."""

    on: NDArray[np.bool_]


@message("flatfloor_msgs/ThrusterHealth", topics.CONTROLLER_THRUSTER_HEALTH, {"usable": ("n",)})
@dataclass(frozen=True, slots=True)
class ThrusterHealth(Message):
    """Which thrusters the tracker uses, shape (n,): False for one it found failed and no
    longer commands (published by the controller when it changes)."""

    usable: NDArray[np.bool_]

    def to_ros(self) -> dict[str, object]:
        """The ``flatfloor_msgs/ThrusterHealth`` fields."""
        sec, nanosec = divmod(self.stamp_ns, 1_000_000_000)
        return {"header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": "base_link"},
                "usable": np.asarray(self.usable, dtype=bool).tolist()}

    @classmethod
    def from_ros(cls, r: Any) -> ThrusterHealth:
        """From the decoded ``flatfloor_msgs/ThrusterHealth`` fields."""
        stamp = int(r.header.stamp.sec) * 1_000_000_000 + int(r.header.stamp.nanosec)
        return cls(stamp, np.array(r.usable, dtype=bool).reshape(-1))


@message("flatfloor_msgs/WheelCommand", topics.CMD_WHEEL, {"torque": ()})
@dataclass(frozen=True, slots=True)
class WheelCommand(Message):
    """Motor torque on the reaction wheel [N m]."""

    torque: float


@message("flatfloor_msgs/Trajectory", topics.PLANNER_TRAJECTORY,
         {"t": ("N",), "x": ("N", 7), "u": ("N", "1+n"), "dx": ("N", 7)})
@dataclass(frozen=True, slots=True)
class PlannedTrajectory(Message):
    """A planned trajectory's knots: t (N,) [s], x (N, 7), u (N, 1 + n), dx = ẋ (N, 7)."""

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    u: NDArray[np.float64]
    dx: NDArray[np.float64]


@message("flatfloor_msgs/PlantStats", topics.PLANT_STATS,
         {"impulse_Ns": (), "valve_open_s": (), "wheel_saturated_s": (), "gas_used_kg": (),
          "gas_usable_kg": ()})
@dataclass(frozen=True, slots=True)
class PlantStats(Message):
    """What the simulated actuators delivered from the start of the run to ``stamp_ns`` (the
    truth, for metrics; a log-only message, no node subscribes to it).

    impulse_Ns : thrust impulse, all thrusters [N s]; valve_open_s : valve-open time summed
    over the thrusters [s]; wheel_saturated_s : time the wheel spent at its speed limit [s];
    gas_used_kg : gas drawn from the thrusters' tank [kg]; gas_usable_kg : the gas a filled
    tank delivers [kg] (0: not known, as in a log written before these two fields).
    """

    impulse_Ns: float
    valve_open_s: float
    wheel_saturated_s: float
    gas_used_kg: float = 0.0
    gas_usable_kg: float = 0.0



@message("flatfloor_msgs/NodeEvents", topics.EVENTS, {"source": (), "t": ("N",), "event": ("N",)})
@dataclass(frozen=True, slots=True)
class NodeEvents(Message):
    """What a node reports happened since its previous report: ``source`` its name, ``t``
    when each happened [s], ``event`` what (one line each), both of one length."""

    source: str
    t: tuple[float, ...]
    event: tuple[str, ...]

    def to_ros(self) -> dict[str, object]:
        """The ``flatfloor_msgs/NodeEvents`` fields."""
        sec, nanosec = divmod(self.stamp_ns, 1_000_000_000)
        return {"header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": ""},
                "source": self.source, "t": [float(v) for v in self.t],
                "event": list(self.event)}

    @classmethod
    def from_ros(cls, r: Any) -> NodeEvents:
        """From the decoded ``flatfloor_msgs/NodeEvents`` fields."""
        stamp = int(r.header.stamp.sec) * 1_000_000_000 + int(r.header.stamp.nanosec)
        return cls(stamp, str(r.source), tuple(float(v) for v in r.t),
                   tuple(str(e) for e in r.event))

    def entries(self) -> list[dict[str, object]]:
        """The events as ``events.json`` entries: ``{"t", "source", "event"}``."""
        return [{"t": t, "source": self.source, "event": e}
                for t, e in zip(self.t, self.event, strict=True)]

@message("sensor_msgs/Imu", topics.IMU_DATA, {"angular_velocity": (), "linear_acceleration": (2,)},
         every_sample=True)
@dataclass(frozen=True, slots=True)
class ImuSample(Message):
    """A body-frame IMU sample: the gyro's yaw rate ``angular_velocity`` [rad/s] and the
    accelerometer's ``linear_acceleration``, shape (2,), body x and y [m/s²] (the horizontal
    specific force; on a level floor the z axis reads g).

    As ``sensor_msgs/Imu`` (frame ``base_link``): no orientation (its covariance's first
    element −1, as REP 145 says for an IMU without one), z rate 0 and z acceleration g.
    """

    angular_velocity: float
    linear_acceleration: NDArray[np.float64]

    GRAVITY = STANDARD_GRAVITY
    """What the accelerometer's z axis reads on a level floor [m/s²]."""

    def to_ros(self) -> dict[str, object]:
        """The ``sensor_msgs/Imu`` fields."""
        sec, nanosec = divmod(self.stamp_ns, 1_000_000_000)
        ax, ay = (float(v) for v in self.linear_acceleration)
        return {
            "header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": "base_link"},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            "orientation_covariance": [-1.0] + [0.0] * 8,
            "angular_velocity": {"x": 0.0, "y": 0.0, "z": float(self.angular_velocity)},
            "angular_velocity_covariance": [0.0] * 9,
            "linear_acceleration": {"x": ax, "y": ay, "z": self.GRAVITY},
            "linear_acceleration_covariance": [0.0] * 9,
        }

    @classmethod
    def from_ros(cls, r: Any) -> ImuSample:
        """From the decoded ``sensor_msgs/Imu`` fields (those of any IMU driver)."""
        stamp = int(r.header.stamp.sec) * 1_000_000_000 + int(r.header.stamp.nanosec)
        a = r.linear_acceleration
        return cls(stamp, float(r.angular_velocity.z), np.array([a.x, a.y], dtype=float))
