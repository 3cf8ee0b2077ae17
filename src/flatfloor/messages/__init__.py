"""Typed messages exchanged by nodes on named topics, and their ROS 2 form.

Each message is defined once, in :mod:`flatfloor.messages.types`: the class declares its
ROS 2 type, its default topic and its fields' shapes, and the registry
(:mod:`flatfloor.messages.registry`) derives the rest — the log schema from the ``.msg``
files (:mod:`flatfloor.messages.schemas`), the CDR codec (:mod:`flatfloor.messages.ros`) and
the shape checks of the transport. Topic names are the constants of
:mod:`flatfloor.messages.topics`.

Each class declares its fields' shapes. Times are integer nanoseconds (``stamp_ns``) on the
executor's clock. The messages (this table is made from the registry at import):
"""

from flatfloor.messages import types as _types  # noqa: F401  (registers every message class)
from flatfloor.messages.registry import MESSAGES as _MESSAGES


def _table() -> str:
    rows = [(f":class:`{s.name}`", s.ros_type, f"``{s.topic}``") for s in _MESSAGES.values()]
    widths = [max(len(r[i]) for r in [*rows, ("message", "ROS 2 type", "default topic")])
              for i in range(3)]
    rule = " ".join("=" * w for w in widths)
    line = lambda r: " ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()  # noqa: E731
    return "\n".join(["", rule, line(("message", "ROS 2 type", "default topic")), rule,
                      *(line(r) for r in rows), rule, ""])


__doc__ = (__doc__ or "") + _table()
