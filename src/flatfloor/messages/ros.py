"""flatfloor's messages as ROS 2 messages: the fields of each type, CDR encode/decode.

This module is the one place that maps our messages onto ROS 2 types. The MCAP log
(:mod:`flatfloor.io.mcap_log`), the live view and the multi-process transport all go through
it, so a topic carries the same bytes in a log, on the wire and in a ROS 2 system.

The ROS 2 type and default topic of each message class are declared with the class
(:mod:`flatfloor.messages.types`, listed in :mod:`flatfloor.messages`); the layout is the
``.msg`` definition (:mod:`flatfloor.messages.schemas`). The CDR codec is mcap_ros2's
dynamic serializer and deserializer (mcap-ros2-support) built from those definitions; what is
written here is only which value goes in which field (:func:`to_ros`) and back. Every message
class maps to its type losslessly (``decode(encode(m))`` equals ``m`` bit for bit), so the
mapping can be a wire format.

Standard types are used where one holds the message exactly (``sensor_msgs/JointState`` for
the wheel encoder) and embedded where one holds most of it: ``flatfloor_msgs/PlatformState``
and ``StateEstimate`` start with a ``nav_msgs/Odometry`` (REP 105 frames ``world`` →
``base_link``, body-frame twist, covariances) followed by the exact state (the heading not
wrapped, the world-frame velocity and the wheel speed, which Odometry cannot hold);
``flatfloor_msgs/MocapPose`` is a ``geometry_msgs/PoseStamped`` and a
``geometry_msgs/TwistStamped``. Our own types are defined by the documented ``.msg`` files in
``flatfloor/msg/`` (a ROS 2 package ``flatfloor_msgs``).

:func:`decode` also reads the plain standard types a real platform's recording has (each
class's declared alternates): ``nav_msgs/Odometry`` (→ :class:`PlatformState`, wheel speed
NaN), ``geometry_msgs/PoseStamped`` (→ :class:`MocapPose`, velocity NaN). For tools,
:func:`tf_message` (``tf2_msgs/TFMessage`` on ``/tf``) and :func:`path_message`
(``nav_msgs/Path``) derive the standard views (:data:`VIEWS`).

For speed, the messages a run logs at every tick (and :func:`tf_message`,
:func:`encode_references`) are encoded by the hand-written ``struct`` layouts of
:mod:`flatfloor.messages.cdr_fast`, which write the same bytes (checked against the library's
serializer from the ``.msg`` files by ``tests/messages/test_cdr_fast.py``); :func:`to_ros`
stays the definition of which value goes in which field. Decoding is the library's.

Encoding: CDR, little endian (the 4-byte encapsulation header ``00 01 00 00``), as ROS 2's
``rmw`` and MCAP's ``cdr`` message encoding. Times: ``header.stamp`` is ``stamp_ns``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from typing import Any

import numpy as np

# mcap-ros2-support's CDR codec, generated from a ros2msg schema (the module the package's
# own Writer and DecoderFactory use)
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
from numpy.typing import NDArray

from flatfloor.errors import FlatfloorError
from flatfloor.messages import cdr_fast, topics
from flatfloor.messages.registry import MESSAGES, by_topic, spec_of
from flatfloor.messages.schemas import SCHEMA_ENCODING, msg_definition, normalise_type, schema_text
from flatfloor.messages.types import (
    ControlRequest,
    Message,
    MocapPose,
    PlannedTrajectory,
    PlantStats,
    PlatformState,
    ReferenceState,
    StateEstimate,
    ThrusterCommand,
    WheelCommand,
    WheelEncoder,
)
from flatfloor.model.se2 import quaternion_yaw

__all__ = [
    "BODY_FRAME", "DECODABLE_TYPES", "MESSAGE_ENCODING", "PLAN_SERVICE_TYPE", "PlantStats",
    "ROS_TYPES", "RosDecodeError", "SCHEMA_ENCODING", "TOPICS", "VIEWS", "WHEEL_JOINT",
    "WORLD_FRAME", "decode", "decode_fields", "decode_plan_request", "decode_plan_response",
    "encode", "encode_fields", "encode_plan_request", "encode_plan_response", "encode_references",
    "encoder_for", "mocap_parts", "msg_definition", "odometry_message", "path_message",
    "ros_schema", "ros_type", "schema_text", "tf_message", "to_ros", "twist_of",
]

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
WHEEL_JOINT = "reaction_wheel"
"""Joint name of the reaction wheel in ``sensor_msgs/JointState``."""

MESSAGE_ENCODING = "cdr"
TF_TYPE = "tf2_msgs/TFMessage"
PATH_TYPE = "nav_msgs/Path"
VIEWS: dict[str, str] = {topics.TF: TF_TYPE, topics.PLANNER_PATH: PATH_TYPE}
"""The standard views a run's log derives: topic → ROS 2 type (:func:`tf_message`,
:func:`path_message`)."""

TOPICS: dict[str, type[Message]] = {s.topic: s.cls for s in MESSAGES.values()}
"""Default topic → the message class it carries (from the registry)."""

ROS_TYPES: dict[type[Message], str] = {s.cls: s.ros_type for s in MESSAGES.values()}
"""Message class → the ROS 2 type :func:`encode` writes (from the registry)."""

_NS = 1_000_000_000
_ENCAPSULATIONS = (b"\x00\x00", b"\x00\x01")  # CDR, big or little endian


class RosDecodeError(FlatfloorError):
    """Bytes that are not a valid CDR message of the expected type."""


def ros_type(msg_type: type[Message]) -> str:
    """The ROS 2 type name of a message class, e.g. ``flatfloor_msgs/ThrusterCommand``."""
    try:
        return spec_of(msg_type).ros_type
    except KeyError:
        raise KeyError(f"{msg_type.__name__} has no ROS 2 type") from None


def ros_schema(msg_type: type[Message]) -> tuple[str, str]:
    """(schema name, ``ros2msg`` schema text) of a message class."""
    name = ros_type(msg_type)
    return name, schema_text(name)


# ----------------------------------------------------------------------------- the codec


@cache
def _serializer(type_name: str) -> Callable[[Any], bytes]:
    """mcap_ros2's CDR encoder of a ROS 2 type (fields as nested dicts → bytes)."""
    return serialize_dynamic(type_name, schema_text(type_name))[type_name]


