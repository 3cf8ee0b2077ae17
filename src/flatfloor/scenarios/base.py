"""What a scenario is: a mission for the tracker, or free motion, and how long it lasts.

A scenario is one object of a :class:`Scenario` subclass, in one module of
:mod:`flatfloor.scenarios` named after it (``flatfloor/scenarios/line.py`` defines ``line``),
exposed as the module's ``SCENARIO``. The registry (:mod:`flatfloor.scenarios.registry`)
finds the modules without importing them, so listing the scenarios costs nothing.

A :class:`TrackingScenario` asks the planner for a :class:`Mission` (waypoints, segment
durations, an optional hold) and runs the whole tracker; a :class:`FreeScenario` runs the
plant and its sensors with no control from ``scenario.initial_state`` and measures the motion
against a reference of its own (docs/design.md, section 5).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flatfloor.config import Config
from flatfloor.control.trajectory import Trajectory
from flatfloor.errors import ConfigError
from flatfloor.paths import check_path

ReferenceFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]
"""Times [s], shape (k,) → reference states, shape (k, 7)."""


@dataclass
class Mission:
    """What a tracking scenario asks of the planner.

    Attributes
    ----------
    states : ndarray, shape (M, 7) — the waypoints, the first is the start
    segment_durations : list of M − 1 floats (M if ``closed``) — time between waypoints [s]
    closed : plan back to the first state
    hold_s : rest at the end this long, part of the reference [s]
    laps : how many times a closed plan is flown
    trajectory : a plan given whole (``track``), followed as it is instead of planning
        through ``states`` (then its first and last knot states, and one segment of its
        duration); knots from t = 0
    knots : collocation knots per segment (None: ``planner.knots``)
    """

    states: NDArray[np.float64]
    segment_durations: list[float]
    closed: bool
    hold_s: float
    laps: int = 1
    trajectory: Trajectory | None = None
    knots: int | None = None

    @property
    def planned_duration(self) -> float:
        """The reference's length [s]: the laps and the hold."""
        return self.laps * sum(self.segment_durations) + self.hold_s


class Scenario(ABC):
    """One scenario: its name, a one-line summary, and what a run of it needs.

    Subclass :class:`TrackingScenario` or :class:`FreeScenario` rather than this class.
    """

    name: str
    summary: str
    tracking: bool

    @abstractmethod
    def duration(self, cfg: Config) -> float:
        """The run's length [s]: ``scenario.duration`` if set, else the scenario's own."""

    @abstractmethod
    def metrics_span(self, cfg: Config) -> float:
        """The span [s] the tracking errors are taken over."""

    def mission(self, cfg: Config) -> Mission | None:
        """The planner's mission, or None for free motion."""
        return None

    def reference(self, cfg: Config) -> ReferenceFn | None:
        """The reference of a free-motion run (None: the plan is the reference)."""
        return None

    def start(self, cfg: Config) -> list[float]:
        """The state the run starts in, before a plan exists, shape (7,)."""
        return list(cfg.scenario.initial_state)

    def __repr__(self) -> str:
        return f"<scenario {self.name}: {self.summary}>"


class TrackingScenario(Scenario):
    """A planned mission tracked by the observer, controller and modulator of the config."""

    tracking = True

    @abstractmethod
    def mission(self, cfg: Config) -> Mission:
        """The waypoints the planner plans through."""

    def duration(self, cfg: Config) -> float:
        d = cfg.scenario.duration
        return float(d) if d is not None else self.mission(cfg).planned_duration

    def metrics_span(self, cfg: Config) -> float:
        return min(self.duration(cfg), self.mission(cfg).planned_duration)

    def start(self, cfg: Config) -> list[float]:
        return [float(v) for v in self.mission(cfg).states[0]]


class FreeScenario(Scenario):
    """The plant and its sensors with no control, released at ``scenario.initial_state``."""

    tracking = False
    default_duration_s: float = 60.0

    def duration(self, cfg: Config) -> float:
        d = cfg.scenario.duration
        return float(d) if d is not None else self.default_duration_s

    def metrics_span(self, cfg: Config) -> float:
        return self.duration(cfg)

    @abstractmethod
    def reference(self, cfg: Config) -> ReferenceFn:
        """What the errors are measured against."""


def scenario_file(cfg: Config, key: str, scenario: str, what: str) -> Path:
    """The file the config key ``scenario.<key>`` names (a mission, a trajectory), which the
    scenario ``scenario`` needs: ``what`` says what it is and how to give it.

    Raises
    ------
    ConfigError : the key is not set, or its path cannot be held by the system.
    """
    path = getattr(cfg.scenario, key)
    if path is None:
        raise ConfigError(f"scenario.{key}: the {scenario} scenario needs {what}")
    return check_path(path, f"scenario.{key}")
