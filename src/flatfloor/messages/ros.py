"""flatfloor's messages as ROS 2 messages: type names, ``ros2msg`` schemas, CDR encode/decode.

This module is the one place that knows ROS 2 types. The MCAP log
(:mod:`flatfloor.io.mcap_log`), the live view and the multi-process transport all go through
it, so a topic carries the same bytes in a log, on the wire and in a ROS 2 system.

Every message class maps to one ROS 2 type, losslessly (``decode(encode(m))`` equals ``m``
bit for bit), so the mapping can be a wire format:

============================ ================================ ===========================
message                      ROS 2 type                       default topic
============================ ================================ ===========================
:class:`PlatformState`       flatfloor_msgs/PlatformState     ``/truth/state``
:class:`MocapPose`           flatfloor_msgs/MocapPose         ``/mocap/pose``
:class:`WheelEncoder`        sensor_msgs/JointState           ``/wheel/encoder``
:class:`StateEstimate`       flatfloor_msgs/StateEstimate     ``/observer/estimate``
:class:`PlannedTrajectory`   flatfloor_msgs/Trajectory        ``/planner/trajectory``
:class:`ReferenceState`      flatfloor_msgs/Reference         ``/controller/reference``
:class:`ControlRequest`      flatfloor_msgs/ControlRequest    ``/controller/request``
:class:`ThrusterCommand`     flatfloor_msgs/ThrusterCommand   ``/cmd/thrusters``
:class:`WheelCommand`        flatfloor_msgs/WheelCommand      ``/cmd/wheel``
:class:`PlantStats`          flatfloor_msgs/PlantStats        ``/plant/stats``
============================ ================================ ===========================

Standard types are used where one holds the message exactly (``sensor_msgs/JointState`` for
the wheel encoder) and embedded where one holds most of it: ``flatfloor_msgs/PlatformState``
and ``StateEstimate`` start with a ``nav_msgs/Odometry`` (REP 105 frames ``world`` →
``base_link``, body-frame twist, covariances) followed by the exact state (the heading not
wrapped, the world-frame velocity and the wheel speed, which Odometry cannot hold);
``flatfloor_msgs/MocapPose`` is a ``geometry_msgs/PoseStamped`` and a
``geometry_msgs/TwistStamped``. Our own types are defined by the documented ``.msg`` files in
``flatfloor/msg/`` (a ROS 2 package ``flatfloor_msgs``).

:func:`decode` also reads the plain standard types a real platform's recording has:
``nav_msgs/Odometry`` (→ :class:`PlatformState`, wheel speed NaN), ``geometry_msgs/PoseStamped``
(→ :class:`MocapPose`, velocity NaN) and ``sensor_msgs/JointState`` (→ :class:`WheelEncoder`).
For tools, :func:`tf_message` (``tf2_msgs/TFMessage`` on ``/tf``) and :func:`path_message`
(``nav_msgs/Path``) derive the standard views.

Encoding: CDR, little endian (the 4-byte encapsulation header ``00 01 00 00``), as ROS 2's
``rmw`` and MCAP's ``cdr`` message encoding. Times: ``header.stamp`` is ``stamp_ns``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flatfloor.errors import FlatfloorError
from flatfloor.messages.types import (
    ControlRequest,
    Message,
    MocapPose,
    PlannedTrajectory,
    PlatformState,
    ReferenceState,
    StateEstimate,
    ThrusterCommand,
    WheelCommand,
    WheelEncoder,
)
from flatfloor.model.se2 import quaternion_yaw

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
WHEEL_JOINT = "reaction_wheel"
"""Joint name of the reaction wheel in ``sensor_msgs/JointState``."""

SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"


@dataclass(frozen=True, slots=True)
class PlantStats(Message):
    """What the simulated actuators delivered since the start (the truth, for metrics).

    A log-only message (no node subscribes to it): published on ``/plant/stats``.
    impulse_Ns : thrust impulse [N s]; valve_open_s : valve-open time over all thrusters [s];
    wheel_saturated_s : time the wheel spent at its speed limit [s].
    """

    impulse_Ns: float
    valve_open_s: float
    wheel_saturated_s: float


class RosDecodeError(FlatfloorError):
    """Bytes that are not a valid CDR message of the expected type."""


TOPICS: dict[str, type[Message]] = {
    "/truth/state": PlatformState,
    "/mocap/pose": MocapPose,
    "/wheel/encoder": WheelEncoder,
    "/observer/estimate": StateEstimate,
    "/planner/trajectory": PlannedTrajectory,
    "/controller/reference": ReferenceState,
    "/controller/request": ControlRequest,
    "/cmd/thrusters": ThrusterCommand,
    "/cmd/wheel": WheelCommand,
    "/plant/stats": PlantStats,
}
"""Our topics and the message each carries."""

ROS_TYPES: dict[type[Message], str] = {
    PlatformState: "flatfloor_msgs/PlatformState",
    MocapPose: "flatfloor_msgs/MocapPose",
    WheelEncoder: "sensor_msgs/JointState",
    StateEstimate: "flatfloor_msgs/StateEstimate",
    PlannedTrajectory: "flatfloor_msgs/Trajectory",
    ReferenceState: "flatfloor_msgs/Reference",
    ControlRequest: "flatfloor_msgs/ControlRequest",
    ThrusterCommand: "flatfloor_msgs/ThrusterCommand",
    WheelCommand: "flatfloor_msgs/WheelCommand",
    PlantStats: "flatfloor_msgs/PlantStats",
}
"""The ROS 2 type of each message class (what :func:`encode` writes)."""

# ----------------------------------------------------------------------------- schemas

_STANDARD: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    "geometry_msgs/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    "geometry_msgs/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    "geometry_msgs/TwistStamped": "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
    "geometry_msgs/Transform": (
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"
    ),
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
    ),
    "nav_msgs/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
    ),
    "nav_msgs/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "sensor_msgs/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n"
    ),
}
"""The standard ROS 2 definitions our messages use (field lists as in ROS 2 Humble/Jazzy)."""

_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}


def msg_definition(type_name: str) -> str:
    """The ``.msg`` text of one ROS 2 type (ours from ``flatfloor/msg/``, or a standard one)."""
    if type_name in _STANDARD:
        return _STANDARD[type_name]
    pkg, _, name = type_name.partition("/")
    if pkg != "flatfloor_msgs" or not name:
        raise KeyError(f"unknown ROS 2 type {type_name!r}")
    return resources.files("flatfloor").joinpath("msg", f"{name}.msg").read_text("utf-8")


def _field_types(text: str) -> list[str]:
    """The complex (non-primitive) field types of a .msg text, in order."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or "=" in line:  # blank, comment or constant
            continue
        base = line.split()[0].split("[", 1)[0]
        if base not in _PRIMITIVES and "/" in base:
            out.append(base)
    return out


