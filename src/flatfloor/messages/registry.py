"""The one definition of each message: its class declares its ROS 2 type, its default topic
and the shape of each field, and everything else is derived from that.

A message class is registered by the :func:`message` decorator, which records a
:class:`MessageSpec`. From the spec come the ROS 2 type name (:attr:`MessageSpec.ros_type`),
the log schema (:attr:`MessageSpec.schema`, from the ``.msg`` files), the CDR codec
(:mod:`flatfloor.messages.ros`, built from that schema), the default topic, and the checks
of a received message's array shapes (``message_problem`` of the Zenoh transport).

Lookups: :data:`MESSAGES` (every class, in definition order), :func:`spec_of` (a class),
:func:`by_type_name` (the ROS 2 type a class is encoded as), :func:`read_as` (that or an
alternate type it is also read from), :func:`by_topic` (a default topic) and :func:`by_name`
(a class name, as a port description on the wire names it). The registry is complete once
:mod:`flatfloor.messages.types` is imported, which importing :mod:`flatfloor.messages`
does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, TypeVar

from flatfloor.messages.schemas import normalise_type, schema_text

Dim = int | str
"""One dimension of a declared shape: a fixed length, or ``"n"`` (the platform's number of
thrusters), ``"1+n"`` (one more: the wheel torque and the thruster forces) or ``"N"`` (any
length, the same for every field of the message that has an ``"N"``)."""

Shape = tuple[Dim, ...]
"""A field's declared shape; ``()`` for a scalar."""

SYMBOLIC_DIMS = ("n", "1+n", "N")
"""The dimensions a shape may have besides fixed lengths."""

STAMP_FIELD = "stamp_ns"
"""The field every message has (when its content is valid [ns]); it has no declared shape."""


@dataclass(frozen=True)
class MessageSpec:
    """What a message class declares about itself.

    Parameters
    ----------
    cls : the message class (a frozen dataclass derived from ``Message``)
    ros_type : its ROS 2 type, ``pkg/Type`` (what it is encoded as, on every wire and log)
    topic : the topic it is published on by default
    shapes : field → declared shape (see :data:`Dim`), one for every field but ``stamp_ns``
    alternates : other ROS 2 types that are also read as this class (the standard types a
        real platform's recording may carry instead, e.g. ``nav_msgs/Odometry``)
    every_sample : a measurement whose every new message is logged (other topics are logged
        at the controller's sampling period)
    """

    cls: type
    ros_type: str
    topic: str
    shapes: Mapping[str, Shape] = field(default_factory=dict)
    alternates: tuple[str, ...] = ()
    every_sample: bool = False

    @property
    def name(self) -> str:
        """The class name (how a port description names the type)."""
        return self.cls.__name__

    @property
    def schema(self) -> str:
        """The ``ros2msg`` schema text of :attr:`ros_type` (its ``.msg`` definition and every
        type it uses)."""
        return schema_text(self.ros_type)

    @property
    def fields(self) -> tuple[str, ...]:
        """The dataclass fields, in order (``stamp_ns`` first)."""
        return tuple(f.name for f in dataclasses.fields(self.cls))


_BY_CLASS: dict[type, MessageSpec] = {}
_BY_TYPE: dict[str, MessageSpec] = {}
_BY_TOPIC: dict[str, MessageSpec] = {}
_BY_NAME: dict[str, MessageSpec] = {}
_BY_ALTERNATE: dict[str, MessageSpec] = {}

MESSAGES: Mapping[type, MessageSpec] = MappingProxyType(_BY_CLASS)
"""Every message class → its spec, in the order the classes are defined (read-only)."""

C = TypeVar("C", bound=type)


def _check_shape(cls: type, name: str, shape: Any) -> Shape:
    if not isinstance(shape, tuple) or not all(
        (isinstance(d, int) and not isinstance(d, bool) and d >= 0) or d in SYMBOLIC_DIMS
        for d in shape
    ):
        raise ValueError(f"{cls.__name__}.{name}: shape {shape!r} is not a tuple of lengths "
                         f"or {', '.join(SYMBOLIC_DIMS)}")
    return shape


