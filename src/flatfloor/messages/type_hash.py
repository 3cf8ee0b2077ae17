"""ROS 2 type descriptions and type hashes (RIHS01) of our message and service types.

A ROS 2 node announces with each topic and service the hash of its type, so that nodes
whose definitions differ do not talk to each other. The hash is defined by REP-2011
("Evolving Message Types", https://ros.org/reps/rep-2011.html) and REP-2016 ("ROS 2 Interface
Type Descriptions", https://ros.org/reps/rep-2016.html):

* the *type description* of a type is the message ``type_description_interfaces/
  TypeDescription`` — the type's name (``pkg/msg/Type``) and fields, each field with its
  name and its type (a ``FieldType`` id, the array or sequence capacity, the string bound
  and the name of a nested type) — and the descriptions of every type it refers to,
  directly or not, sorted by name (:func:`type_description`). Comments and constants are
  not part of it; default values are, but not of the hash;
* the hash (RIHS01, ROS Interface Hashing Standard version 1) is the SHA-256 of that
  description without the default values, written as JSON in one line (``", "`` and
  ``": "`` between the items, keys in the order of the interface's fields, ASCII only),
  as ``RIHS01_`` and 64 hex digits (:func:`type_hash`).

A service ``pkg/srv/Name`` is described as a type of three nested fields, ``request_message``
(``pkg/srv/Name_Request``), ``response_message`` (``pkg/srv/Name_Response``) and
``event_message`` (``pkg/srv/Name_Event``: ``service_msgs/ServiceEventInfo info``,
``Name_Request[<=1] request``, ``Name_Response[<=1] response``; :func:`service_type_hash`).

rmw_zenoh (the Zenoh middleware of ROS 2) writes the type's DDS name (:func:`dds_type_name`)
and hash into the key expression of every topic and service: ``<domain>/<name>/<DDS type
name>/<type hash>``, e.g. ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c74...`` for
a ``std_msgs/String`` topic, ``example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6b...``
in the key of an ``example_interfaces/srv/AddTwoInts`` service (rmw_zenoh's design document,
https://github.com/ros2/rmw_zenoh/blob/rolling/docs/design.md).

The texts are those of :mod:`flatfloor.messages.schemas` (our ``.msg`` and ``.srv`` files and
:data:`~flatfloor.messages.schemas.STANDARD_DEFINITIONS`); every function also takes other
texts (``definitions``: ``pkg/Type`` or ``pkg/msg/Type`` → ``.msg`` text, ``pkg/srv/Name`` →
``.srv`` text), which take precedence.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Callable, Mapping
from functools import cache
from typing import Any

from flatfloor.messages.schemas import msg_definition, split_srv, srv_definition

__all__ = [
    "FIELD_TYPE_IDS", "RIHS01_PREFIX", "dds_type_name", "hash_type_description",
    "service_type_description", "service_type_hash", "srv_definition", "type_description",
    "type_hash",
]

RIHS01_PREFIX = "RIHS01_"
"""What a version 1 type hash starts with (then 64 lowercase hex digits)."""

FIELD_TYPE_IDS: dict[str, int] = {
    "nested": 1,
    "int8": 2, "uint8": 3, "int16": 4, "uint16": 5, "int32": 6, "uint32": 7,
    "int64": 8, "uint64": 9, "float32": 10, "float64": 11,
    "char": 3,  # a .msg char is an IDL uint8
    "bool": 15, "byte": 16, "string": 17, "wstring": 18,
    "string<=": 21, "wstring<=": 22,
}
"""The ``type_description_interfaces/FieldType`` id of a single value of each ``.msg`` type
(``nested``: a message type; ``string<=``: a bounded string). An array ``T[N]`` has the id
of ``T`` + 48, a bounded sequence ``T[<=N]`` + 96, an unbounded sequence ``T[]`` + 144."""

_ARRAY, _BOUNDED_SEQUENCE, _SEQUENCE = 48, 96, 144
_EMPTY_MEMBER = "structure_needs_at_least_one_member"  # what rosidl gives a type of no fields
_IDENT = r"[A-Za-z][A-Za-z0-9_]*"
_LINE = re.compile(rf"(?P<type>\S+)\s+(?P<name>{_IDENT})\s*(?P<constant>=)?\s*(?P<rest>.*)")
_TYPE = re.compile(
    rf"(?P<base>{_IDENT}(?:/{_IDENT})?)(?:<=(?P<string_bound>\d+))?"
    r"(?:\[(?P<bounded><=)?(?P<size>\d*)\])?"
)

Definitions = Mapping[str, str]
"""Texts by type: ``pkg/Type`` or ``pkg/msg/Type`` → ``.msg`` text, ``pkg/srv/Name`` →
``.srv`` text (``pkg/srv/Name_Request`` and ``_Response`` → the part's text also work)."""


# ----------------------------------------------------------------------------- names


def dds_type_name(type_name: str) -> str:
    """The DDS name of a type (what rmw_zenoh's keys carry): ``pkg/Type`` or ``pkg/msg/Type``
    → ``pkg::msg::dds_::Type_``, ``pkg/srv/Name`` → ``pkg::srv::dds_::Name_``.

    Raises
    ------
    ValueError : not a name of that form
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        parts.insert(1, "msg")
    if len(parts) != 3 or not all(re.fullmatch(_IDENT, p) for p in parts):
        raise ValueError(f"not a ROS 2 type name (pkg/Type, pkg/msg/Type, pkg/srv/Name): "
                         f"{type_name!r}")
    pkg, interface, name = parts
    return f"{pkg}::{interface}::dds_::{name}_"


def _srv_parts(srv_name: str, definitions: Definitions | None) -> tuple[str, str]:
    """The request and response texts of ``pkg/srv/Name`` (``definitions`` first)."""
    if definitions is not None and srv_name in definitions:
        return split_srv(definitions[srv_name])
    return srv_definition(srv_name)


def _is_service(srv_name: str, definitions: Definitions | None) -> bool:
    try:
        _srv_parts(srv_name, definitions)
    except KeyError:
        return False
    return True


_SERVICE_PARTS = ("_Request", "_Response", "_Event")


def _full_name(type_name: str, definitions: Definitions | None) -> str:
    """``pkg/msg/Type`` or ``pkg/srv/Name[_Part]`` of ``pkg/Type``, ``pkg/msg/Type``,
    ``pkg/srv/...``: ``pkg/Name_Request`` (our pseudo-types) is a service's part when
    ``pkg/srv/Name`` is a service and ``pkg/Name_Request`` not a message of ``definitions``."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] in ("msg", "srv") and all(
            re.fullmatch(_IDENT, p) for p in parts):
        return type_name
    if len(parts) != 2 or not all(re.fullmatch(_IDENT, p) for p in parts):
        raise ValueError(f"not a ROS 2 type name (pkg/Type or pkg/msg/Type): {type_name!r}")
    pkg, name = parts
    given_msg = definitions is not None and (
        type_name in definitions or f"{pkg}/msg/{name}" in definitions)
    for suffix in _SERVICE_PARTS:
        srv = name.removesuffix(suffix)
        if srv != name and srv and not given_msg and _is_service(f"{pkg}/srv/{srv}", definitions):
            return f"{pkg}/srv/{name}"
    return f"{pkg}/msg/{name}"