@cache
def schema_text(type_name: str) -> str:
    """The ``ros2msg`` schema of a type: its definition, then every type it uses, each after
    a line of 80 ``=`` and ``MSG: pkg/Type`` (the format of ROS 2 bags and MCAP)."""
    parts = [msg_definition(type_name)]
    seen = {type_name}
    queue = _field_types(parts[0])
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = msg_definition(dep)
        parts.append(f"{'=' * 80}\nMSG: {dep}\n{text}")
        queue.extend(_field_types(text))
    return "\n".join(p.rstrip("\n") for p in parts) + "\n"


def ros_type(msg_type: type[Message]) -> str:
    """The ROS 2 type name of a message class, e.g. ``flatfloor_msgs/ThrusterCommand``."""
    try:
        return ROS_TYPES[msg_type]
    except KeyError:
        raise KeyError(f"{msg_type.__name__} has no ROS 2 type") from None


def ros_schema(msg_type: type[Message]) -> tuple[str, str]:
    """(schema name, ``ros2msg`` schema text) of a message class."""
    name = ros_type(msg_type)
    return name, schema_text(name)


# ----------------------------------------------------------------------------- CDR layouts

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian


class _Layout:
    """Builds a ``struct`` format for a CDR message of fixed shape, with the alignment padding
    CDR needs (each primitive aligned to its size, counted from after the encapsulation)."""

    def __init__(self) -> None:
        self.parts = ["<4s"]
        self.offset = 0

    def _align(self, size: int) -> None:
        pad = -self.offset % size
        if pad:
            self.parts.append(f"{pad}x")
            self.offset += pad

    def prim(self, code: str, count: int = 1) -> _Layout:
        size = struct.calcsize("<" + code)
        self._align(size)
        self.parts.append(f"{count}{code}")
        self.offset += size * count
        return self

    def string(self, value: bytes) -> _Layout:
        """A string of fixed content: uint32 length (with the NUL), then the bytes and NUL;
        its values are ``(len(value) + 1, value)``."""
        self.prim("I")
        self.parts.append(f"{len(value) + 1}s")
        self.offset += len(value) + 1
        return self

    def header(self, frame: bytes) -> _Layout:
        """``std_msgs/Header``: values ``(sec, nanosec, len(frame) + 1, frame)``."""
        return self.prim("i").prim("I").string(frame)

    def build(self) -> struct.Struct:
        return struct.Struct("".join(self.parts))


