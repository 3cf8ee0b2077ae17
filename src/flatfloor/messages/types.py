"""Typed messages exchanged by nodes on named topics.

Each mirrors a ROS 2 type so topics map one to one onto a ROS 2 system:

============================ ====================================== =========================
message                      ROS 2 counterpart                      default topic
============================ ====================================== =========================
:class:`PlatformState`       nav_msgs/Odometry (+ wheel speed)      ``/truth/state``
:class:`MocapPose`           geometry_msgs/PoseStamped + Twist      ``/mocap/pose``
:class:`WheelEncoder`        std_msgs/Float64 (stamped)             ``/wheel/encoder``
:class:`StateEstimate`       nav_msgs/Odometry with covariance      ``/observer/estimate``
:class:`PlannedTrajectory`   trajectory knots (x, u, ẋ)              ``/planner/trajectory``
:class:`ReferenceState`      trajectory point (x, u)                ``/controller/reference``
:class:`ControlRequest`      continuous wrench request              ``/controller/request``
:class:`ThrusterCommand`     thruster command array (bool[])        ``/cmd/thrusters``
:class:`WheelCommand`        wheel torque command                   ``/cmd/wheel``
============================ ====================================== =========================

Times are integer nanoseconds (``stamp_ns``) on the executor's clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class Message:
    """Base of every message: ``stamp_ns`` is when the content is valid [ns]."""

    stamp_ns: int


@dataclass(frozen=True, slots=True)
class PlatformState(Message):
    """A full state x, shape (7,) — [x, y, θ, ẋ, ẏ, θ̇, ω_w]
    in [m, m, rad, m/s, m/s, rad/s, rad/s]."""

    x: NDArray[np.float64]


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


@dataclass(frozen=True, slots=True)
class WheelEncoder(Message):
    """Measured reaction-wheel speed [rad/s]."""

    speed: float


@dataclass(frozen=True, slots=True)
class StateEstimate(Message):
    """Estimated state x̂, shape (7,), and its covariance, shape (7, 7)."""

    x: NDArray[np.float64]
    covariance: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ReferenceState(Message):
    """The planned state, shape (7,), and input, shape (1 + n,), at ``stamp_ns``."""

    x: NDArray[np.float64]
    u: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ControlRequest(Message):
    """Continuous control of the relaxed model u = [τ, f_0 … f_{n-1}] [N m, N …]."""

    u: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ThrusterCommand(Message):
    """Valve commands, shape (n,), True = open."""

    on: NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class WheelCommand(Message):
    """Motor torque on the reaction wheel [N m]."""

    torque: float


@dataclass(frozen=True, slots=True)
class PlannedTrajectory(Message):
    """A planned trajectory's knots: t (N,) [s], x (N, 7), u (N, 1 + n), dx = ẋ (N, 7)."""

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    u: NDArray[np.float64]
    dx: NDArray[np.float64]
