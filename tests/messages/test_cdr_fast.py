"""The hand-written encoders (``flatfloor.messages.cdr_fast``) write exactly the bytes of the
library's serializer built from the ``.msg`` files.

That is how the ``.msg`` files stay the one definition of every layout: the fast path is
checked against the serializer mcap_ros2 generates from them (``ros._serializer(type)`` fed
``ros.to_ros(msg)``), for generated messages of every type it encodes (every float: NaN,
±0, ±∞, subnormals; 0–12 thrusters), for the ``/tf`` view and the block encoder of references.

One allowance: a double that the Odometry part of a state computes as a sum of two NaNs
(a NaN heading, or NaN velocities or covariances) may come out as either NaN: CPython's
specialised float addition and its generic one may add the operands in either order, and
the sign of NaN + NaN is that of one operand. Such a double is NaN in both encodings; every
other byte is equal (and every byte of every other type).
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_registry import HEADING, STAMPS, messages

from flatfloor.messages import cdr_fast, ros
from flatfloor.messages import types as T
from flatfloor.messages.registry import MESSAGES, spec_of

FAST = [spec_of(cls) for cls in cdr_fast.ENCODERS]
COMPUTED_SUMS = {T.PlatformState, T.StateEstimate}
"""Types whose Odometry has sums of fields (the body-frame twist and its covariance)."""


def library(msg: T.Message) -> bytes:
    """The bytes of mcap_ros2's serializer, generated from the ``.msg`` schema."""
    return ros._serializer(ros.ros_type(type(msg)))(ros.to_ros(msg))


def _nan_double(data: bytes, k: int) -> bool:
    return math.isnan(struct.unpack_from("<d", data, 4 + 8 * k)[0])


def assert_same_bytes(fast: bytes, lib: bytes, nan_sums: bool = False) -> None:
    """Equal bytes; with ``nan_sums``, an 8-byte double (aligned after the encapsulation)
    may differ where it is NaN in both."""
    if fast == lib or not nan_sums:
        assert fast == lib
        return
    assert len(fast) == len(lib)
    for i in range(4, len(fast)):
        if fast[i] != lib[i]:
            k = (i - 4) // 8
            assert _nan_double(fast, k) and _nan_double(lib, k), (i, fast.hex(), lib.hex())


def test_the_fast_path_covers_the_tick_messages_and_only_them():
    """The types the hand-written codec covered; a sensor's own message and the run's
    events stay on the library."""
    assert set(cdr_fast.ENCODERS) == {
        T.PlatformState, T.StateEstimate, T.MocapPose, T.WheelEncoder, T.ThrusterCommand,
        T.WheelCommand, T.ControlRequest, T.ReferenceState, T.PlannedTrajectory,
        T.PlantStats}
    for spec in MESSAGES.values():
        enc = ros.encoder_for(spec.cls)
        assert (enc is cdr_fast.ENCODERS[spec.cls] if spec.cls in cdr_fast.ENCODERS else
                enc is ros._library_encoder_for(spec.cls))
    assert ros.encoder_for(T.ImuSample) is ros._library_encoder_for(T.ImuSample)
    assert ros.encoder_for(T.NodeEvents) is ros._library_encoder_for(T.NodeEvents)
    with pytest.raises(KeyError):
        ros.encoder_for(T.Message)


def test_the_frames_are_those_of_the_mapping():
    assert (cdr_fast.WORLD_FRAME, cdr_fast.BODY_FRAME, cdr_fast.WHEEL_JOINT) == (
        ros.WORLD_FRAME, ros.BODY_FRAME, ros.WHEEL_JOINT)


@pytest.mark.parametrize("spec", FAST, ids=lambda s: s.name)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_the_fast_encoders_write_the_librarys_bytes(spec, data):
    msg = data.draw(messages(spec))
    fast = cdr_fast.ENCODERS[spec.cls](msg)
    assert_same_bytes(fast, library(msg), nan_sums=spec.cls in COMPUTED_SUMS)
    assert ros.encode(msg) == fast


FINITE = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=150, deadline=None)
@given(stamp=STAMPS, x=st.lists(FINITE, min_size=7, max_size=7),
       p=st.lists(FINITE, min_size=49, max_size=49))
def test_finite_states_are_equal_to_the_byte(stamp, x, p):
    """Without NaNs there is no allowance: the Odometry computed is the same to the bit."""
    x = np.array(x)
    for msg in (T.PlatformState(stamp, x), T.StateEstimate(stamp, x, np.array(p).reshape(7, 7))):
        assert cdr_fast.ENCODERS[type(msg)](msg) == library(msg)


@pytest.mark.parametrize("cls", [T.ControlRequest, T.ReferenceState, T.ThrusterCommand,
                                 T.PlannedTrajectory])
def test_a_platform_without_thrusters(cls):
    """Zero thrusters: an empty ``forces`` (or ``on``) sequence. The hand-written codec of
    commit 80e8a07 aligned the absent first element of an empty ``float64[]`` at the end of a
    message to 8 bytes (4 pad bytes more); CDR aligns only the elements written, and so does
    the fast path now: the library's bytes."""
    x = np.linspace(-1.0, 1.0, 7)
    msg = {
        T.ControlRequest: T.ControlRequest(7, np.array([0.25])),
        T.ReferenceState: T.ReferenceState(8, x, np.array([-1.0])),
        T.ThrusterCommand: T.ThrusterCommand(5, np.zeros(0, dtype=bool)),
        T.PlannedTrajectory: T.PlannedTrajectory(
            9, np.arange(3.0), np.tile(x, (3, 1)), np.ones((3, 1)), np.tile(-x, (3, 1))),
    }[cls]
    fast = cdr_fast.ENCODERS[cls](msg)
    assert fast == library(msg)
    if cls in (T.ControlRequest, T.ReferenceState):
        assert fast[-12:] == struct.pack("<dI", msg.u[0], 0)  # the count ends the message


@settings(max_examples=150, deadline=None)
@given(stamp=STAMPS, x=st.lists(st.floats(width=64), min_size=7, max_size=7),
       theta=HEADING, child=st.sampled_from(["base_link", "mocap_body", "", "a"]))
def test_the_tf_view_is_the_librarys(stamp, x, theta, child):
    x[2] = theta
    state = T.PlatformState(stamp, np.array(x))
    assert ros.tf_message(state, child) == ros._library_tf_message(state, child)
    assert ros.tf_message(state) == ros._library_tf_message(state)


@settings(max_examples=100, deadline=None)
@given(data=st.data(), k=st.integers(0, 5), n=st.integers(0, 12))
def test_the_block_of_references_is_the_librarys(data, k, n):
    stamps = data.draw(st.lists(STAMPS, min_size=k, max_size=k))
    x = np.array(data.draw(st.lists(st.floats(width=64), min_size=7 * k, max_size=7 * k)))
    u = np.array(data.draw(st.lists(st.floats(width=64), min_size=n + 1, max_size=n + 1)))
    x = x.reshape(k, 7)
    fast = ros.encode_references(stamps, x, u)
    assert fast == ros._library_encode_references(stamps, x, u)
    assert fast == [library(T.ReferenceState(s, row, u)) for s, row in zip(stamps, x,
                                                                           strict=True)]
