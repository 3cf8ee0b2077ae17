"""``circle``: a lap (or ``scenario.laps``) of the circle, counter-clockwise, heading along it.

``scenario.states`` states on a circle of ``scenario.radius`` about ``scenario.center``,
``scenario.segment_duration`` apart (defaults: 40 states, 0.5 m about (0.5, 2.0), 5 s: 200 s a
lap), heading tangent (θ = φ + π/2); the run starts at state 0 with its velocity and the
planner plans every consecutive pair, closing the loop.
"""

from __future__ import annotations

from flatfloor.config import Config
from flatfloor.control.waypoints import circle_states
from flatfloor.scenarios.base import Mission, TrackingScenario


class Circle(TrackingScenario):
    name = "circle"
    summary = "40 states on a 0.5 m circle, 200 s a lap (the paper's Table 2)"

    def mission(self, cfg: Config) -> Mission:
        sc = cfg.scenario
        states = circle_states(sc.center, sc.radius, sc.states, sc.states * sc.segment_duration)
        return Mission(states, [sc.segment_duration] * sc.states, True, 0.0, sc.laps)


SCENARIO = Circle()
