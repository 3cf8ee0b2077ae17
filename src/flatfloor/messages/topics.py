"""The names of flatfloor's topics (ROS 2 topic names; a Zenoh key drops the leading ``/``).

Each message class has one of these as its default topic (declared with the class in
:mod:`flatfloor.messages.types`); :data:`TF` and :data:`PLANNER_PATH` carry the standard
views the log derives (``tf2_msgs/TFMessage``, ``nav_msgs/Path``).
"""

from __future__ import annotations

TRUTH_STATE = "/truth/state"
"""The plant's true state (:class:`~flatfloor.messages.types.PlatformState`)."""
MOCAP_POSE = "/mocap/pose"
"""Motion-capture samples (:class:`~flatfloor.messages.types.MocapPose`)."""
WHEEL_ENCODER = "/wheel/encoder"
"""Measured reaction-wheel speed (:class:`~flatfloor.messages.types.WheelEncoder`)."""
OBSERVER_ESTIMATE = "/observer/estimate"
"""The observer's estimate (:class:`~flatfloor.messages.types.StateEstimate`)."""
PLANNER_TRAJECTORY = "/planner/trajectory"
"""The planned trajectory (:class:`~flatfloor.messages.types.PlannedTrajectory`)."""
CONTROLLER_REFERENCE = "/controller/reference"
"""The point of the plan being tracked (:class:`~flatfloor.messages.types.ReferenceState`)."""
CONTROLLER_REQUEST = "/controller/request"
"""The controller's continuous request (:class:`~flatfloor.messages.types.ControlRequest`)."""
CONTROLLER_THRUSTER_HEALTH = "/controller/thruster_health"
"""Which thrusters the tracker uses (:class:`~flatfloor.messages.types.ThrusterHealth`)."""
CMD_THRUSTERS = "/cmd/thrusters"
"""Valve commands (:class:`~flatfloor.messages.types.ThrusterCommand`)."""
CMD_WHEEL = "/cmd/wheel"
"""Wheel torque commands (:class:`~flatfloor.messages.types.WheelCommand`)."""
PLANT_STATS = "/plant/stats"
"""What the simulated actuators delivered (:class:`~flatfloor.messages.types.PlantStats`)."""
EVENTS = "/events"
"""What nodes report happened (:class:`~flatfloor.messages.types.NodeEvents`); each node
publishes on its own, :func:`events_of`."""
TF = "/tf"
"""``tf2_msgs/TFMessage``: ``world`` → ``base_link`` of the truth (a view the log derives)."""
PLANNER_PATH = "/planner/path"
"""``nav_msgs/Path`` of the planned trajectory's knots (a view the log derives)."""
IMU_DATA = "/imu/data"
"""The IMU's gyro and accelerometer samples (:class:`~flatfloor.messages.types.ImuSample`)."""


def events_of(node: str) -> str:
    """The topic a node reports its events on: ``/NODE/events``."""
    return f"/{node}/events"