# ----------------------------------------------------------------------------- parsing


def _strip_comment(line: str) -> str:
    """``line`` up to its first ``#`` outside quotes."""
    quote = ""
    escaped = False
    for i, c in enumerate(line):
        if quote:
            if escaped:
                escaped = False
            elif c == "\\":
                escaped = True
            elif c == quote:
                quote = ""
        elif c in "\"'":
            quote = c
        elif c == "#":
            return line[:i]
    return line


def _field_type(spec: str, package: str) -> dict[str, Any]:
    """The ``FieldType`` (as a dict in the interface's field order) of a ``.msg`` field type
    such as ``float64[36]``, ``string<=8[<=4]`` or ``Trajectory`` (of ``package``)."""
    m = _TYPE.fullmatch(spec)
    if m is None or (m["bounded"] and not m["size"]):
        raise ValueError(f"not a ROS 2 field type: {spec!r}")
    base, string_bound = m["base"], m["string_bound"]
    if string_bound is not None:
        if base not in ("string", "wstring"):
            raise ValueError(f"only strings have a bound: {spec!r}")
        type_id, nested = FIELD_TYPE_IDS[f"{base}<="], ""
    elif base in FIELD_TYPE_IDS:
        type_id, nested = FIELD_TYPE_IDS[base], ""
    else:
        pkg, _, name = base.rpartition("/")
        type_id, nested = FIELD_TYPE_IDS["nested"], f"{pkg or package}/msg/{name}"
    capacity = 0
    if m["size"] is not None:  # [N], [<=N] or []
        if m["bounded"]:
            type_id, capacity = type_id + _BOUNDED_SEQUENCE, int(m["size"])
        elif m["size"]:
            type_id, capacity = type_id + _ARRAY, int(m["size"])
        else:
            type_id += _SEQUENCE
    return {"type_id": type_id, "capacity": capacity,
            "string_capacity": int(string_bound or 0), "nested_type_name": nested}


