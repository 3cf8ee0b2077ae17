"""``line``: from rest at ``scenario.line_from`` to rest at ``scenario.line_to`` (heading 0) in
``scenario.line_duration``, then hold ``scenario.hold`` (defaults: (0, 1.5) → (2, 1.5) m in
60 s, hold 20 s)."""

from __future__ import annotations

import numpy as np

from flatfloor.config import Config
from flatfloor.scenarios.base import Mission, TrackingScenario


class Line(TrackingScenario):
    name = "line"
    summary = "2 m straight line in 60 s, then a 20 s hold (the paper's hardware run)"

    def mission(self, cfg: Config) -> Mission:
        sc = cfg.scenario
        a = np.array([*sc.line_from, 0, 0, 0, 0, 0], dtype=float)
        b = np.array([*sc.line_to, 0, 0, 0, 0, 0], dtype=float)
        return Mission(np.stack([a, b]), [sc.line_duration], False, sc.hold)


SCENARIO = Line()
