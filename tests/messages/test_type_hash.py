"""ROS 2 type hashes (RIHS01) of our message and service types: the hashes ROS 2 documents,
an independent implementation (zenoh-ros2-sdk) on independent definitions (rosbags' ROS 2
Jazzy typestore), and what a hash does and does not depend on."""

from __future__ import annotations

import re
from importlib import resources

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatfloor.messages import ros, schemas
from flatfloor.messages.schemas import STANDARD_DEFINITIONS, msg_definition, schema_text
from flatfloor.messages.type_hash import (
    FIELD_TYPE_IDS,
    dds_type_name,
    hash_type_description,
    service_type_description,
    service_type_hash,
    srv_definition,
    type_description,
    type_hash,
)

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ADD_TWO_INTS = {"example_interfaces/srv/AddTwoInts": "int64 a\nint64 b\n---\nint64 sum\n"}
ADD_TWO_INTS_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
RULE = "=" * 80

OWN_MESSAGES = sorted(
    f"flatfloor_msgs/{p.name.removesuffix('.msg')}"
    for p in resources.files("flatfloor").joinpath("msg").iterdir() if p.name.endswith(".msg"))
OWN_SERVICES = sorted(
    f"flatfloor_msgs/srv/{p.name.removesuffix('.srv')}"
    for p in resources.files("flatfloor").joinpath("msg", "srv").iterdir()
    if p.name.endswith(".srv"))


def _full(name: str) -> str:
    pkg, _, type_ = name.partition("/")
    return f"{pkg}/msg/{type_}"


def _sections(schema: str) -> tuple[str, dict[str, str]]:
    """(the type's own text, ``pkg/msg/Type`` → text of every type it uses) of a ``ros2msg``
    schema (the type's text, then ``RULE`` + ``MSG: pkg/Type`` + text for each dependency)."""
    own, *rest = schema.split(RULE + "\n")
    deps = {}
    for part in rest:
        head, _, text = part.partition("\n")
        assert head.startswith("MSG: "), head
        deps[_full(head[5:])] = text
    return own, deps


# ----------------------------------------------------------------------------- documented


def test_the_hashes_ros_2_documents():
    assert type_hash("std_msgs/String") == STRING_HASH
    assert type_hash("std_msgs/msg/String") == STRING_HASH
    assert service_type_hash("example_interfaces/srv/AddTwoInts", ADD_TWO_INTS) == (
        ADD_TWO_INTS_HASH)
    # the type itself given as the service's pseudo-types gives the service's parts
    add = type_description("example_interfaces/srv/AddTwoInts", ADD_TWO_INTS)
    assert add == service_type_description("example_interfaces/srv/AddTwoInts", ADD_TWO_INTS)
    assert hash_type_description(add) == ADD_TWO_INTS_HASH


def test_dds_type_names():
    assert dds_type_name("std_msgs/String") == "std_msgs::msg::dds_::String_"
    assert dds_type_name("std_msgs/msg/String") == "std_msgs::msg::dds_::String_"
    assert dds_type_name("example_interfaces/srv/AddTwoInts") == (
        "example_interfaces::srv::dds_::AddTwoInts_")
    assert dds_type_name("flatfloor_msgs/srv/PlanTrajectory") == (
        "flatfloor_msgs::srv::dds_::PlanTrajectory_")
    for bad in ("String", "a/b/c/d", "std_msgs/", "std msgs/String"):
        with pytest.raises(ValueError):
            dds_type_name(bad)


def test_the_description_of_a_service():
    d = service_type_description("example_interfaces/srv/AddTwoInts", ADD_TWO_INTS)
    top = d["type_description"]
    assert top["type_name"] == "example_interfaces/srv/AddTwoInts"
    assert [(f["name"], f["type"]["type_id"], f["type"]["nested_type_name"])
            for f in top["fields"]] == [
        ("request_message", 1, "example_interfaces/srv/AddTwoInts_Request"),
        ("response_message", 1, "example_interfaces/srv/AddTwoInts_Response"),
        ("event_message", 1, "example_interfaces/srv/AddTwoInts_Event")]
    refs = {r["type_name"]: r["fields"] for r in d["referenced_type_descriptions"]}
    assert list(refs) == sorted(refs) == [
        "builtin_interfaces/msg/Time", "example_interfaces/srv/AddTwoInts_Event",
        "example_interfaces/srv/AddTwoInts_Request", "example_interfaces/srv/AddTwoInts_Response",
        "service_msgs/msg/ServiceEventInfo"]
    event = {f["name"]: f["type"] for f in refs["example_interfaces/srv/AddTwoInts_Event"]}
    assert event["request"] == {"type_id": 97, "capacity": 1, "string_capacity": 0,
                                "nested_type_name": "example_interfaces/srv/AddTwoInts_Request"}
    info = {f["name"]: f["type"] for f in refs["service_msgs/msg/ServiceEventInfo"]}
    assert list(info) == ["event_type", "stamp", "client_gid", "sequence_number"]  # no constants
    assert info["client_gid"]["type_id"] == 3 + 48 and info["client_gid"]["capacity"] == 16


