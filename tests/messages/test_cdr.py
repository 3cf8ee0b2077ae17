"""The CDR bytes of every message type are those flatfloor has always written.

``cdr_golden.json`` holds the bytes of fixed messages as the hand-written ``struct`` codec
wrote them (commit 80e8a07, before the codec became mcap_ros2's, built from the ``.msg``
files). Every message type, both standard views and the block encoder of references are
covered, with NaN, ±0, infinities, subnormals, empty sequences and negative stamps. No case
has a NaN heading: the Odometry part of a state is computed from the heading, and the sign
of a sum of two NaNs is not fixed (CPython's specialised float operations and its generic
ones may add them in either order).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flatfloor.messages import ros
from flatfloor.messages import types as T
from flatfloor.model.se2 import quaternion_yaw
from flatfloor.runtime.node import _same

GOLDEN = json.loads((Path(__file__).with_name("cdr_golden.json")).read_text())

PADDED_EMPTY_FORCES = {"ControlRequest_torque_only", "ReferenceState_torque_only"}
"""Cases whose last field is an empty ``float64[] forces`` (a platform without thrusters):
the hand-written codec aligned the empty sequence's (absent) first element to 8 bytes and so
ended the message with 4 pad bytes. CDR aligns only elements that are written (Fast-CDR, the
rmw of ROS 2, and mcap_ros2 alike), so these messages are now 4 bytes shorter; both forms
decode to the same message."""

GROWN = {"PlantStats": 16}
"""Cases whose message gained trailing float64 fields since (PlantStats: ``gas_used`` and
``gas_usable``, 0 in the golden case): today's bytes are the golden ones followed by that many
zero bytes, and the golden (older, shorter) bytes still decode, with those fields 0."""


def _vals(k: int, seed: int) -> np.ndarray:
    """k values that are exact in binary (the same on every machine)."""
    return np.array([((i * 37 + seed * 11) % 101 - 50) / 7.0 for i in range(k)])


def golden_messages() -> dict[str, T.Message]:
    nan, inf = float("nan"), float("inf")
    q = np.array([0.5, -0.25, 0.125, 0.8])
    return {
        "PlatformState": T.PlatformState(
            1_500_000_001, np.array([0.3, -1.2, 7.9, 0.01, -0.02, 0.031, 55.0])),
        "PlatformState_nan_negzero": T.PlatformState(
            2, np.array([nan, -0.0, 0.0, inf, -inf, 1e-310, nan])),
        "PlatformState_negative_stamp": T.PlatformState(-1_500_000_000, _vals(7, 5)),
        "StateEstimate": T.StateEstimate(2_000_000_000, _vals(7, 6), _vals(49, 3).reshape(7, 7)),
        "StateEstimate_nan": T.StateEstimate(3, np.array([nan, nan, 0.5, nan, 1.0, nan, nan]),
                                             np.eye(7)),
        "MocapPose": T.MocapPose(3, np.array([1.5, -0.5]), q, quaternion_yaw(q),
                                 np.array([0.1, -0.2]), -0.2),
        "WheelEncoder": T.WheelEncoder(4, -12.5),
        "ThrusterCommand": T.ThrusterCommand(5, np.array([1, 0, 0, 1, 0, 0, 0, 1], dtype=bool)),
        "ThrusterCommand_3": T.ThrusterCommand(5, np.zeros(3, dtype=bool)),
        "ThrusterCommand_empty": T.ThrusterCommand(5, np.zeros(0, dtype=bool)),
        "WheelCommand": T.WheelCommand(6, -0.7),
        "ControlRequest": T.ControlRequest(7, _vals(9, 7)),
        "ControlRequest_torque_only": T.ControlRequest(7, np.array([0.25])),
        "ReferenceState": T.ReferenceState(8, _vals(7, 8), _vals(9, 9)),
        "ReferenceState_torque_only": T.ReferenceState(8, _vals(7, 8), np.array([-1.0])),
        "PlannedTrajectory": _trajectory(),
        "PlannedTrajectory_torque_only": T.PlannedTrajectory(
            9, np.arange(3.0), _vals(21, 10).reshape(3, 7), _vals(3, 11).reshape(3, 1),
            _vals(21, 12).reshape(3, 7)),
        "PlannedTrajectory_empty": T.PlannedTrajectory(
            9, np.zeros(0), np.zeros((0, 7)), np.zeros((0, 1)), np.zeros((0, 7))),
        "PlantStats": T.PlantStats(10, 1.5, 2.25, 0.125),
    }


def _trajectory() -> T.PlannedTrajectory:
    return T.PlannedTrajectory(9_000_000_123, np.arange(4.0) * 0.25, _vals(28, 1).reshape(4, 7),
                               _vals(36, 2).reshape(4, 9), _vals(28, 4).reshape(4, 7))


def golden_bytes() -> dict[str, bytes]:
    """What the codec writes for every golden case."""
    msgs = golden_messages()
    out = {name: ros.encode(m) for name, m in msgs.items()}
    truth = msgs["PlatformState"]
    assert isinstance(truth, T.PlatformState)
    out["tf"] = ros.tf_message(truth)
    out["tf_child"] = ros.tf_message(truth, "mocap_body")
    out["path"] = ros.path_message(_trajectory())
    out["path_thinned"] = ros.path_message(_trajectory(), max_poses=3)
    refs = ros.encode_references([0, 100_000_000, 5_000_000_000], _vals(21, 13).reshape(3, 7),
                                 _vals(9, 14))
    out.update({f"references_{k}": data for k, data in enumerate(refs)})
    return out


def test_the_golden_cases_cover_every_message_type():
    covered = {type(m) for m in golden_messages().values()}
    # a class that carries its own ROS 2 mapping (to_ros/from_ros: a sensor's message, added
    # after the hand-written codec) is checked by its own round trip instead
    own = {c for c in ros.ROS_TYPES if hasattr(c, "to_ros")}
    assert covered == set(ros.ROS_TYPES) - own
    assert set(golden_bytes()) == set(GOLDEN)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_the_bytes_are_todays(name):
    got = golden_bytes()[name]
    want = bytes.fromhex(GOLDEN[name])
    if name in PADDED_EMPTY_FORCES:
        assert want[-4:] == bytes(4) and got == want[:-4]
    elif name in GROWN:
        assert got == want + bytes(GROWN[name])
    else:
        assert got == want


@pytest.mark.parametrize("name", sorted(golden_messages()))
def test_todays_bytes_decode_to_the_message(name):
    """The bytes of the golden file (the padded ones too) decode to the message that made
    them, and encoding that gives the codec's bytes back."""
    msg = golden_messages()[name]
    back = ros.decode(type(msg), bytes.fromhex(GOLDEN[name]))
    assert _same(msg, back)
    assert ros.encode(back) == ros.encode(msg)