@cache
def _deserializer(type_name: str) -> Callable[[bytes], Any]:
    """mcap_ros2's CDR decoder of a ROS 2 type (bytes → fields as nested objects)."""
    return generate_dynamic(type_name, schema_text(type_name))[type_name]


# ----------------------------------------------------------------------------- to ROS 2


def _time(ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(ns), _NS)
    return {"sec": sec, "nanosec": nsec}


def _header(ns: int, frame: str) -> dict[str, Any]:
    return {"stamp": _time(ns), "frame_id": frame}


def _floats(a: Any) -> list[float]:
    """The values of a small array (or sequence) as Python floats."""
    return a.tolist() if isinstance(a, np.ndarray) else [float(v) for v in a]


_PLANAR_KEYS = ("x", "y", "theta", "vx", "vy", "omega", "wheel_speed")


def _planar(x: Any) -> dict[str, float]:
    """``flatfloor_msgs/PlanarState`` of a state, shape (7,)."""
    return dict(zip(_PLANAR_KEYS, np.asarray(x, dtype=float).tolist(), strict=True))


def _yaw_rotation(theta: float) -> dict[str, float]:
    """``geometry_msgs/Quaternion`` of a rotation by ``theta`` [rad] about z."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * theta), "w": math.cos(0.5 * theta)}


def _odometry(stamp: int, x: list[float], pose_cov: list[float], twist_cov: list[float]
              ) -> dict[str, Any]:
    """``nav_msgs/Odometry`` of a state (a list): ``world`` → ``base_link``, the twist in
    the body frame."""
    px, py, th, vx, vy, om = x[:6]
    c, s = math.cos(th), math.sin(th)
    return {
        "header": _header(stamp, WORLD_FRAME),
        "child_frame_id": BODY_FRAME,
        "pose": {"pose": {"position": {"x": px, "y": py, "z": 0.0},
                          "orientation": _yaw_rotation(th)},
                 "covariance": pose_cov},
        "twist": {"twist": {"linear": {"x": c * vx + s * vy, "y": -s * vx + c * vy, "z": 0.0},
                            "angular": {"x": 0.0, "y": 0.0, "z": om}},
                  "covariance": twist_cov},
    }


def _platform_state_fields(m: PlatformState) -> dict[str, Any]:
    x = np.asarray(m.x, dtype=float).tolist()
    # the truth is exact: zero covariances
    return {"odometry": _odometry(m.stamp_ns, x, [0.0] * 36, [0.0] * 36), "state": _planar(x)}


def _state_estimate_fields(m: StateEstimate) -> dict[str, Any]:
    x = np.asarray(m.x, dtype=float).tolist()
    p = np.asarray(m.covariance, dtype=float).ravel().tolist()
    pose_cov, twist_cov = cdr_fast.estimate_covariances(x[2], p)
    return {"odometry": _odometry(m.stamp_ns, x, pose_cov, twist_cov), "state": _planar(x),
            "covariance": p}


def _mocap_fields(m: MocapPose) -> dict[str, Any]:
    header = _header(m.stamp_ns, WORLD_FRAME)
    w, qx, qy, qz = _floats(m.orientation)
    px, py = _floats(m.position)
    vx, vy = _floats(m.velocity)
    return {
        "pose": {"header": header, "pose": {
            "position": {"x": px, "y": py, "z": 0.0},
            "orientation": {"x": qx, "y": qy, "z": qz, "w": w}}},
        "twist": {"header": header, "twist": {
            "linear": {"x": vx, "y": vy, "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": float(m.angular_velocity)}}},
    }


def _encoder_fields(m: WheelEncoder) -> dict[str, Any]:
    return {"header": _header(m.stamp_ns, BODY_FRAME), "name": [WHEEL_JOINT], "position": [],
            "velocity": [float(m.speed)], "effort": []}


def _thrusters_fields(m: ThrusterCommand) -> dict[str, Any]:
    return {"header": _header(m.stamp_ns, BODY_FRAME),
            "on": np.asarray(m.on, dtype=bool).tolist()}


def _wheel_fields(m: WheelCommand) -> dict[str, Any]:
    return {"header": _header(m.stamp_ns, BODY_FRAME), "torque": float(m.torque)}


def _request_fields(m: ControlRequest) -> dict[str, Any]:
    u = np.asarray(m.u, dtype=float).tolist()
    return {"header": _header(m.stamp_ns, BODY_FRAME), "torque": u[0], "forces": u[1:]}


def _reference_fields(m: ReferenceState) -> dict[str, Any]:
    u = np.asarray(m.u, dtype=float).tolist()
    return {"header": _header(m.stamp_ns, WORLD_FRAME), "state": _planar(m.x),
            "torque": u[0], "forces": u[1:]}


def _trajectory_fields(m: PlannedTrajectory) -> dict[str, Any]:
    u = np.asarray(m.u, dtype=float).tolist()
    return {"header": _header(m.stamp_ns, WORLD_FRAME), "knots": [
        {"t": t, "state": _planar(x), "derivative": _planar(dx), "torque": uk[0],
         "forces": uk[1:]}
        for t, x, dx, uk in zip(np.asarray(m.t, dtype=float).tolist(),
                                np.asarray(m.x, dtype=float), np.asarray(m.dx, dtype=float), u,
                                strict=True)
    ]}


def _stats_fields(m: PlantStats) -> dict[str, Any]:
    return {"header": _header(m.stamp_ns, ""), "impulse": float(m.impulse_Ns),
            "valve_open": float(m.valve_open_s),
            "wheel_saturated": float(m.wheel_saturated_s),
            "gas_used": float(m.gas_used_kg), "gas_usable": float(m.gas_usable_kg)}


_TO_ROS: dict[type[Message], Callable[[Any], dict[str, Any]]] = {
    PlatformState: _platform_state_fields,
    MocapPose: _mocap_fields,
    WheelEncoder: _encoder_fields,
    StateEstimate: _state_estimate_fields,
    ReferenceState: _reference_fields,
    ControlRequest: _request_fields,
    ThrusterCommand: _thrusters_fields,
    WheelCommand: _wheel_fields,
    PlannedTrajectory: _trajectory_fields,
    PlantStats: _stats_fields,
}


def _to_ros_of(msg_type: type[Message]) -> Callable[[Any], dict[str, Any]]:
    """How a class's messages become their ROS 2 fields: the table above, or the class's own
    ``to_ros(self)`` (a message defined with its mapping, e.g. a sensor's)."""
    fields = _TO_ROS.get(msg_type)
    if fields is None:
        fields = getattr(msg_type, "to_ros", None)
    if fields is None:
        raise KeyError(f"{msg_type.__name__} has no ROS 2 type")
    return fields


def to_ros(msg: Message) -> dict[str, Any]:
    """The message as the nested dict of its ROS 2 type's fields (what :func:`encode`
    writes), e.g. for JSON, a ROS 2 bridge or to compare with another decoder."""
    return _to_ros_of(type(msg))(msg)


@cache
def _library_encoder_for(msg_type: type[Message]) -> Callable[[Message], bytes]:
    """The library's encoder of one message class: its fields (:func:`to_ros`) serialised by
    mcap_ros2 from the ``.msg`` schema."""
    fields = _to_ros_of(msg_type)
    serialize = _serializer(ros_type(msg_type))
    return lambda msg: serialize(fields(msg))


@cache
def encoder_for(msg_type: type[Message]) -> Callable[[Message], bytes]:
    """The encode function of one message class (skips the dispatch of :func:`encode`): the
    hand-written one of :mod:`flatfloor.messages.cdr_fast` where there is one (the same
    bytes), else the library's."""
    ros_type(msg_type)  # a KeyError for a class that is not a registered message
    fast = cdr_fast.ENCODERS.get(msg_type)
    return fast if fast is not None else _library_encoder_for(msg_type)


def encode(msg: Message) -> bytes:
    """The message as CDR bytes of its ROS 2 type (:func:`ros_type`)."""
    try:
        enc = encoder_for(type(msg))
    except KeyError:
        raise KeyError(f"{type(msg).__name__} has no ROS 2 type") from None
    return enc(msg)


def _library_encode_references(stamps: Sequence[int], x: NDArray[np.float64],
                               u: NDArray[np.float64]) -> list[bytes]:
    enc = _library_encoder_for(ReferenceState)
    u = np.asarray(u, dtype=float)
    rows = np.asarray(x, dtype=float)
    return [enc(ReferenceState(int(s), row, u)) for s, row in zip(stamps, rows, strict=True)]


def encode_references(stamps: Sequence[int], x: NDArray[np.float64], u: NDArray[np.float64]
                      ) -> list[bytes]:
    """The CDR bytes of ``ReferenceState(stamps[k], x[k], u)`` for every k, as :func:`encode`
    gives them (a reference computed after a run, logged block by block; the hand-written
    encoder of :mod:`flatfloor.messages.cdr_fast`).

    Parameters
    ----------
    stamps : (k,) [ns]
    x : (k, 7) reference states
    u : (1 + n,) the input of every one
    """
    return cdr_fast.encode_references(stamps, x, u)


# ----------------------------------------------------------------------------- views


def _library_tf_message(state: PlatformState, child_frame: str = BODY_FRAME) -> bytes:
    x0, x1, th = _floats(state.x)[:3]
    return _serializer(TF_TYPE)({"transforms": [{
        "header": _header(state.stamp_ns, WORLD_FRAME), "child_frame_id": child_frame,
        "transform": {"translation": {"x": x0, "y": x1, "z": 0.0},
                      "rotation": _yaw_rotation(th)},
    }]})


def tf_message(state: PlatformState, child_frame: str = BODY_FRAME) -> bytes:
    """``tf2_msgs/TFMessage`` with the transform ``world`` → ``child_frame`` of a state (the
    hand-written encoder of :mod:`flatfloor.messages.cdr_fast`)."""
    return cdr_fast.tf_message(state, child_frame)


def path_message(traj: PlannedTrajectory, max_poses: int = 2000) -> bytes:
    """``nav_msgs/Path`` of a planned trajectory's knots (every k-th beyond ``max_poses``)."""
    t = np.asarray(traj.t, dtype=float)
    x = np.asarray(traj.x, dtype=float)
    step = max(1, math.ceil(len(t) / max_poses))
    poses = [
        {"header": _header(traj.stamp_ns + int(round(t[k] * 1e9)), WORLD_FRAME),
         "pose": {"position": {"x": float(x[k, 0]), "y": float(x[k, 1]), "z": 0.0},
                  "orientation": _yaw_rotation(float(x[k, 2]))}}
        for k in range(0, len(t), step)
    ]
    return _serializer(PATH_TYPE)({"header": _header(traj.stamp_ns, WORLD_FRAME),
                                   "poses": poses})


def encode_fields(type_name: str, fields: Mapping[str, Any]) -> bytes:
    """Any ROS 2 type this module knows the definition of (``pkg/Type``), from the nested
    dict of its fields, as CDR bytes (e.g. ``rosgraph_msgs/Clock``, a service's
    ``..._Request``)."""
    return _serializer(normalise_type(type_name))(fields)


def decode_fields(type_name: str, data: bytes | memoryview) -> Any:
    """The fields of a CDR message of any ROS 2 type this module knows (nested objects, as
    mcap_ros2 decodes them); :class:`RosDecodeError` for bytes that are not one."""
    name = normalise_type(type_name)
    raw = bytes(data)
    if len(raw) < 4 or raw[:2] not in _ENCAPSULATIONS:
        raise RosDecodeError(f"{name}: not a CDR message (bad encapsulation header)")
    try:
        return _deserializer(name)(raw)
    except Exception as e:  # the decoder raises struct, index, value or Unicode errors
        raise RosDecodeError(f"{name}: cannot decode the message ({e})") from None


def mocap_parts(m: MocapPose) -> tuple[bytes, bytes]:
    """A motion-capture sample as the two standard messages a ROS 2 motion capture
    publishes: (``geometry_msgs/PoseStamped``, ``geometry_msgs/TwistStamped``) CDR bytes."""
    f = _mocap_fields(m)
    return (_serializer("geometry_msgs/PoseStamped")(f["pose"]),
            _serializer("geometry_msgs/TwistStamped")(f["twist"]))


def twist_of(data: bytes | memoryview) -> tuple[int, NDArray[np.float64], float]:
    """(stamp [ns], world-frame velocity (2,) [m/s], yaw rate [rad/s]) of a
    ``geometry_msgs/TwistStamped``; :class:`RosDecodeError` for bytes that are not one."""
    r = decode_fields("geometry_msgs/TwistStamped", data)
    tw = r.twist
    return _stamp(r.header), np.array([tw.linear.x, tw.linear.y]), float(tw.angular.z)


def odometry_message(m: StateEstimate | PlatformState) -> bytes:
    """``nav_msgs/Odometry`` of an estimate (with its covariances) or of the truth: the
    standard view of the state (``world`` → ``base_link``, twist in the body frame)."""
    fields = (_state_estimate_fields(m) if isinstance(m, StateEstimate)
              else _platform_state_fields(m))
    return _serializer("nav_msgs/Odometry")(fields["odometry"])


# ----------------------------------------------------------------------------- from ROS 2


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * _NS + int(header.stamp.nanosec)


def _pose7(pose: Any) -> tuple[float, ...]:
    """``geometry_msgs/Pose`` as (x, y, z, qx, qy, qz, qw)."""
    p, q = pose.position, pose.orientation
    return p.x, p.y, p.z, q.x, q.y, q.z, q.w


def _yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    return quaternion_yaw(np.array([qw, qx, qy, qz]))


def _state(s: Any) -> NDArray[np.float64]:
    """A ``flatfloor_msgs/PlanarState`` as a state, shape (7,)."""
    return np.array([s.x, s.y, s.theta, s.vx, s.vy, s.omega, s.wheel_speed])


def _u(torque: float, forces: Sequence[float]) -> NDArray[np.float64]:
    return np.array([torque, *forces])


def _platform_state_from(r: Any) -> PlatformState:
    return PlatformState(_stamp(r.odometry.header), _state(r.state))


def _odometry_from(r: Any) -> PlatformState:
    pose = _pose7(r.pose.pose)
    lin, ang = r.twist.twist.linear, r.twist.twist.angular
    th = _yaw(*pose[3:7])
    c, s = math.cos(th), math.sin(th)
    x = np.array([pose[0], pose[1], th, c * lin.x - s * lin.y, s * lin.x + c * lin.y, ang.z,
                  np.nan])
    return PlatformState(_stamp(r.header), x)


def _state_estimate_from(r: Any) -> StateEstimate:
    return StateEstimate(_stamp(r.odometry.header), _state(r.state),
                         np.array(r.covariance, dtype=float).reshape(7, 7))


def _mocap(stamp: int, pose: tuple[float, ...], vel: NDArray[np.float64], w: float
           ) -> MocapPose:
    qx, qy, qz, qw = pose[3:7]
    q = np.array([qw, qx, qy, qz])
    return MocapPose(stamp, np.array(pose[0:2]), q, _yaw(qx, qy, qz, qw), vel, w)


def _mocap_from(r: Any) -> MocapPose:
    tw = r.twist.twist
    return _mocap(_stamp(r.pose.header), _pose7(r.pose.pose),
                  np.array([tw.linear.x, tw.linear.y]), tw.angular.z)


def _pose_stamped_from(r: Any) -> MocapPose:
    return _mocap(_stamp(r.header), _pose7(r.pose), np.full(2, np.nan), math.nan)


def _encoder_from(r: Any) -> WheelEncoder:
    k = r.name.index(WHEEL_JOINT) if WHEEL_JOINT in r.name else 0
    return WheelEncoder(_stamp(r.header),
                        float(r.velocity[k]) if k < len(r.velocity) else math.nan)


def _thrusters_from(r: Any) -> ThrusterCommand:
    return ThrusterCommand(_stamp(r.header), np.array(r.on, dtype=bool).reshape(-1))


def _wheel_from(r: Any) -> WheelCommand:
    return WheelCommand(_stamp(r.header), r.torque)


def _request_from(r: Any) -> ControlRequest:
    return ControlRequest(_stamp(r.header), _u(r.torque, r.forces))


def _reference_from(r: Any) -> ReferenceState:
    return ReferenceState(_stamp(r.header), _state(r.state), _u(r.torque, r.forces))


def _trajectory_from(r: Any) -> PlannedTrajectory:
    knots = r.knots
    n = len(knots)
    us = [[k.torque, *k.forces] for k in knots]
    nu = len(us[0]) if us else 1
    return PlannedTrajectory(
        _stamp(r.header), np.array([k.t for k in knots], dtype=float),
        np.array([_state(k.state) for k in knots], dtype=float).reshape(n, 7),
        np.array(us, dtype=float).reshape(n, nu),
        np.array([_state(k.derivative) for k in knots], dtype=float).reshape(n, 7),
    )


def _stats_from(r: Any) -> PlantStats:
    return PlantStats(_stamp(r.header), r.impulse, r.valve_open, r.wheel_saturated,
                      r.gas_used, r.gas_usable)


_FROM_ROS: dict[type[Message], Callable[[Any], Message]] = {
    PlatformState: _platform_state_from,
    MocapPose: _mocap_from,
    WheelEncoder: _encoder_from,
    StateEstimate: _state_estimate_from,
    ReferenceState: _reference_from,
    ControlRequest: _request_from,
    ThrusterCommand: _thrusters_from,
    WheelCommand: _wheel_from,
    PlannedTrajectory: _trajectory_from,
    PlantStats: _stats_from,
}

_FROM_ALTERNATE: dict[str, Callable[[Any], Message]] = {
    "nav_msgs/Odometry": _odometry_from,
    "geometry_msgs/PoseStamped": _pose_stamped_from,
}
"""How the alternates the message classes declare are read."""

_READERS: dict[str, Callable[[Any], Message]] = {
    **{s.ros_type: _FROM_ROS.get(s.cls) or s.cls.from_ros for s in MESSAGES.values()},
    **{alt: _FROM_ALTERNATE[alt] for s in MESSAGES.values() for alt in s.alternates},
}
"""ROS 2 type → its fields (as mcap_ros2 decodes them) → a flatfloor message."""

PLAN_SERVICE_TYPE = "flatfloor_msgs/srv/PlanTrajectory"
"""The planner's ROS 2 service type (``flatfloor/msg/srv/PlanTrajectory.srv``)."""
_PLAN_REQUEST = "flatfloor_msgs/PlanTrajectory_Request"
_PLAN_RESPONSE = "flatfloor_msgs/PlanTrajectory_Response"


def encode_plan_request(scenario: str = "") -> bytes:
    """A ``PlanTrajectory`` request (CDR): "" for the planner's own plan, or a scenario."""
    return encode_fields(_PLAN_REQUEST, {"scenario": scenario})


def decode_plan_request(data: bytes | memoryview) -> str:
    """The scenario a ``PlanTrajectory`` request asks for ("" for the planner's own)."""
    return str(decode_fields(_PLAN_REQUEST, data).scenario)


def encode_plan_response(traj: PlannedTrajectory | None, plan_time_s: float = 0.0,
                         message: str = "") -> bytes:
    """A ``PlanTrajectory`` response (CDR): the plan, or (``traj`` None) why there is none."""
    trajectory = (_trajectory_fields(traj) if traj is not None
                  else {"header": _header(0, WORLD_FRAME), "knots": []})
    return encode_fields(_PLAN_RESPONSE, {
        "success": traj is not None, "message": message, "plan_time_s": float(plan_time_s),
        "trajectory": trajectory})


def decode_plan_response(data: bytes | memoryview
                         ) -> tuple[PlannedTrajectory | None, float, str]:
    """(the plan or None, planning time [s], message) of a ``PlanTrajectory`` response."""
    r = decode_fields(_PLAN_RESPONSE, data)
    traj = _trajectory_from(r.trajectory) if r.success else None
    return traj, float(r.plan_time_s), str(r.message)


_GROWN = {"flatfloor_msgs/PlantStats": 16}
"""Types that gained trailing float64 fields, and their bytes: the older, shorter form (a log
written before) decodes with those fields 0 (PlantStats: ``gas_used``, ``gas_usable``)."""

DECODABLE_TYPES = frozenset(_READERS)
"""ROS 2 types :func:`decode` turns into flatfloor messages."""


def decode(topic_or_type: str | type[Message], data: bytes | memoryview) -> Message:
    """A flatfloor message from CDR bytes.

    Parameters
    ----------
    topic_or_type : a ROS 2 type name (``"nav_msgs/Odometry"``, ``pkg/msg/Type`` too), one of
        our topics (``"/truth/state"``: the type of the message it carries) or a message class
    data : the CDR bytes (with the 4-byte encapsulation header)

    Raises
    ------
    KeyError : a type (or topic) this module does not read
    RosDecodeError : bytes that are not such a message (truncated, wrong type)
    """
    if isinstance(topic_or_type, type):
        name = ros_type(topic_or_type)
    elif topic_or_type.startswith("/"):
        name = by_topic(topic_or_type).ros_type
    else:
        name = normalise_type(topic_or_type)
    try:
        read = _READERS[name]
    except KeyError:
        raise KeyError(f"cannot read ROS 2 type {name!r}") from None
    raw = bytes(data)
    if len(raw) < 4 or raw[:2] not in _ENCAPSULATIONS:
        raise RosDecodeError(f"{name}: not a CDR message (bad encapsulation header)")
    try:
        return read(_deserializer(name)(raw))
    except Exception as e:  # the decoder raises struct, index, value or Unicode errors
        grown = _GROWN.get(name, 0)
        if grown:
            try:
                return read(_deserializer(name)(raw + bytes(grown)))
            except Exception:
                pass
        raise RosDecodeError(f"{name}: cannot decode the message ({e})") from None
