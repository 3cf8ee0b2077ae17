"""Hand-written CDR encoders of the messages a run logs at every tick: the fast path of
:mod:`flatfloor.messages.ros`.

:mod:`flatfloor.messages.ros` encodes every message with mcap_ros2's dynamic serializer,
built from the ``.msg`` definitions, fed the fields of :func:`flatfloor.messages.ros.to_ros`.
That is 8–67× slower per message than a ``struct`` format laid out once per type, and a long
run logs hundreds of thousands of messages (the 2 h coast: 3.5× slower end to end; figures in
``benchmarks/RESULTS.md``, "CDR codec: a fast path for encoding"). So for the types here
:func:`flatfloor.messages.ros.encoder_for` takes the encoder of :data:`ENCODERS`, and
:func:`tf_message` and :func:`encode_references` are these; every other type (a sensor's
message with its own ``to_ros``, the run's events) and all decoding stay on the library.

The ``.msg`` files stay the one definition of every layout: ``tests/messages/
test_cdr_fast.py`` checks, for generated messages of every type here, that these encoders
write exactly the bytes of the library's serializer built from them. The layouts are those
of the hand-written codec flatfloor had before (commit 80e8a07), except that an empty
``float64[]`` at the end of a message (``forces`` of a platform without thrusters) is not
padded: CDR aligns only the elements written (Fast-CDR, mcap_ros2), so neither does this.

Encoding: CDR, little endian (the encapsulation header ``00 01 00 00``); alignment counted
from after the header. The frame and joint names are those of
:mod:`flatfloor.messages.ros` (``WORLD_FRAME``, ``BODY_FRAME``, ``WHEEL_JOINT``; the test
checks they agree).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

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

__all__ = ["BODY_FRAME", "ENCODERS", "WHEEL_JOINT", "WORLD_FRAME", "encode_references",
           "tf_message"]

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
WHEEL_JOINT = "reaction_wheel"

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
_NS = 1_000_000_000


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
        """``count`` primitives (none: nothing, not even the alignment of the first)."""
        if count == 0:
            return self
        size = struct.calcsize("<" + code)
        self._align(size)
        self.parts.append(f"{count}{code}")
        self.offset += size * count
        return self

    def zeros(self, code: str, count: int) -> _Layout:
        """``count`` primitives that are all zero, as pad bytes (no values to pass)."""
        size = struct.calcsize("<" + code)
        self._align(size)
        self.parts.append(f"{size * count}x")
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
_J = WHEEL_JOINT.encode()
_NW = len(_W) + 1
_NB = len(_B) + 1
_NJ = len(_J) + 1

# flatfloor_msgs/PlatformState and StateEstimate: nav_msgs/Odometry (header, child frame,
# pose 7, pose covariance 36, twist 6, twist covariance 36), then the PlanarState (7) and, for
# the estimate, the covariance (49)
_STATE_ESTIMATE = (_Layout().header(_W).string(_B).prim("d", 7 + 36 + 6 + 36 + 7 + 49)
                   .build())
_PLATFORM_STATE = (_Layout().header(_W).string(_B).prim("d", 7).zeros("d", 36).prim("d", 6)
                   .zeros("d", 36).prim("d", 7).build())
"""The truth's covariances are zero: pad bytes of its struct."""
_MOCAP = _Layout().header(_W).prim("d", 7).header(_W).prim("d", 6).build()
_WHEEL_COMMAND = _Layout().header(_B).prim("d").build()
_PLANT_STATS = _Layout().header(b"").prim("d", 5).build()
_JOINT_STATE = (  # name [reaction_wheel], position [], velocity [speed], effort []
    _Layout().header(_B).prim("I").string(_J).prim("I").prim("I").prim("d").prim("I").build()
)


@cache
def _tf_layout(child: bytes) -> struct.Struct:
    """``tf2_msgs/TFMessage`` of one transform: count, header, child frame, 7 doubles."""
    return _Layout().prim("I").header(_W).string(child).prim("d", 7).build()


