"""One definition per message: the registry, what is derived from it, and the codec built
from the ``.msg`` schemas (lossless for every type, bit for bit)."""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
import struct
import typing
from importlib import resources
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import flatfloor.messages as messages_pkg
from flatfloor.messages import registry, ros, topics
from flatfloor.messages import types as T
from flatfloor.messages.registry import MESSAGES, MessageSpec, spec_of
from flatfloor.model.se2 import quaternion_yaw

THRUSTERS = 8


def _message_classes() -> list[type]:
    return [c for _, c in inspect.getmembers(T, inspect.isclass)
            if issubclass(c, T.Message) and c is not T.Message and c.__module__ == T.__name__]


# ----------------------------------------------------------------------------- registry


def test_every_message_class_has_exactly_one_spec():
    classes = _message_classes()
    assert set(MESSAGES) == set(classes) and len(MESSAGES) == len(classes) >= 10
    for cls in classes:
        spec = spec_of(cls)
        assert isinstance(spec, MessageSpec) and spec.cls is cls
        assert registry.by_name(cls.__name__) is spec
        assert registry.by_type_name(spec.ros_type) is spec
        assert registry.read_as(spec.ros_type) is spec
        assert registry.by_topic(spec.topic) is spec
        for alt in spec.alternates:
            assert registry.read_as(alt) is spec
        assert spec.fields == tuple(f.name for f in dataclasses.fields(cls))
        assert set(spec.shapes) == set(spec.fields) - {"stamp_ns"}
    for key in ("ros_type", "topic", "name"):
        values = [getattr(s, key) for s in MESSAGES.values()]
        assert len(set(values)) == len(values), key
    alternates = [a for s in MESSAGES.values() for a in s.alternates]
    assert len(set(alternates)) == len(alternates)
    assert not set(alternates) & {s.ros_type for s in MESSAGES.values()}


def test_lookups_refuse_what_is_not_registered():
    with pytest.raises(KeyError):
        spec_of(T.Message)
    with pytest.raises(KeyError):
        registry.by_type_name("nav_msgs/Odometry")  # an alternate, not a type of ours
    with pytest.raises(KeyError):
        registry.by_topic(topics.TF)
    with pytest.raises(KeyError):
        registry.by_name("Nothing")
    assert registry.by_type_name("flatfloor_msgs/msg/WheelCommand").cls is T.WheelCommand


def test_the_decorator_refuses_a_second_definition():
    before = dict(MESSAGES)

    @dataclasses.dataclass(frozen=True)
    class Twice(T.Message):
        torque: float

    cases = [
        ("flatfloor_msgs/WheelCommand", "/elsewhere", {"torque": ()}, "ROS 2 type"),
        ("pkg/Twice", topics.CMD_WHEEL, {"torque": ()}, "topic"),
        ("pkg/Twice", "/elsewhere", {}, "shapes must name every field"),
        ("pkg/Twice", "/elsewhere", {"torque": ("m",)}, "is not a tuple of lengths"),
        ("pkg/Twice", "/elsewhere", {"torque": (), "speed": ()}, "not fields"),
    ]
    for ros_type, topic, shapes, why in cases:
        with pytest.raises(ValueError, match=why):
            registry.message(ros_type, topic, shapes)(Twice)
    with pytest.raises(ValueError, match="ROS 2 type 'nav_msgs/Odometry'"):
        registry.message("pkg/Twice", "/elsewhere", {"torque": ()},
                         alternates=("nav_msgs/Odometry",))(Twice)
    with pytest.raises(ValueError, match="dataclass"):
        registry.message("pkg/Twice", "/elsewhere", {})(type("Plain", (), {}))
    assert dict(MESSAGES) == before


def test_every_ros_type_has_its_schema():
    cmake = resources.files("flatfloor").joinpath("msg", "CMakeLists.txt").read_text("utf-8")
    for spec in MESSAGES.values():
        pkg, _, name = spec.ros_type.partition("/")
        if pkg == "flatfloor_msgs":
            msg = resources.files("flatfloor").joinpath("msg", f"{name}.msg")
            assert msg.is_file(), spec.ros_type
            assert f'"{name}.msg"' in cmake, name
            assert spec.schema.startswith(msg.read_text("utf-8").rstrip("\n"))
        deps = [line[5:] for line in spec.schema.splitlines() if line.startswith("MSG: ")]
        assert len(deps) == len(set(deps))
        for alt in spec.alternates:
            assert ros.schema_text(alt)