_W = WORLD_FRAME.encode()
_B = BODY_FRAME.encode()
_NW = len(_W) + 1
_NB = len(_B) + 1
_ZERO36 = (0.0,) * 36


def _stamp(ns: int) -> tuple[int, int]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return sec, nsec


def _odometry_layout(extra_doubles: int) -> struct.Struct:
    return (
        _Layout().header(_W).string(_B).prim("d", 7 + 36 + 6 + 36).prim("d", extra_doubles)
    ).build()


_PLATFORM_STATE = _odometry_layout(7)
_STATE_ESTIMATE = _odometry_layout(7 + 49)
_MOCAP = _Layout().header(_W).prim("d", 7).header(_W).prim("d", 6).build()
_WHEEL_COMMAND = _Layout().header(_B).prim("d").build()
_PLANT_STATS = _Layout().header(b"").prim("d", 3).build()
_JOINT_STATE = (
    _Layout().header(_B).prim("I").string(WHEEL_JOINT.encode())
    .prim("I").prim("I").prim("d").prim("I").build()
)
_TF = _Layout().prim("I").header(_W).string(_B).prim("d", 7).build()


@cache
def _thruster_layout(n: int) -> struct.Struct:
    return _Layout().header(_B).prim("I").prim("?", n).build()


@cache
def _request_layout(n: int) -> struct.Struct:
    return _Layout().header(_B).prim("d").prim("I").prim("d", n).build()


@cache
def _reference_layout(n: int) -> struct.Struct:
    return _Layout().header(_W).prim("d", 8).prim("I").prim("d", n).build()


def _body_twist(theta: float, vx: float, vy: float) -> tuple[float, float]:
    c, s = math.cos(theta), math.sin(theta)
    return c * vx + s * vy, -s * vx + c * vy


def _odometry_values(x: list[float], pose_cov: Any, twist_cov: Any) -> tuple[Any, ...]:
    """Odometry's pose, pose covariance, twist and twist covariance of a state (a list)."""
    px, py, th, vx, vy, om = x[:6]
    c, s = math.cos(th), math.sin(th)
    return (
        px, py, 0.0, 0.0, 0.0, math.sin(0.5 * th), math.cos(0.5 * th), *pose_cov,
        c * vx + s * vy, -s * vx + c * vy, 0.0, 0.0, 0.0, om, *twist_cov,
    )


_POSE_SLOTS = tuple(6 * i + j for i in (0, 1, 5) for j in (0, 1, 5))
"""Odometry's covariance entries of (x, y, yaw) in (x, y, z, roll, pitch, yaw); the same
places hold (vx, vy, wz) in the twist's (vx, vy, vz, wx, wy, wz)."""


def _estimate_covariances(theta: float, p: list[float]) -> tuple[list[float], list[float]]:
    """Odometry's 6 × 6 pose and twist covariances from the 7 × 7 state covariance (row-major
    list): the (x, y, θ) block, and the (ẋ, ẏ, θ̇) block rotated into the body frame,
    R P Rᵀ with R = [[c, s, 0], [−s, c, 0], [0, 0, 1]] (written out: this runs every tick)."""
    pose = [0.0] * 36
    for slot, k in zip(_POSE_SLOTS, (0, 1, 2, 7, 8, 9, 14, 15, 16), strict=True):
        pose[slot] = p[k]
    c, s = math.cos(theta), math.sin(theta)
    xx, xy, xw = p[24], p[25], p[26]
    yx, yy, yw = p[31], p[32], p[33]
    wx, wy, ww = p[38], p[39], p[40]
    cc, ss, cs = c * c, s * s, c * s
    twist = [0.0] * 36
    twist[0] = cc * xx + cs * (xy + yx) + ss * yy
    twist[1] = -cs * xx + cc * xy - ss * yx + cs * yy
    twist[5] = c * xw + s * yw
    twist[6] = -cs * xx - ss * xy + cc * yx + cs * yy
    twist[7] = ss * xx - cs * (xy + yx) + cc * yy
    twist[11] = -s * xw + c * yw
    twist[30] = c * wx + s * wy
    twist[31] = -s * wx + c * wy
    twist[35] = ww
    return pose, twist


# ----------------------------------------------------------------------------- encode