def test_field_types_of_every_kind():
    text = ("bool a\nbyte b\nchar c\nfloat32 d\nfloat64 e\nint8 f\nuint64 g\nstring h\n"
            "wstring i\nstring<=5 j\nwstring<=6 k\nint32[3] l\nint32[<=4] m\nint32[] n\n"
            "string<=7[2] o\nstring<=7[<=3] p\nstring[] q\nbuiltin_interfaces/Time r\n"
            "builtin_interfaces/Time[2] s\nbuiltin_interfaces/Time[<=2] t\nOther[] u\n"
            "uint8 CONSTANT = 7\nstring NAME=\"x\"\n")
    defs = {"pkg/All": text, "pkg/Other": ""}
    fields = type_description("pkg/All", defs)["type_description"]["fields"]
    got = {f["name"]: tuple(f["type"].values()) for f in fields}
    time, other = "builtin_interfaces/msg/Time", "pkg/msg/Other"
    assert got == {
        "a": (15, 0, 0, ""), "b": (16, 0, 0, ""), "c": (3, 0, 0, ""), "d": (10, 0, 0, ""),
        "e": (11, 0, 0, ""), "f": (2, 0, 0, ""), "g": (9, 0, 0, ""), "h": (17, 0, 0, ""),
        "i": (18, 0, 0, ""), "j": (21, 0, 5, ""), "k": (22, 0, 6, ""), "l": (54, 3, 0, ""),
        "m": (102, 4, 0, ""), "n": (150, 0, 0, ""), "o": (69, 2, 7, ""), "p": (117, 3, 7, ""),
        "q": (161, 0, 0, ""), "r": (1, 0, 0, time), "s": (49, 2, 0, time),
        "t": (97, 2, 0, time), "u": (145, 0, 0, other)}
    refs = type_description("pkg/All", defs)["referenced_type_descriptions"]
    # a type of no fields has rosidl's one placeholder member
    assert [r["type_name"] for r in refs] == [time, other]
    assert [f["name"] for f in refs[1]["fields"]] == ["structure_needs_at_least_one_member"]
    assert FIELD_TYPE_IDS["char"] == FIELD_TYPE_IDS["uint8"]


def test_unknown_types_and_bad_texts_are_refused():
    with pytest.raises(KeyError):
        type_hash("nope_msgs/Nothing")
    with pytest.raises(KeyError, match="nope_msgs/msg/Nothing"):
        type_hash("pkg/T", {"pkg/T": "nope_msgs/Nothing n\n"})
    with pytest.raises(KeyError):
        service_type_hash("flatfloor_msgs/srv/Nothing")
    with pytest.raises(ValueError):
        service_type_hash("flatfloor_msgs/PlanTrajectory")
    for bad in ("float64\n", "int32[<=] a\n", "float64<=3 a\n", "float64 1a\n"):
        with pytest.raises(ValueError):
            type_hash("pkg/T", {"pkg/T": bad})


def test_hashes_are_cached():
    assert type_hash("flatfloor_msgs/Trajectory") is type_hash("flatfloor_msgs/Trajectory")
    srv = OWN_SERVICES[0]
    assert service_type_hash(srv) is service_type_hash(srv)


# ----------------------------------------------------------------------------- our service