def test_topic_constants_are_unique_and_name_every_default_topic():
    names = [n for n in dir(topics) if n.isupper()]
    values = [getattr(topics, n) for n in names]
    assert len(values) == len(set(values)) >= 12
    assert all(isinstance(v, str) and re.fullmatch(r"(/[a-z_]+)+", v) for v in values)
    assert {s.topic for s in MESSAGES.values()} | set(ros.VIEWS) == set(values)


def test_the_package_table_is_the_registry():
    rows = re.findall(r"^:class:`(\w+)`\s+(\S+)\s+``(\S+)``\s*$", messages_pkg.__doc__ or "",
                      re.MULTILINE)
    assert {name: (ros_type, topic) for name, ros_type, topic in rows} == {
        s.name: (s.ros_type, s.topic) for s in MESSAGES.values()}


def test_what_others_use_is_derived_from_the_registry():
    from flatfloor.analysis.recorder import ALL_PORTS
    from flatfloor.runtime.zenoh_transport import ALTERNATE_TYPES, MESSAGE_TYPES

    assert MESSAGE_TYPES == {s.name: s.cls for s in MESSAGES.values()}
    assert ALTERNATE_TYPES == {s.cls: s.alternates for s in MESSAGES.values() if s.alternates}
    assert all(p.topic == spec_of(p.type).topic for p in ALL_PORTS.values())
    assert ros.TOPICS == {s.topic: s.cls for s in MESSAGES.values()}
    assert ros.ROS_TYPES == {s.cls: s.ros_type for s in MESSAGES.values()}
    assert ros.DECODABLE_TYPES == {t for s in MESSAGES.values()
                                   for t in (s.ros_type, *s.alternates)}


def test_the_plant_statistics_are_the_one_message():
    from flatfloor.sim.plant import ActuatorTotals

    totals = ActuatorTotals(impulse_Ns=1.5, valve_open_s=0.25, gas_usable_kg=4.0)
    totals.wheel_saturated_s += 2.0
    totals.gas_used_kg += 0.5
    assert vars(totals) == {"impulse_Ns": 1.5, "valve_open_s": 0.25, "wheel_saturated_s": 2.0,
                            "gas_used_kg": 0.5, "gas_usable_kg": 4.0}
    msg = totals.message(7)
    assert type(msg) is T.PlantStats and ros.PlantStats is T.PlantStats
    assert (msg.stamp_ns, msg.impulse_Ns, msg.valve_open_s, msg.wheel_saturated_s,
            msg.gas_used_kg, msg.gas_usable_kg) == (7, 1.5, 0.25, 2.0, 0.5, 4.0)
    assert spec_of(T.PlantStats).ros_type == "flatfloor_msgs/PlantStats"


# ----------------------------------------------------------------------------- shapes


def _dtype(cls: type, name: str) -> type:
    hint = typing.get_type_hints(cls)[name]
    if typing.get_origin(hint) is np.ndarray:
        return typing.get_args(typing.get_args(hint)[-1])[0]
    return float


def _dims(shape: tuple, n: int, rows: int) -> tuple[int, ...]:
    size = {"n": n, "1+n": n + 1, "N": rows}
    return tuple(size[d] if isinstance(d, str) else d for d in shape)


def _valid(spec: MessageSpec, n: int = THRUSTERS, rows: int = 3) -> T.Message:
    """A message of ``spec`` with every field in its declared shape."""
    values: dict[str, Any] = {}
    for name, shape in spec.shapes.items():
        if shape == ():
            values[name] = 0.5
        else:
            values[name] = np.zeros(_dims(shape, n, rows), dtype=_dtype(spec.cls, name))
    return spec.cls(1, **values)


@pytest.mark.parametrize("spec", list(MESSAGES.values()), ids=lambda s: s.name)
def test_every_declared_shape_is_checked(spec):
    from flatfloor.runtime.zenoh_transport import message_problem

    assert message_problem(_valid(spec), THRUSTERS) is None
    assert message_problem(_valid(spec, n=3), None) is None  # thrusters not checked
    for name, shape in spec.shapes.items():
        dims = _dims(shape, THRUSTERS, 3)
        # (a wrong value, whether the problem names this field): one dimension more, a
        # scalar for an array, and each dimension one longer (an N longer than the other
        # fields' N: the first of them that differs is named)
        wrong: list[tuple[Any, bool]] = [(np.zeros((*dims, 2)), True)]
        if shape:
            wrong.append((0.5, True))
            for i, d in enumerate(shape):
                longer = list(dims)
                longer[i] += 1
                wrong.append((np.zeros(longer), d != "N"))
        for value, named in wrong:
            msg = dataclasses.replace(_valid(spec), **{name: value})
            problem = message_problem(msg, THRUSTERS)
            assert problem is not None, (name, np.shape(value))
            assert problem.startswith(name) or not named, problem
        if any(d in ("n", "1+n") for d in shape):
            msg = dataclasses.replace(_valid(spec), **{name: np.zeros(_dims(shape, 3, 3))})
            assert "the platform has 8 thrusters" in (message_problem(msg, THRUSTERS) or "")