@cache
def _thruster_layout(n: int) -> struct.Struct:
    return _Layout().header(_B).prim("I").prim("?", n).build()


@cache
def _request_layout(n: int) -> struct.Struct:
    return _Layout().header(_B).prim("d").prim("I").prim("d", n).build()


@cache
def _reference_layout(n: int) -> struct.Struct:
    return _Layout().header(_W).prim("d", 8).prim("I").prim("d", n).build()


@cache
def _knot_layout(n: int) -> struct.Struct:
    """A ``flatfloor_msgs/TrajectoryKnot`` at an 8-byte boundary: 16 doubles, the forces'
    count, (4 pad bytes and) the n forces."""
    return struct.Struct(f"<16dI4x{n}d" if n else "<16dI")


_POSE_SLOTS = tuple(6 * i + j for i in (0, 1, 5) for j in (0, 1, 5))
"""Odometry's covariance entries of (x, y, yaw) in (x, y, z, roll, pitch, yaw); the same
places hold (vx, vy, wz) in the twist's (vx, vy, vz, wx, wy, wz)."""


def estimate_covariances(theta: float, p: list[float]) -> tuple[list[float], list[float]]:
    """Odometry's 6 × 6 pose and twist covariances from the 7 × 7 state covariance (row-major
    list): the (x, y, θ) block, and the (ẋ, ẏ, θ̇) block rotated into the body frame,
    R P Rᵀ with R = [[c, s, 0], [−s, c, 0], [0, 0, 1]] (written out: this runs every tick).
    Both encoders of ``StateEstimate`` (this module's and the library path of
    :mod:`flatfloor.messages.ros`) use it."""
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


def _floats(a: Any) -> list[float]:
    """The values of a small array (or sequence) as Python floats."""
    return a.tolist() if isinstance(a, np.ndarray) else [float(v) for v in a]


# ----------------------------------------------------------------------------- encoders


def _enc_platform_state(m: PlatformState) -> bytes:
    # the truth's covariances are zero: pad bytes of the struct (this runs every tick)
    px, py, th, vx, vy, om, ww = np.asarray(m.x, dtype=float).tolist()
    c, s = math.cos(th), math.sin(th)
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _PLATFORM_STATE.pack(_ENCAPSULATION, sec, nsec, _NW, _W, _NB, _B,
                                px, py, 0.0, 0.0, 0.0, math.sin(0.5 * th), math.cos(0.5 * th),
                                c * vx + s * vy, -s * vx + c * vy, 0.0, 0.0, 0.0, om,
                                px, py, th, vx, vy, om, ww)


def _enc_state_estimate(m: StateEstimate) -> bytes:
    x = np.asarray(m.x, dtype=float).tolist()
    p = np.asarray(m.covariance, dtype=float).ravel().tolist()
    px, py, th, vx, vy, om = x[:6]
    c, s = math.cos(th), math.sin(th)
    pose_cov, twist_cov = estimate_covariances(th, p)
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _STATE_ESTIMATE.pack(
        _ENCAPSULATION, sec, nsec, _NW, _W, _NB, _B,
        px, py, 0.0, 0.0, 0.0, math.sin(0.5 * th), math.cos(0.5 * th), *pose_cov,
        c * vx + s * vy, -s * vx + c * vy, 0.0, 0.0, 0.0, om, *twist_cov, *x, *p,
    )


def _enc_mocap(m: MocapPose) -> bytes:
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    w, qx, qy, qz = _floats(m.orientation)
    px, py = _floats(m.position)
    vx, vy = _floats(m.velocity)
    return _MOCAP.pack(
        _ENCAPSULATION, sec, nsec, _NW, _W, px, py, 0.0, qx, qy, qz, w, sec, nsec, _NW, _W,
        vx, vy, 0.0, 0.0, 0.0, float(m.angular_velocity),
    )


def _enc_encoder(m: WheelEncoder) -> bytes:
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _JOINT_STATE.pack(_ENCAPSULATION, sec, nsec, _NB, _B, 1, _NJ, _J, 0, 1,
                             float(m.speed), 0)