_PS_HEAD = struct.Struct(_PLATFORM_STATE.format[: -len(f"{7 + 36 + 6 + 36}d7d")] + "7d")
_PS_ALL = struct.Struct(_PS_HEAD.format + "288x6d288x7d")
"""The whole ``flatfloor_msgs/PlatformState`` of the truth in one struct: its covariances
(zero) are pad bytes."""
assert _PS_ALL.size == _PLATFORM_STATE.size
_NS = 1_000_000_000


def _enc_platform_state(m: PlatformState) -> bytes:
    # the truth's covariances are zero: pad bytes of the struct (this runs every tick)
    px, py, th, vx, vy, om, ww = m.x.tolist()
    c, s = math.cos(th), math.sin(th)
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _PS_ALL.pack(_ENCAPSULATION, sec, nsec, _NW, _W, _NB, _B,
                        px, py, 0.0, 0.0, 0.0, math.sin(0.5 * th), math.cos(0.5 * th),
                        c * vx + s * vy, -s * vx + c * vy, 0.0, 0.0, 0.0, om,
                        px, py, th, vx, vy, om, ww)


def _enc_state_estimate(m: StateEstimate) -> bytes:
    x = m.x.tolist()
    p = np.asarray(m.covariance, dtype=float).ravel().tolist()
    pose_cov, twist_cov = _estimate_covariances(x[2], p)
    return _STATE_ESTIMATE.pack(
        _ENCAPSULATION, *_stamp(m.stamp_ns), _NW, _W, _NB, _B,
        *_odometry_values(x, pose_cov, twist_cov), *x, *p,
    )


def _floats(a: Any) -> list[float]:
    """The values of a small array (or sequence) as Python floats."""
    return a.tolist() if isinstance(a, np.ndarray) else [float(v) for v in a]


def _enc_mocap(m: MocapPose) -> bytes:
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    w, qx, qy, qz = _floats(m.orientation)
    px, py = _floats(m.position)
    vx, vy = _floats(m.velocity)
    return _MOCAP.pack(
        _ENCAPSULATION, sec, nsec, _NW, _W, px, py, 0.0, qx, qy, qz, w, sec, nsec, _NW, _W,
        vx, vy, 0.0, 0.0, 0.0, float(m.angular_velocity),
    )


_WHEEL_JOINT_B = WHEEL_JOINT.encode()
_NJ = len(_WHEEL_JOINT_B) + 1


def _enc_encoder(m: WheelEncoder) -> bytes:
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _JOINT_STATE.pack(
        _ENCAPSULATION, sec, nsec, _NB, _B, 1, _NJ, _WHEEL_JOINT_B, 0, 1, float(m.speed), 0,
    )


def _enc_thrusters(m: ThrusterCommand) -> bytes:
    on = np.asarray(m.on, dtype=bool)
    n = len(on)
    return _thruster_layout(n).pack(
        _ENCAPSULATION, *_stamp(m.stamp_ns), _NB, _B, n, *on.tolist()
    )


def _enc_wheel(m: WheelCommand) -> bytes:
    return _WHEEL_COMMAND.pack(_ENCAPSULATION, *_stamp(m.stamp_ns), _NB, _B, float(m.torque))


def _enc_request(m: ControlRequest) -> bytes:
    u = np.asarray(m.u, dtype=float)
    n = len(u) - 1
    return _request_layout(n).pack(
        _ENCAPSULATION, *_stamp(m.stamp_ns), _NB, _B, float(u[0]), n, *u[1:].tolist()
    )


def _enc_reference(m: ReferenceState) -> bytes:
    u = np.asarray(m.u, dtype=float)
    n = len(u) - 1
    return _reference_layout(n).pack(
        _ENCAPSULATION, *_stamp(m.stamp_ns), _NW, _W,
        *np.asarray(m.x, dtype=float).tolist(), float(u[0]), n, *u[1:].tolist(),
    )


def encode_references(stamps: Sequence[int], x: NDArray[np.float64], u: NDArray[np.float64]
                      ) -> list[bytes]:
    """The CDR bytes of ``ReferenceState(stamps[k], x[k], u)`` for every k, as :func:`encode`
    gives them (a reference computed after a run, logged block by block)."""
    u = np.asarray(u, dtype=float)
    n = len(u) - 1
    pack = _reference_layout(n).pack
    tail = (float(u[0]), n, *u[1:].tolist())
    rows = np.asarray(x, dtype=float).tolist()
    out = []
    for stamp, row in zip(stamps, rows, strict=True):
        sec, nsec = divmod(int(stamp), _NS)
        out.append(pack(_ENCAPSULATION, sec, nsec, _NW, _W, *row, *tail))
    return out


