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
}
"""The standard ROS 2 definitions our messages use, and the standard sensor types a
platform's own messages may be (field lists as in ROS 2 Humble/Jazzy)."""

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
    """The ``.msg`` text of one ROS 2 type (ours from ``flatfloor/msg/``, or a standard one).

    Raises
    ------
    KeyError : neither a standard type of :data:`STANDARD_DEFINITIONS` nor one of our
        ``.msg`` files
    """
    if type_name in STANDARD_DEFINITIONS:
        return STANDARD_DEFINITIONS[type_name]
    pkg, _, name = type_name.partition("/")
    path = resources.files("flatfloor").joinpath("msg", f"{name}.msg")
    if pkg != OWN_PACKAGE or not name or "/" in name or not path.is_file():
        raise KeyError(f"unknown ROS 2 type {type_name!r}")
    return path.read_text("utf-8")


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