def _claim(spec: MessageSpec) -> None:
    """Raise ValueError if another message has the class name, topic or a ROS 2 type of
    ``spec`` (its own or an alternate: each type is read as one class)."""

    def check(key: str, what: str, *tables: dict[str, MessageSpec]) -> None:
        for table in tables:
            if key in table:
                raise ValueError(f"{spec.name}: {what} {key!r} is already {table[key].name}'s")

    check(spec.name, "class name", _BY_NAME)
    check(spec.topic, "topic", _BY_TOPIC)
    types = (spec.ros_type, *spec.alternates)
    if len(set(types)) != len(types):
        raise ValueError(f"{spec.name}: a ROS 2 type is named twice in {types}")
    for t in types:
        check(t, "ROS 2 type", _BY_TYPE, _BY_ALTERNATE)


def message(ros_type: str, topic: str, shapes: Mapping[str, Shape] | None = None, *,
            alternates: tuple[str, ...] = (), every_sample: bool = False
            ) -> Callable[[C], C]:
    """Register a message class (a class decorator, above ``@dataclass``).

    Parameters
    ----------
    ros_type : the ROS 2 type it is encoded as, ``pkg/Type``
    topic : its default topic (a constant of :mod:`flatfloor.messages.topics`)
    shapes : field → shape, for every field but ``stamp_ns`` (``()`` for a scalar)
    alternates : other ROS 2 types read as this class
    every_sample : log every new message (a measurement), not only at the sampling period

    Raises
    ------
    ValueError : not a dataclass, a field without a shape (or a shape for no field), a bad
        shape, or a class name, ROS 2 type or topic that another message already has
    """
    shapes = dict(shapes or {})

    def register(cls: C) -> C:
        if not dataclasses.is_dataclass(cls):
            raise ValueError(f"{cls.__name__}: a message is a dataclass (put @message above "
                             "@dataclass)")
        names = [f.name for f in dataclasses.fields(cls) if f.name != STAMP_FIELD]
        if set(names) != set(shapes):
            missing = sorted(set(names) - set(shapes))
            extra = sorted(set(shapes) - set(names))
            raise ValueError(f"{cls.__name__}: shapes must name every field but stamp_ns "
                             f"(missing {missing}, not fields {extra})")
        spec = MessageSpec(
            cls, ros_type, topic,
            MappingProxyType({n: _check_shape(cls, n, shapes[n]) for n in names}),
            tuple(alternates),
            every_sample,
        )
        _claim(spec)
        _BY_CLASS[cls] = spec
        _BY_NAME[spec.name] = spec
        _BY_TOPIC[topic] = spec
        _BY_TYPE[ros_type] = spec
        for alt in spec.alternates:
            _BY_ALTERNATE[alt] = spec
        return cls

    return register


def spec_of(cls: type) -> MessageSpec:
    """The spec of a message class.

    Raises
    ------
    KeyError : a class that is not a registered message
    """
    try:
        return _BY_CLASS[cls]
    except KeyError:
        raise KeyError(f"{getattr(cls, '__name__', cls)} is not a registered message") from None


def by_type_name(type_name: str) -> MessageSpec:
    """The spec of the message encoded as a ROS 2 type (``pkg/Type`` or ``pkg/msg/Type``).

    Raises
    ------
    KeyError : no message has that type (alternates are not looked up)
    """
    try:
        return _BY_TYPE[normalise_type(type_name)]
    except KeyError:
        raise KeyError(f"no message is encoded as ROS 2 type {type_name!r}") from None


def read_as(type_name: str) -> MessageSpec:
    """The spec of the message a ROS 2 type is read as: the message encoded as that type, or
    the one that declares it among its alternates.

    Raises
    ------
    KeyError : a type no message reads
    """
    name = normalise_type(type_name)
    spec = _BY_TYPE.get(name) or _BY_ALTERNATE.get(name)
    if spec is None:
        raise KeyError(f"no message reads ROS 2 type {type_name!r}")
    return spec


def by_topic(topic: str) -> MessageSpec:
    """The spec of the message whose default topic is ``topic``.

    Raises
    ------
    KeyError : no message has that default topic
    """
    try:
        return _BY_TOPIC[topic]
    except KeyError:
        raise KeyError(f"no message type known for topic {topic}") from None


def by_name(name: str) -> MessageSpec:
    """The spec of the message class named ``name`` (e.g. ``"ThrusterCommand"``).

    Raises
    ------
    KeyError : no message class has that name
    """
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no message class named {name!r}") from None