def _enc_stats(m: PlantStats) -> bytes:
    return _PLANT_STATS.pack(
        _ENCAPSULATION, *_stamp(m.stamp_ns), 1, b"",
        float(m.impulse_Ns), float(m.valve_open_s), float(m.wheel_saturated_s),
    )


class _Writer:
    """CDR writer for messages of variable shape (rare ones: trajectories, paths)."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION)

    def _align(self, size: int) -> None:
        self.buf.extend(b"\x00" * (-(len(self.buf) - 4) % size))

    def pack(self, code: str, *values: Any) -> None:
        self._align(_struct("<" + code[-1]).size)
        self.buf.extend(_struct("<" + code).pack(*values))

    def string(self, s: str) -> None:
        b = s.encode()
        self.pack("I", len(b) + 1)
        self.buf.extend(b + b"\x00")

    def header(self, stamp_ns: int, frame: str) -> None:
        self.pack("iI", *_stamp(stamp_ns))
        self.string(frame)


def _enc_trajectory(m: PlannedTrajectory) -> bytes:
    w = _Writer()
    w.header(m.stamp_ns, WORLD_FRAME)
    t = np.asarray(m.t, dtype=float).tolist()
    x = np.asarray(m.x, dtype=float).tolist()
    u = np.asarray(m.u, dtype=float).tolist()
    dx = np.asarray(m.dx, dtype=float).tolist()
    w.pack("I", len(t))
    n = len(u[0]) - 1 if u else 0
    if t:
        w._align(8)
    # a knot: 16 doubles, the forces' count, 4 bytes of padding, the forces; it ends on an
    # 8-byte boundary, so every knot has the same layout
    knot = struct.Struct(f"<16dI4x{n}d" if n else "<16dI")
    for k in range(len(t)):
        if not n and k:
            w._align(8)
        w.buf += knot.pack(t[k], *x[k], *dx[k], u[k][0], n, *u[k][1:])
    return bytes(w.buf)


_ENCODERS: dict[type[Message], Callable[[Any], bytes]] = {
    PlatformState: _enc_platform_state,
    StateEstimate: _enc_state_estimate,
    MocapPose: _enc_mocap,
    WheelEncoder: _enc_encoder,
    ThrusterCommand: _enc_thrusters,
    WheelCommand: _enc_wheel,
    ControlRequest: _enc_request,
    ReferenceState: _enc_reference,
    PlannedTrajectory: _enc_trajectory,
    PlantStats: _enc_stats,
}


def encode(msg: Message) -> bytes:
    """The message as CDR bytes of its ROS 2 type (:func:`ros_type`)."""
    try:
        enc = _ENCODERS[type(msg)]
    except KeyError:
        raise KeyError(f"{type(msg).__name__} has no ROS 2 type") from None
    return enc(msg)


def encoder_for(msg_type: type[Message]) -> Callable[[Message], bytes]:
    """The encode function of one message class (skips the dispatch of :func:`encode`)."""
    return _ENCODERS[msg_type]


# ----------------------------------------------------------------------------- views


def tf_message(state: PlatformState, child_frame: str = BODY_FRAME) -> bytes:
    """``tf2_msgs/TFMessage`` with the transform ``world`` → ``child_frame`` of a state."""
    x0, x1, th = _floats(state.x)[:3]
    sec, nsec = divmod(int(state.stamp_ns), _NS)
    if child_frame == BODY_FRAME:
        return _TF.pack(_ENCAPSULATION, 1, sec, nsec, _NW, _W, _NB, _B, x0, x1,
                        0.0, 0.0, 0.0, math.sin(0.5 * th), math.cos(0.5 * th))
    child = child_frame.encode()
    layout = _Layout().prim("I").header(_W).string(child).prim("d", 7).build()
    return layout.pack(
        _ENCAPSULATION, 1, sec, nsec, _NW, _W, len(child) + 1, child,
        x0, x1, 0.0, 0.0, 0.0, math.sin(0.5 * th), math.cos(0.5 * th),
    )


def path_message(traj: PlannedTrajectory, max_poses: int = 2000) -> bytes:
    """``nav_msgs/Path`` of a planned trajectory's knots (every k-th beyond ``max_poses``)."""
    w = _Writer()
    w.header(traj.stamp_ns, WORLD_FRAME)
    t = np.asarray(traj.t, dtype=float)
    x = np.asarray(traj.x, dtype=float)
    step = max(1, math.ceil(len(t) / max_poses))
    idx = range(0, len(t), step)
    w.pack("I", len(idx))
    for k in idx:
        w.header(traj.stamp_ns + int(round(t[k] * 1e9)), WORLD_FRAME)
        th = float(x[k, 2])
        w.pack("7d", x[k, 0], x[k, 1], 0.0, 0.0, 0.0, math.sin(0.5 * th), math.cos(0.5 * th))
    return bytes(w.buf)


