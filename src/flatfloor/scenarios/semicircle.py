"""``semicircle``: the first half of ``circle`` (states 0 … n/2, 100 s by default), not
closed."""

from __future__ import annotations

from flatfloor.config import Config
from flatfloor.control.waypoints import circle_states
from flatfloor.scenarios.base import Mission, TrackingScenario


class Semicircle(TrackingScenario):
    name = "semicircle"
    summary = "the first half of circle, 100 s (the paper's hardware run)"

    def mission(self, cfg: Config) -> Mission:
        sc = cfg.scenario
        states = circle_states(sc.center, sc.radius, sc.states, sc.states * sc.segment_duration)
        half = sc.states // 2
        return Mission(states[: half + 1], [sc.segment_duration] * half, False, 0.0)


SCENARIO = Semicircle()