def _enc_thrusters(m: ThrusterCommand) -> bytes:
    on = np.asarray(m.on, dtype=bool).tolist()
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _thruster_layout(len(on)).pack(_ENCAPSULATION, sec, nsec, _NB, _B, len(on), *on)


def _enc_wheel(m: WheelCommand) -> bytes:
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _WHEEL_COMMAND.pack(_ENCAPSULATION, sec, nsec, _NB, _B, float(m.torque))


def _enc_request(m: ControlRequest) -> bytes:
    u = np.asarray(m.u, dtype=float).tolist()
    n = len(u) - 1
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _request_layout(n).pack(_ENCAPSULATION, sec, nsec, _NB, _B, u[0], n, *u[1:])


def _enc_reference(m: ReferenceState) -> bytes:
    u = np.asarray(m.u, dtype=float).tolist()
    n = len(u) - 1
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _reference_layout(n).pack(
        _ENCAPSULATION, sec, nsec, _NW, _W, *np.asarray(m.x, dtype=float).tolist(), u[0], n,
        *u[1:],
    )


def _enc_stats(m: PlantStats) -> bytes:
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    return _PLANT_STATS.pack(_ENCAPSULATION, sec, nsec, 1, b"", float(m.impulse_Ns),
                             float(m.valve_open_s), float(m.wheel_saturated_s),
                             float(m.gas_used_kg), float(m.gas_usable_kg))


_TRAJECTORY_HEAD = _Layout().header(_W).prim("I").build()


def _enc_trajectory(m: PlannedTrajectory) -> bytes:
    t = np.asarray(m.t, dtype=float).tolist()
    x = np.asarray(m.x, dtype=float).tolist()
    u = np.asarray(m.u, dtype=float).tolist()
    dx = np.asarray(m.dx, dtype=float).tolist()
    sec, nsec = divmod(int(m.stamp_ns), _NS)
    buf = bytearray(_TRAJECTORY_HEAD.pack(_ENCAPSULATION, sec, nsec, _NW, _W, len(t)))
    n = len(u[0]) - 1 if u else 0
    knot = _knot_layout(n)
    # a knot starts with a double: at an 8-byte boundary; with forces, one ends on one too
    pad = b"\x00" * 4
    for k in range(len(t)):
        if (len(buf) - 4) % 8:
            buf += pad
        buf += knot.pack(t[k], *x[k], *dx[k], u[k][0], n, *u[k][1:])
    return bytes(buf)


ENCODERS: dict[type[Message], Callable[[Any], bytes]] = {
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
"""Message class → its hand-written encoder (bytes of its ROS 2 type, as the library's)."""


# ----------------------------------------------------------------------------- others


def tf_message(state: PlatformState, child_frame: str = BODY_FRAME) -> bytes:
    """``tf2_msgs/TFMessage`` with the transform ``world`` → ``child_frame`` of a state."""
    x0, x1, th = _floats(state.x)[:3]
    child = _B if child_frame == BODY_FRAME else child_frame.encode()
    sec, nsec = divmod(int(state.stamp_ns), _NS)
    return _tf_layout(child).pack(_ENCAPSULATION, 1, sec, nsec, _NW, _W, len(child) + 1,
                                  child, x0, x1, 0.0, 0.0, 0.0, math.sin(0.5 * th),
                                  math.cos(0.5 * th))


def encode_references(stamps: Sequence[int], x: NDArray[np.float64], u: NDArray[np.float64]
                      ) -> list[bytes]:
    """The CDR bytes of ``ReferenceState(stamps[k], x[k], u)`` for every k (the layout laid
    out once for the block)."""
    uu = np.asarray(u, dtype=float).tolist()
    n = len(uu) - 1
    pack = _reference_layout(n).pack
    tail = (uu[0], n, *uu[1:])
    rows = np.asarray(x, dtype=float).tolist()
    out = []
    for stamp, row in zip(stamps, rows, strict=True):
        sec, nsec = divmod(int(stamp), _NS)
        out.append(pack(_ENCAPSULATION, sec, nsec, _NW, _W, *row, *tail))
    return out