# ----------------------------------------------------------------------------- decode


class _Reader:
    """Sequential CDR reader (either byte order), alignment counted after the encapsulation."""

    __slots__ = ("b", "p", "e")

    def __init__(self, data: bytes | memoryview) -> None:
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise RosDecodeError("not a CDR message (bad encapsulation header)")
        self.b = data
        self.p = 4
        self.e = "<" if data[1] == 1 else ">"

    def _get(self, code: str, size: int, count: int = 1) -> tuple[Any, ...]:
        r = (self.p - 4) % size
        if r:
            self.p += size - r
        fmt = _struct(self.e + (f"{count}{code}" if count != 1 else code))
        v = fmt.unpack_from(self.b, self.p)
        self.p += fmt.size
        return v

    def u32(self) -> int:
        return self._get("I", 4)[0]

    def f64(self, count: int = 1) -> tuple[float, ...]:
        return self._get("d", 8, count)

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            return ""
        end = self.p + n
        if end > len(self.b):
            raise struct.error("string past the end")
        s = bytes(self.b[self.p : end - 1]).decode("utf-8", "replace")
        self.p = end
        return s

    def header(self) -> tuple[int, str]:
        sec, nsec = self._get("iI", 4)
        return sec * 1_000_000_000 + nsec, self.string()

    def f64_seq(self) -> tuple[float, ...]:
        n = self.u32()
        return self.f64(n) if n else ()

    def bool_seq(self) -> NDArray[np.bool_]:
        n = self.u32()
        if self.p + n > len(self.b):
            raise struct.error("sequence past the end")
        v = np.frombuffer(self.b, np.uint8, n, self.p) != 0
        self.p += n
        return v

    def string_seq(self) -> list[str]:
        return [self.string() for _ in range(self.u32())]


@cache
def _struct(fmt: str) -> struct.Struct:
    return struct.Struct(fmt)


def _yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    return quaternion_yaw(np.array([qw, qx, qy, qz]))


def _read_odometry(r: _Reader) -> tuple[int, tuple[float, ...], tuple[float, ...],
                                        tuple[float, ...], tuple[float, ...]]:
    stamp, _ = r.header()
    r.string()
    pose = r.f64(7)
    pose_cov = r.f64(36)
    twist = r.f64(6)
    twist_cov = r.f64(36)
    return stamp, pose, pose_cov, twist, twist_cov


def _odometry_state(pose: tuple[float, ...], twist: tuple[float, ...]) -> NDArray[np.float64]:
    th = _yaw(*pose[3:7])
    c, s = math.cos(th), math.sin(th)
    bx, by = twist[0], twist[1]
    return np.array([pose[0], pose[1], th, c * bx - s * by, s * bx + c * by, twist[5], np.nan])


def _dec_platform_state(r: _Reader) -> PlatformState:
    stamp, *_ = _read_odometry(r)
    return PlatformState(stamp, np.array(r.f64(7)))


def _dec_odometry(r: _Reader) -> PlatformState:
    stamp, pose, _, twist, _ = _read_odometry(r)
    return PlatformState(stamp, _odometry_state(pose, twist))


def _dec_state_estimate(r: _Reader) -> StateEstimate:
    stamp, *_ = _read_odometry(r)
    x = np.array(r.f64(7))
    return StateEstimate(stamp, x, np.array(r.f64(49)).reshape(7, 7))


def _mocap_from(stamp: int, pose: tuple[float, ...], vel: NDArray[np.float64], w: float
                ) -> MocapPose:
    qx, qy, qz, qw = pose[3:7]
    q = np.array([qw, qx, qy, qz])
    return MocapPose(stamp, np.array(pose[0:2]), q, _yaw(qx, qy, qz, qw), vel, w)


def _dec_mocap(r: _Reader) -> MocapPose:
    stamp, _ = r.header()
    pose = r.f64(7)
    r.header()
    tw = r.f64(6)
    return _mocap_from(stamp, pose, np.array(tw[0:2]), tw[5])


def _dec_pose_stamped(r: _Reader) -> MocapPose:
    stamp, _ = r.header()
    return _mocap_from(stamp, r.f64(7), np.full(2, np.nan), math.nan)