def _field(name: str, type_: dict[str, Any], default: str = "") -> dict[str, Any]:
    return {"name": name, "type": type_, "default_value": default}


def _nested(name: str, type_name: str, type_id: int = 1, capacity: int = 0) -> dict[str, Any]:
    return _field(name, {"type_id": type_id, "capacity": capacity, "string_capacity": 0,
                         "nested_type_name": type_name})


def _parse_fields(text: str, package: str) -> list[dict[str, Any]]:
    """The fields of a ``.msg`` text, in order: constants, comments and blank lines left out;
    a text of no fields has rosidl's one ``uint8 structure_needs_at_least_one_member``."""
    fields = []
    for raw in text.splitlines():
        line = _strip_comment(raw).strip()
        if not line:
            continue
        m = _LINE.fullmatch(line)
        if m is None:
            raise ValueError(f"not a field or constant of a .msg text: {raw!r}")
        if m["constant"]:
            continue
        fields.append(_field(m["name"], _field_type(m["type"], package), m["rest"].strip()))
    if not fields:
        fields.append(_field(_EMPTY_MEMBER, _field_type("uint8", package)))
    return fields


def _fields_of(full_name: str, definitions: Definitions | None) -> list[dict[str, Any]]:
    """The fields of ``pkg/msg/Type``, ``pkg/srv/Name_Request``, ``_Response`` or ``_Event``."""
    pkg, interface, name = full_name.split("/")
    if definitions is not None and full_name in definitions:
        return _parse_fields(definitions[full_name], pkg)
    if interface == "msg":
        short = f"{pkg}/{name}"
        text = definitions[short] if definitions is not None and short in definitions else None
        return _parse_fields(text if text is not None else msg_definition(short), pkg)
    if name.endswith("_Event"):
        srv = name.removesuffix("_Event")
        _srv_parts(f"{pkg}/srv/{srv}", definitions)  # a KeyError if it is not a service
        return [_nested("info", "service_msgs/msg/ServiceEventInfo"),
                _nested("request", f"{pkg}/srv/{srv}_Request", 1 + _BOUNDED_SEQUENCE, 1),
                _nested("response", f"{pkg}/srv/{srv}_Response", 1 + _BOUNDED_SEQUENCE, 1)]
    for part, suffix in enumerate(("_Request", "_Response")):
        if name.endswith(suffix):
            texts = _srv_parts(f"{pkg}/srv/{name.removesuffix(suffix)}", definitions)
            return _parse_fields(texts[part], pkg)
    raise KeyError(f"unknown ROS 2 type {full_name!r}")


# ----------------------------------------------------------------------------- descriptions


def _describe(type_name: str, fields: list[dict[str, Any]],
              fields_of: Callable[[str], list[dict[str, Any]]]) -> dict[str, Any]:
    """The description of ``type_name`` of ``fields`` and of every type they refer to."""
    referenced: dict[str, dict[str, Any]] = {}
    queue = [f["type"]["nested_type_name"] for f in fields]
    while queue:
        name = queue.pop(0)
        if not name or name in referenced or name == type_name:
            continue
        try:
            own = fields_of(name)
        except KeyError as e:
            raise KeyError(f"{type_name} refers to {name}, which is not known: {e}") from None
        referenced[name] = {"type_name": name, "fields": own}
        queue.extend(f["type"]["nested_type_name"] for f in own)
    return {"type_description": {"type_name": type_name, "fields": fields},
            "referenced_type_descriptions": [referenced[n] for n in sorted(referenced)]}


