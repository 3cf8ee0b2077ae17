"""ROS 2 message definitions: flatfloor's ``.msg`` files and the standard types they use.

The ``.msg`` files in ``flatfloor/msg/`` (a ROS 2 package ``flatfloor_msgs``) are the one
definition of our types' fields and layout: the log's ``ros2msg`` schemas are made from them
(:func:`schema_text`) and the CDR codec of :mod:`flatfloor.messages.ros` is built from those
schemas.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

SCHEMA_ENCODING = "ros2msg"
"""The MCAP schema encoding of :func:`schema_text`."""

STANDARD_DEFINITIONS: dict[str, str] = {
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
    "sensor_msgs/Imu": (
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
        "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
        "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
        "float64[9] linear_acceleration_covariance\n"
    ),
    "sensor_msgs/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n"
    ),
    "std_msgs/String": "string data\n",
    "rosgraph_msgs/Clock": "builtin_interfaces/Time clock\n",
    # the first field of every service's _Event message (so part of every service's type hash)
    "service_msgs/ServiceEventInfo": (
        "uint8 REQUEST_SENT = 0\nuint8 REQUEST_RECEIVED = 1\n"
        "uint8 RESPONSE_SENT = 2\nuint8 RESPONSE_RECEIVED = 3\n"
        "uint8 event_type\nbuiltin_interfaces/Time stamp\nchar[16] client_gid\n"
        "int64 sequence_number\n"
    ),
}
"""The standard ROS 2 definitions our messages use, the standard sensor types a platform's
own messages may be, and the types of ROS 2's clock, of ``std_msgs/String`` and of service
events (fields, their order and types as in ROS 2 Jazzy; comments left out)."""

OWN_PACKAGE = "flatfloor_msgs"
"""The ROS 2 package of our own types (the ``.msg`` files in ``flatfloor/msg/``)."""

_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}


def has_definition(type_name: str) -> bool:
    """Whether :func:`msg_definition` knows ``type_name`` (``pkg/Type``)."""
    try:
        msg_definition(type_name)
    except KeyError:
        return False
    return True


def msg_definition(type_name: str) -> str:
    """The ``.msg`` text of one ROS 2 type (ours from ``flatfloor/msg/``, or a standard one);
    ``flatfloor_msgs/Name_Request`` and ``flatfloor_msgs/Name_Response`` are the request and
    the response of our service ``flatfloor_msgs/srv/Name`` (:func:`srv_definition`).

    Raises
    ------
    KeyError : neither a standard type of :data:`STANDARD_DEFINITIONS` nor one of our
        ``.msg`` files nor the request or response of one of our ``.srv`` files
    """
    if type_name in STANDARD_DEFINITIONS:
        return STANDARD_DEFINITIONS[type_name]
    pkg, _, name = type_name.partition("/")
    if pkg != OWN_PACKAGE or not name or "/" in name:
        raise KeyError(f"unknown ROS 2 type {type_name!r}")
    path = resources.files("flatfloor").joinpath("msg", f"{name}.msg")
    if path.is_file():
        return path.read_text("utf-8")
    for suffix, part in (("_Request", 0), ("_Response", 1)):
        srv = name.removesuffix(suffix)
        if srv != name and srv:
            try:
                return srv_definition(f"{pkg}/srv/{srv}")[part]
            except KeyError:
                break
    raise KeyError(f"unknown ROS 2 type {type_name!r}")


def split_srv(text: str) -> tuple[str, str]:
    """The request and the response texts of a ``.srv`` text (the parts before and after its
    ``---`` line, each ending in a newline unless empty).

    Raises
    ------
    ValueError : the text has not exactly one ``---`` line
    """
    lines = text.splitlines()
    cuts = [i for i, line in enumerate(lines) if line.strip() == "---"]
    if len(cuts) != 1:
        raise ValueError(f"a .srv text has one '---' line, this one has {len(cuts)}")
    join = lambda part: "".join(f"{line}\n" for line in part)  # noqa: E731
    return join(lines[:cuts[0]]), join(lines[cuts[0] + 1:])


def srv_definition(srv_name: str) -> tuple[str, str]:
    """The request and the response texts of one of our services (``flatfloor_msgs/srv/Name``,
    from ``flatfloor/msg/srv/Name.srv``); :func:`msg_definition` gives the same texts as the
    pseudo-types ``flatfloor_msgs/Name_Request`` and ``flatfloor_msgs/Name_Response``.

    Raises
    ------
    KeyError : not one of our ``.srv`` files
    """
    pkg, interface, name = (srv_name.split("/") + ["", ""])[:3]
    if srv_name.count("/") != 2 or pkg != OWN_PACKAGE or interface != "srv" or not name:
        raise KeyError(f"unknown ROS 2 service {srv_name!r}")
    path = resources.files("flatfloor").joinpath("msg", "srv", f"{name}.srv")
    if not path.is_file():
        raise KeyError(f"unknown ROS 2 service {srv_name!r}")
    return split_srv(path.read_text("utf-8"))


def field_types(text: str) -> list[str]:
    """The complex (non-primitive) field types of a ``.msg`` text, in order (``pkg/Type``)."""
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
    queue = field_types(parts[0])
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = msg_definition(dep)
        parts.append(f"{'=' * 80}\nMSG: {dep}\n{text}")
        queue.extend(field_types(text))
    return "\n".join(p.rstrip("\n") for p in parts) + "\n"


def normalise_type(name: str) -> str:
    """``pkg/msg/Type`` (how rosbag2 metadata and rmw spell types) → ``pkg/Type``."""
    parts = name.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 and parts[1] == "msg" else name