def _dec_joint_state(r: _Reader) -> WheelEncoder:
    stamp, _ = r.header()
    names = r.string_seq()
    r.f64_seq()
    vel = r.f64_seq()
    k = names.index(WHEEL_JOINT) if WHEEL_JOINT in names else 0
    return WheelEncoder(stamp, float(vel[k]) if k < len(vel) else math.nan)


def _dec_thrusters(r: _Reader) -> ThrusterCommand:
    stamp, _ = r.header()
    return ThrusterCommand(stamp, r.bool_seq())


def _dec_wheel(r: _Reader) -> WheelCommand:
    stamp, _ = r.header()
    return WheelCommand(stamp, r.f64()[0])


def _dec_request(r: _Reader) -> ControlRequest:
    stamp, _ = r.header()
    tau = r.f64()
    return ControlRequest(stamp, np.array(tau + r.f64_seq()))


def _dec_reference(r: _Reader) -> ReferenceState:
    stamp, _ = r.header()
    x = np.array(r.f64(7))
    tau = r.f64()
    return ReferenceState(stamp, x, np.array(tau + r.f64_seq()))


def _dec_trajectory(r: _Reader) -> PlannedTrajectory:
    stamp, _ = r.header()
    n = r.u32()
    t, xs, dxs, us = [], [], [], []
    for _ in range(n):
        v = r.f64(16)
        t.append(v[0])
        xs.append(v[1:8])
        dxs.append(v[8:15])
        us.append(v[15:16] + r.f64_seq())
    nu = len(us[0]) if us else 1
    return PlannedTrajectory(
        stamp, np.array(t, dtype=float), np.array(xs, dtype=float).reshape(n, 7),
        np.array(us, dtype=float).reshape(n, nu), np.array(dxs, dtype=float).reshape(n, 7),
    )


def _dec_stats(r: _Reader) -> PlantStats:
    stamp, _ = r.header()
    return PlantStats(stamp, *r.f64(3))


_DECODERS: dict[str, Callable[[_Reader], Message]] = {
    "flatfloor_msgs/PlatformState": _dec_platform_state,
    "nav_msgs/Odometry": _dec_odometry,
    "flatfloor_msgs/StateEstimate": _dec_state_estimate,
    "flatfloor_msgs/MocapPose": _dec_mocap,
    "geometry_msgs/PoseStamped": _dec_pose_stamped,
    "sensor_msgs/JointState": _dec_joint_state,
    "flatfloor_msgs/ThrusterCommand": _dec_thrusters,
    "flatfloor_msgs/WheelCommand": _dec_wheel,
    "flatfloor_msgs/ControlRequest": _dec_request,
    "flatfloor_msgs/Reference": _dec_reference,
    "flatfloor_msgs/Trajectory": _dec_trajectory,
    "flatfloor_msgs/PlantStats": _dec_stats,
}

DECODABLE_TYPES = frozenset(_DECODERS)
"""ROS 2 types :func:`decode` turns into flatfloor messages."""


def _normalise_type(name: str) -> str:
    # ROS 2 spells types pkg/msg/Type in some places (rosbag2 metadata, rmw)
    parts = name.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 and parts[1] == "msg" else name


def decode(topic_or_type: str | type[Message], data: bytes | memoryview) -> Message:
    """A flatfloor message from CDR bytes.

    Parameters
    ----------
    topic_or_type : a ROS 2 type name (``"nav_msgs/Odometry"``, ``pkg/msg/Type`` too), one of
        our topics (``"/truth/state"``: its type in :data:`ROS_TYPES`) or a message class
    data : the CDR bytes (with the 4-byte encapsulation header)

    Raises
    ------
    KeyError : a type (or topic) this module does not read
    RosDecodeError : bytes that are not such a message (truncated, wrong type)
    """
    if isinstance(topic_or_type, type):
        name = ros_type(topic_or_type)
    elif topic_or_type.startswith("/"):
        if topic_or_type not in TOPICS:
            raise KeyError(f"no message type known for topic {topic_or_type}")
        name = ROS_TYPES[TOPICS[topic_or_type]]
    else:
        name = _normalise_type(topic_or_type)
    try:
        dec = _DECODERS[name]
    except KeyError:
        raise KeyError(f"cannot read ROS 2 type {name!r}") from None
    try:
        r = _Reader(data)
        return dec(r)
    except (struct.error, ValueError, IndexError) as e:
        raise RosDecodeError(f"{name}: cannot decode the message ({e})") from None


# ----------------------------------------------------------------------------- dicts