def test_our_services_definitions_and_codec():
    assert OWN_SERVICES == ["flatfloor_msgs/srv/PlanTrajectory"]
    request, response = srv_definition("flatfloor_msgs/srv/PlanTrajectory")
    assert msg_definition("flatfloor_msgs/PlanTrajectory_Request") == request
    assert msg_definition("flatfloor_msgs/PlanTrajectory_Response") == response
    assert "string scenario" in request and "---" not in request + response
    assert "flatfloor_msgs/Trajectory trajectory" in response
    assert schemas.has_definition("flatfloor_msgs/PlanTrajectory_Request")
    assert not schemas.has_definition("flatfloor_msgs/PlanTrajectory_Event")
    assert not schemas.has_definition("flatfloor_msgs/Nothing_Request")
    with pytest.raises(KeyError):
        srv_definition("flatfloor_msgs/srv/Nothing")
    with pytest.raises(KeyError):
        srv_definition("std_srvs/srv/Empty")
    assert "MSG: flatfloor_msgs/TrajectoryKnot" in schema_text(
        "flatfloor_msgs/PlanTrajectory_Response")

    # the pseudo-types are the service's parts, and hash as rmw does them
    assert type_hash("flatfloor_msgs/PlanTrajectory_Request") == type_hash(
        "flatfloor_msgs/srv/PlanTrajectory_Request")
    assert type_description("flatfloor_msgs/PlanTrajectory_Response")[
        "type_description"]["type_name"] == "flatfloor_msgs/srv/PlanTrajectory_Response"

    # the CDR codec encodes and decodes requests and replies
    data = ros.encode_fields("flatfloor_msgs/PlanTrajectory_Request", {"scenario": "circle"})
    assert ros.decode_fields("flatfloor_msgs/PlanTrajectory_Request", data).scenario == "circle"
    knot = {"t": 0.5, "state": {"x": 1.0, "theta": 2.0}, "derivative": {"vx": 3.0},
            "torque": 0.25, "forces": [1.0, 0.0, 2.0]}
    reply = {"success": True, "message": "", "plan_time_s": 1.5, "trajectory": {
        "header": {"stamp": {"sec": 3, "nanosec": 4}, "frame_id": "world"}, "knots": [knot]}}
    got = ros.decode_fields("flatfloor_msgs/PlanTrajectory_Response",
                            ros.encode_fields("flatfloor_msgs/PlanTrajectory_Response", reply))
    assert (got.success, got.message, got.plan_time_s) == (True, "", 1.5)
    assert got.trajectory.header.frame_id == "world" and got.trajectory.header.stamp.nanosec == 4
    (k,) = got.trajectory.knots
    assert (k.t, k.state.x, k.state.theta, k.derivative.vx, k.torque, list(k.forces)) == (
        0.5, 1.0, 2.0, 3.0, 0.25, [1.0, 0.0, 2.0])


def test_the_new_standard_types_encode():
    clock = ros.decode_fields("rosgraph_msgs/Clock", ros.encode_fields(
        "rosgraph_msgs/Clock", {"clock": {"sec": 5, "nanosec": 6}}))
    assert (clock.clock.sec, clock.clock.nanosec) == (5, 6)
    info = ros.decode_fields("service_msgs/ServiceEventInfo", ros.encode_fields(
        "service_msgs/ServiceEventInfo", {"event_type": 2, "stamp": {"sec": 1, "nanosec": 2},
                                          "client_gid": list(range(16)), "sequence_number": 9}))
    assert (info.event_type, list(info.client_gid), info.sequence_number) == (
        2, list(range(16)), 9)
    assert ros.decode_fields("std_msgs/String", ros.encode_fields(
        "std_msgs/String", {"data": "hi"})).data == "hi"


# ----------------------------------------------------------------------------- independent


@pytest.fixture(scope="module")
def sdk():
    """zenoh-ros2-sdk's hash functions (its own implementation; given every text, it needs
    no network)."""
    utils = pytest.importorskip("zenoh_ros2_sdk.utils")
    assert utils.compute_type_hash_from_msg("std_msgs/msg/String", "string data\n") == (
        STRING_HASH)
    return utils


@pytest.fixture(scope="module")
def jazzy():
    """rosbags' typestore of ROS 2 Jazzy (definitions independent of ours)."""
    typesys = pytest.importorskip("rosbags.typesys")
    return typesys.get_typestore(typesys.Stores.ROS2_JAZZY)


def _jazzy_definition(store, name: str) -> tuple[str, dict[str, str]]:
    """(the text of ``pkg/Type``, ``pkg/msg/Type`` → text of its dependencies) in rosbags."""
    schema, _ = store.generate_msgdef(_full(name), ros_version=2)
    return _sections(schema)