def type_description(type_name: str, definitions: Definitions | None = None) -> dict[str, Any]:
    """The REP-2011 type description of a message type (``pkg/Type`` or ``pkg/msg/Type``; our
    pseudo-types ``pkg/Name_Request`` and ``pkg/Name_Response`` and ``pkg/srv/Name_Request``,
    ``_Response``, ``_Event`` are the parts of the service ``pkg/srv/Name``, and
    ``pkg/srv/Name`` is the service: :func:`service_type_description`).

    Returns
    -------
    ``{"type_description": {"type_name": "pkg/msg/Type", "fields": [...]},
    "referenced_type_descriptions": [...]}``, the referenced types sorted by name; each field
    ``{"name", "type": {"type_id", "capacity", "string_capacity", "nested_type_name"},
    "default_value"}`` — ``default_value`` as the ``.msg`` text writes it (``""``: none);
    not part of the hash.

    Raises
    ------
    KeyError : the type, or one it refers to, has no definition
    ValueError : not a type name, or a text that is not a ``.msg`` text
    """
    full = _full_name(type_name, definitions)
    pkg, interface, name = full.split("/")
    if interface == "srv" and not name.endswith(_SERVICE_PARTS):
        return service_type_description(full, definitions)
    return _describe(full, _fields_of(full, definitions),
                     lambda n: _fields_of(n, definitions))


def service_type_description(srv_name: str,
                             definitions: Definitions | None = None) -> dict[str, Any]:
    """The REP-2011 type description of a service ``pkg/srv/Name``.

    Returns
    -------
    The description of the type ``pkg/srv/Name`` of the fields ``request_message``,
    ``response_message`` and ``event_message`` (nested ``pkg/srv/Name_Request``,
    ``_Response``, ``_Event``), with these and every type they use as the referenced types
    (the form of :func:`type_description`).

    Raises
    ------
    KeyError : not a known service, or it uses a type that has no definition
    ValueError : not ``pkg/srv/Name``
    """
    parts = srv_name.split("/")
    if len(parts) != 3 or parts[1] != "srv" or not all(re.fullmatch(_IDENT, p) for p in parts):
        raise ValueError(f"not a ROS 2 service name (pkg/srv/Name): {srv_name!r}")
    _srv_parts(srv_name, definitions)  # a KeyError if unknown
    fields = [_nested(f"{key}_message", f"{srv_name}_{part}")
              for key, part in (("request", "Request"), ("response", "Response"),
                                ("event", "Event"))]
    return _describe(srv_name, fields, lambda n: _fields_of(n, definitions))


# ----------------------------------------------------------------------------- hashes


def hash_type_description(description: Mapping[str, Any]) -> str:
    """The RIHS01 hash of a type description (of :func:`type_description`'s form).

    Returns
    -------
    ``"RIHS01_"`` and the 64 hex digits of the SHA-256 of the description without its
    default values as compact JSON (rosidl's canonical form).
    """
    def strip(td: Mapping[str, Any]) -> dict[str, Any]:
        return {"type_name": td["type_name"],
                "fields": [{"name": f["name"], "type": {
                    k: f["type"][k]
                    for k in ("type_id", "capacity", "string_capacity", "nested_type_name")}}
                    for f in td["fields"]]}

    hashable = {"type_description": strip(description["type_description"]),
                "referenced_type_descriptions": [
                    strip(td) for td in description["referenced_type_descriptions"]]}
    text = json.dumps(hashable, ensure_ascii=True, allow_nan=False, indent=None,
                      separators=(", ", ": "), sort_keys=False)
    return RIHS01_PREFIX + hashlib.sha256(text.encode("utf-8")).hexdigest()


@cache
def _own_type_hash(full_name: str) -> str:
    return hash_type_description(type_description(full_name))


@cache
def _own_service_type_hash(srv_name: str) -> str:
    return hash_type_description(service_type_description(srv_name))


def type_hash(type_name: str, definitions: Definitions | None = None) -> str:
    """The RIHS01 type hash of a message type (names as :func:`type_description` takes
    them), from our texts (cached) or from ``definitions`` (not cached).

    Returns
    -------
    ``"RIHS01_<64 hex digits>"``, e.g. ``RIHS01_df668c74...`` for ``std_msgs/String``.

    Raises
    ------
    KeyError, ValueError : as :func:`type_description`
    """
    if definitions is None:
        return _own_type_hash(_full_name(type_name, None))
    return hash_type_description(type_description(type_name, definitions))


def service_type_hash(srv_name: str, definitions: Definitions | None = None) -> str:
    """The RIHS01 type hash of a service ``pkg/srv/Name`` (what rmw_zenoh's service keys
    carry), from our texts (cached) or from ``definitions`` (not cached).

    Returns
    -------
    ``"RIHS01_<64 hex digits>"``, the hash of :func:`service_type_description`.

    Raises
    ------
    KeyError, ValueError : as :func:`service_type_description`
    """
    if definitions is None:
        return _own_service_type_hash(srv_name)
    return hash_type_description(service_type_description(srv_name, definitions))