# ----------------------------------------------------------------------------- round trips

STAMPS = st.integers(-(2**31) * 10**9, 2**31 * 10**9 - 1)
"""Every stamp a ``builtin_interfaces/Time`` (int32 seconds) holds."""
ANY_FLOAT = st.floats(width=64)
HEADING = st.floats(allow_infinity=False)
"""A heading the encoder takes the sine and cosine of (infinite: no Odometry of it)."""
QUATERNION_PART = st.floats(-2.0, 2.0) | st.just(math.nan)


def _array(shape: tuple[int, ...], dtype: type, elements: st.SearchStrategy) -> Any:
    size = int(np.prod(shape))
    return st.lists(elements, min_size=size, max_size=size).map(
        lambda v: np.array(v, dtype=dtype).reshape(shape))


@st.composite
def messages(draw: st.DrawFn, spec: MessageSpec) -> T.Message:
    """Any message of ``spec``: its fields in their declared shapes (thrusters 0–12,
    trajectory knots 1–4), every float (NaN, ±0, ±∞, subnormals)."""
    n = draw(st.integers(0, 12))
    rows = draw(st.integers(1, 4))
    if spec.cls is T.NodeEvents:  # strings: a source and one line per event
        line = st.text(st.characters(blacklist_categories=("Cs",)), max_size=40)
        return T.NodeEvents(draw(STAMPS), draw(line), tuple(draw(
            st.lists(ANY_FLOAT, min_size=n, max_size=n))), tuple(draw(
            st.lists(line, min_size=n, max_size=n))))
    values: dict[str, Any] = {}
    for name, shape in spec.shapes.items():
        dtype = _dtype(spec.cls, name)
        elements = st.booleans() if dtype is np.bool_ else ANY_FLOAT
        if name == "orientation":
            elements = QUATERNION_PART
        values[name] = draw(elements if shape == () else
                            _array(_dims(shape, n, rows), dtype, elements))
    if "x" in values and spec.shapes["x"] == (7,):
        values["x"][2] = draw(HEADING)
    if spec.cls is T.MocapPose:  # the heading is that of the quaternion, not a field of its own
        values["theta"] = quaternion_yaw(values["orientation"])
    return spec.cls(draw(STAMPS), **values)


def _bits(value: Any) -> Any:
    """A value as its exact bits: arrays by dtype, shape and bytes, floats as doubles."""
    if isinstance(value, T.Message):
        return (type(value), tuple(_bits(getattr(value, f.name))
                                   for f in dataclasses.fields(value)))
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, float | np.floating):
        return struct.pack("<d", float(value))
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    return value


@pytest.mark.parametrize("spec", list(MESSAGES.values()), ids=lambda s: s.name)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_type_round_trips_bit_for_bit(spec, data):
    msg = data.draw(messages(spec))
    encoded = ros.encode(msg)
    assert encoded[:4] == b"\x00\x01\x00\x00"
    assert ros.encoder_for(spec.cls)(msg) == encoded
    for how in (spec.cls, spec.ros_type, spec.topic):
        assert _bits(ros.decode(how, encoded)) == _bits(msg)


def test_an_empty_trajectory_keeps_no_thruster_count():
    """With no knots there is no input to count the thrusters in: ``u`` comes back (0, 1)."""
    empty = T.PlannedTrajectory(5, np.zeros(0), np.zeros((0, 7)), np.zeros((0, 9)),
                                np.zeros((0, 7)))
    back = ros.decode(T.PlannedTrajectory, ros.encode(empty))
    assert isinstance(back, T.PlannedTrajectory)
    assert (back.t.shape, back.x.shape, back.u.shape, back.dx.shape) == ((0,), (0, 7), (0, 1),
                                                                         (0, 7))


@pytest.mark.parametrize("bad", [b"", b"\x00\x01", b"\x00\x03\x00\x00" + bytes(64),
                                 b"\x00\x01\x00\x00garbage", b"\x00\x01\x00\x00" + bytes(3)])
def test_bytes_that_are_not_the_message_are_refused(bad):
    for spec in MESSAGES.values():
        with pytest.raises(ros.RosDecodeError, match=spec.ros_type):
            ros.decode(spec.cls, bad)
