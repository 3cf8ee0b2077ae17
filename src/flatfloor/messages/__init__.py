"""Typed messages exchanged by nodes on named topics, and their ROS 2 form.

Each message is defined once, in :mod:`flatfloor.messages.types`: the class declares its
ROS 2 type, its default topic and its fields' shapes, and the registry
(:mod:`flatfloor.messages.registry`) derives the rest — the log schema from the ``.msg``
files (:mod:`flatfloor.messages.schemas`), the CDR codec (:mod:`flatfloor.messages.ros`) and
the shape checks of the transport. Topic names are the constants of
:mod:`flatfloor.messages.topics`.

============================ ================================ ===========================
message                      ROS 2 type                       default topic
============================ ================================ ===========================
:class:`PlatformState`       flatfloor_msgs/PlatformState     ``/truth/state``
:class:`MocapPose`           flatfloor_msgs/MocapPose         ``/mocap/pose``
:class:`WheelEncoder`        sensor_msgs/JointState           ``/wheel/encoder``
:class:`StateEstimate`       flatfloor_msgs/StateEstimate     ``/observer/estimate``
:class:`ReferenceState`      flatfloor_msgs/Reference         ``/controller/reference``
:class:`ControlRequest`      flatfloor_msgs/ControlRequest    ``/controller/request``
:class:`ThrusterCommand`     flatfloor_msgs/ThrusterCommand   ``/cmd/thrusters``
:class:`WheelCommand`        flatfloor_msgs/WheelCommand      ``/cmd/wheel``
:class:`PlannedTrajectory`   flatfloor_msgs/Trajectory        ``/planner/trajectory``
:class:`PlantStats`          flatfloor_msgs/PlantStats        ``/plant/stats``
============================ ================================ ===========================

(The table is checked against the registry by the tests; each class declares its fields'
shapes.) Times are integer nanoseconds (``stamp_ns``) on the executor's clock.
"""

from flatfloor.messages import types as _types  # noqa: F401  (registers every message class)
