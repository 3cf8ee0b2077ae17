"""Scenarios: one module each, found by the registry (see :mod:`flatfloor.scenarios.base`).

``circle``, ``semicircle`` and ``line`` plan a trajectory through the scenario's states and
track it; ``mission`` plans through the waypoints of the user's mission file and ``track``
follows a given trajectory file (a plan JSON, or a CSV planned through); ``coast`` releases
the platform with no control. ``flatfloor run --help`` lists them
all; docs/design.md, section 5, gives their defaults.
"""