def _time(ns: int) -> dict[str, int]:
    sec, nsec = _stamp(ns)
    return {"sec": sec, "nanosec": nsec}


def _header(ns: int, frame: str) -> dict[str, Any]:
    return {"stamp": _time(ns), "frame_id": frame}


def _planar(x: Any) -> dict[str, float]:
    keys = ("x", "y", "theta", "vx", "vy", "omega", "wheel_speed")
    return {k: float(v) for k, v in zip(keys, np.asarray(x, dtype=float), strict=True)}


def _odometry_dict(stamp: int, x: Any, pose_cov: list[float], twist_cov: list[float]
                   ) -> dict[str, Any]:
    v = _odometry_values(np.asarray(x, dtype=float).tolist(), pose_cov, twist_cov)
    return {
        "header": _header(stamp, WORLD_FRAME),
        "child_frame_id": BODY_FRAME,
        "pose": {
            "pose": {"position": dict(zip("xyz", v[0:3], strict=True)),
                     "orientation": dict(zip("xyzw", v[3:7], strict=True))},
            "covariance": list(v[7:43]),
        },
        "twist": {
            "twist": {"linear": dict(zip("xyz", v[43:46], strict=True)),
                      "angular": dict(zip("xyz", v[46:49], strict=True))},
            "covariance": list(v[49:85]),
        },
    }


def to_ros(msg: Message) -> dict[str, Any]:
    """The message as the nested dict of its ROS 2 type's fields (the values :func:`encode`
    writes), e.g. for JSON, a ROS 2 bridge or to compare with another decoder."""
    s = msg.stamp_ns
    if isinstance(msg, PlatformState):
        return {"odometry": _odometry_dict(s, msg.x, list(_ZERO36), list(_ZERO36)),
                "state": _planar(msg.x)}
    if isinstance(msg, StateEstimate):
        p = np.asarray(msg.covariance, dtype=float)
        pose_cov, twist_cov = _estimate_covariances(float(msg.x[2]), p.ravel().tolist())
        return {"odometry": _odometry_dict(s, msg.x, pose_cov, twist_cov),
                "state": _planar(msg.x), "covariance": p.ravel().tolist()}
    if isinstance(msg, MocapPose):
        w, qx, qy, qz = (float(v) for v in msg.orientation)
        return {
            "pose": {"header": _header(s, WORLD_FRAME), "pose": {
                "position": {"x": float(msg.position[0]), "y": float(msg.position[1]), "z": 0.0},
                "orientation": {"x": qx, "y": qy, "z": qz, "w": w}}},
            "twist": {"header": _header(s, WORLD_FRAME), "twist": {
                "linear": {"x": float(msg.velocity[0]), "y": float(msg.velocity[1]), "z": 0.0},
                "angular": {"x": 0.0, "y": 0.0, "z": float(msg.angular_velocity)}}},
        }
    if isinstance(msg, WheelEncoder):
        return {"header": _header(s, BODY_FRAME), "name": [WHEEL_JOINT], "position": [],
                "velocity": [float(msg.speed)], "effort": []}
    if isinstance(msg, ThrusterCommand):
        return {"header": _header(s, BODY_FRAME),
                "on": [bool(v) for v in np.asarray(msg.on, dtype=bool)]}
    if isinstance(msg, WheelCommand):
        return {"header": _header(s, BODY_FRAME), "torque": float(msg.torque)}
    if isinstance(msg, ControlRequest):
        u = np.asarray(msg.u, dtype=float)
        return {"header": _header(s, BODY_FRAME), "torque": float(u[0]),
                "forces": u[1:].tolist()}
    if isinstance(msg, ReferenceState):
        u = np.asarray(msg.u, dtype=float)
        return {"header": _header(s, WORLD_FRAME), "state": _planar(msg.x),
                "torque": float(u[0]), "forces": u[1:].tolist()}
    if isinstance(msg, PlannedTrajectory):
        u = np.asarray(msg.u, dtype=float)
        return {"header": _header(s, WORLD_FRAME), "knots": [
            {"t": float(t), "state": _planar(x), "derivative": _planar(dx),
             "torque": float(uk[0]), "forces": uk[1:].tolist()}
            for t, x, dx, uk in zip(msg.t, msg.x, msg.dx, u, strict=True)
        ]}
    if isinstance(msg, PlantStats):
        return {"header": _header(s, ""), "impulse": float(msg.impulse_Ns),
                "valve_open": float(msg.valve_open_s),
                "wheel_saturated": float(msg.wheel_saturated_s)}
    raise KeyError(f"{type(msg).__name__} has no ROS 2 type")