def _fields(text: str) -> list[tuple[str, str]]:
    """(type, name) of the fields of a ``.msg`` text (comments, constants, defaults out)."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line and not re.match(r"\S+\s+\w+\s*=", line):
            out.append(tuple(line.split()[:2]))
    return out


def _char_as_uint8(text: str) -> str:
    return re.sub(r"^(\s*)char\b", r"\1uint8", text, flags=re.MULTILINE)


def test_char_is_uint8():
    """A .msg char is hashed as uint8: ServiceEventInfo's client_gid as char[16] or
    uint8[16] gives the documented hash."""
    info = STANDARD_DEFINITIONS["service_msgs/ServiceEventInfo"]
    assert "char[16] client_gid" in info
    as_uint8 = {**ADD_TWO_INTS, "service_msgs/ServiceEventInfo": _char_as_uint8(info)}
    assert "uint8[16] client_gid" in _char_as_uint8(info)
    assert service_type_hash("example_interfaces/srv/AddTwoInts", as_uint8) == ADD_TWO_INTS_HASH
    assert type_hash("p/M", {"p/M": "char[3] c\n"}) == type_hash("p/M", {"p/M": "uint8[3] c\n"})


@pytest.mark.parametrize("name", sorted(STANDARD_DEFINITIONS))
def test_standard_types_hash_as_rosbags_jazzy_definitions_do(name, sdk, jazzy):
    text, deps = _jazzy_definition(jazzy, name)
    # the SDK's message hash takes a .msg char for FieldType CHAR (13), rosidl for an IDL
    # uint8 (3, which the documented AddTwoInts hash, of char[16] client_gid, needs): it is
    # given uint8 (only service_msgs/ServiceEventInfo has a char)
    theirs = sdk.compute_type_hash_from_msg(
        _full(name), _char_as_uint8(text), {k: _char_as_uint8(v) for k, v in deps.items()})
    # our reading of their texts agrees with the SDK's reading
    assert type_hash(name, {name: text, **deps}) == theirs
    # and our definitions are theirs: the same fields in the same order, the same hash
    assert _fields(STANDARD_DEFINITIONS[name]) == _fields(text), name
    assert type_hash(name) == theirs, name


@pytest.mark.parametrize("name", OWN_MESSAGES)
def test_our_messages_hash_as_the_sdk_hashes_them(name, sdk):
    text, deps = _sections(schema_text(name))
    assert text.rstrip("\n") == msg_definition(name).rstrip("\n")
    assert type_hash(name) == sdk.compute_type_hash_from_msg(_full(name), text, deps)


@pytest.mark.parametrize("name", OWN_SERVICES)
def test_our_services_hash_as_the_sdk_hashes_them(name, sdk):
    pkg, _, srv = name.split("/")
    request, response = srv_definition(name)
    deps: dict[str, str] = {}
    for part in ("Request", "Response"):
        deps.update(_sections(schema_text(f"{pkg}/{srv}_{part}"))[1])
    deps.update(_sections(schema_text("service_msgs/ServiceEventInfo"))[1])
    deps["service_msgs/msg/ServiceEventInfo"] = STANDARD_DEFINITIONS[
        "service_msgs/ServiceEventInfo"]
    assert service_type_hash(name) == sdk.compute_service_type_hash(name, request, response, deps)
    for part in ("Request", "Response"):
        text, part_deps = _sections(schema_text(f"{pkg}/{srv}_{part}"))
        assert type_hash(f"{pkg}/srv/{srv}_{part}") == sdk.compute_type_hash_from_msg(
            f"{pkg}/srv/{srv}_{part}", text, part_deps)


def test_the_documented_service_hash_as_the_sdk_computes_it(sdk):
    deps = {"service_msgs/msg/ServiceEventInfo": STANDARD_DEFINITIONS[
        "service_msgs/ServiceEventInfo"],
        "builtin_interfaces/msg/Time": STANDARD_DEFINITIONS["builtin_interfaces/Time"]}
    assert sdk.compute_service_type_hash("example_interfaces/srv/AddTwoInts", "int64 a\nint64 b\n",
                                         "int64 sum\n", deps) == ADD_TWO_INTS_HASH
    # a request of no fields (std_srvs/Empty: rosidl's placeholder member; the SDK's service
    # hash refuses an empty part, its message hash does not)
    empty = {"std_srvs/srv/Empty": "---\n"}
    assert type_hash("std_srvs/srv/Empty_Request", empty) == sdk.compute_type_hash_from_msg(
        "std_srvs/srv/Empty_Request", "")


# ----------------------------------------------------------------------------- properties

_SCALARS = ["bool", "byte", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
            "uint32", "int64", "uint64", "string", "wstring", "string<=5", "wstring<=3",
            "builtin_interfaces/Time", "geometry_msgs/Point"]
_TYPES = [*_SCALARS, *(f"{t}{s}" for t in _SCALARS for s in ("[2]", "[3]", "[<=2]", "[]"))]
"""Field types of distinct FieldTypes (``char`` would be ``uint8``)."""
_DEFAULTS = {"bool": "true", "byte": "7", "float32": "1.5", "float64": "-2e3", "int8": "-1",
             "uint8": "255", "int16": "3", "uint16": "4", "int32": "5", "uint32": "6",
             "int64": "-7", "uint64": "8", "string": '"a # b"', "wstring": "'w'",
             "string<=5": '"x"', "wstring<=3": "'y'"}
_names = st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True)
_messages = st.lists(st.tuples(_names, st.sampled_from(_TYPES)), min_size=1, max_size=8,
                     unique_by=lambda f: f[0])


def _text(fields: list[tuple[str, str]]) -> str:
    return "".join(f"{t} {n}\n" for n, t in fields)


def _hash(text: str) -> str:
    return type_hash("test_msgs/Message", {"test_msgs/Message": text})


@settings(max_examples=60, deadline=None)
@given(_messages, st.data())
def test_a_field_of_another_type_or_name_changes_the_hash(fields, data):
    i = data.draw(st.integers(0, len(fields) - 1))
    name, type_ = fields[i]
    other_type = data.draw(st.sampled_from([t for t in _TYPES if t != type_]))
    taken = {n for n, _ in fields}
    other_name = data.draw(_names.filter(lambda n: n not in taken))
    base = _hash(_text(fields))
    assert _hash(_text([*fields[:i], (name, other_type), *fields[i + 1:]])) != base
    assert _hash(_text([*fields[:i], (other_name, type_), *fields[i + 1:]])) != base
    if len(fields) > 1:  # the order of the fields matters too
        assert _hash(_text([*fields[1:], fields[0]])) != base


@settings(max_examples=60, deadline=None)
@given(_messages, st.data())
def test_comments_blank_lines_defaults_and_constants_do_not_change_the_hash(fields, data):
    lines = []
    for name, type_ in fields:
        if data.draw(st.booleans()):
            lines.append(data.draw(st.sampled_from(["", "   ", "# a comment", "#", "  # x = 1"])))
        line = f"{type_} {name}"
        if type_ in _DEFAULTS and data.draw(st.booleans()):
            line += f" {_DEFAULTS[type_]}"
        if data.draw(st.booleans()):
            line += data.draw(st.sampled_from(["  # comment", "\t# [m] = 1", "#"]))
        lines.append(line)
    if data.draw(st.booleans()):
        lines.insert(data.draw(st.integers(0, len(lines))), "int32 SOME_CONSTANT = 3")
    assert _hash("\n".join(lines) + "\n") == _hash(_text(fields))


_SDK_TYPES = [t for t in _TYPES
              if ("[<=" not in t or "<=" in t.split("[", 1)[0])
              and not ("/" in t and "[" in t and not t.endswith("[]"))]
"""The types the SDK's parser reads: of the bounded sequences only those of bounded strings
(``string<=5[<=2]``), of the
nested types only single values and unbounded sequences (it takes ``Time[2]`` for a type
``Time[2]``). Our types use no other (the _Event's ``[<=1]`` the SDK makes itself)."""


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(_names, st.sampled_from(_SDK_TYPES)), min_size=1, max_size=8,
                unique_by=lambda f: f[0]))
def test_generated_types_hash_as_the_sdk_hashes_them(sdk, fields):
    text = _text(fields)
    deps = {_full(t): STANDARD_DEFINITIONS[t] for t in (
        "builtin_interfaces/Time", "geometry_msgs/Point")}
    assert _hash(text) == sdk.compute_type_hash_from_msg("test_msgs/msg/Message", text, deps)
