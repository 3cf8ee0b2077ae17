"""``mission``: the user's own mission, read from a mission file (``scenario.mission_file``).

``flatfloor run mission FILE.yaml`` sets ``scenario.mission_file`` to FILE.yaml. The file
(README, "Your own mission"; docs/design.md §5)::

    waypoints:                        # at least 2; the run starts at the first
      - {t: 0, pose: [0.0, 1.5, 0.0]}                       # t [s]; x, y [m], theta [rad]
      - {t: 20, pose: [0.5, 1.5], theta_deg: 90}            # or the heading in degrees
      - {t: 30, pose: [1.0, 1.5, 0.0], velocity: [0.05, 0.0, 0.0]}  # vx, vy [m/s], omega [rad/s]
      - {t: 45, pose: [1.5, 1.5, 0.0]}                      # no velocity: at rest
    hold: 10                          # optional: rest at the last pose this long [s]
    description: free text            # optional

The first waypoint is at ``t: 0``, the times increase strictly, every pose keeps the platform
on the floor (``floor.area``), every velocity is within the planner's bounds, and every
segment can be flown in its time (the planner's own checks, made before anything runs). The
reaction wheel is at rest at every waypoint. The heading turns the shortest way between two
waypoints (a turn of more than 180° needs a waypoint in between). The planner plans a
minimum-energy segment between each pair of consecutive waypoints, passing each at its time
with its pose and velocity exactly, and the tracker follows the plan; the reference ends with
the hold (at rest: the last waypoint must then be at rest).

Any fault of the file is a one-line :class:`~flatfloor.errors.ConfigError` naming the file,
the waypoint and the key, e.g. ``mission.yaml: waypoints.2.t: must be after waypoints.1.t
(12 s)`` (exit status 2, nothing created).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flatfloor import yaml12
from flatfloor.config import Config
from flatfloor.control.planner import Planner
from flatfloor.errors import ConfigError, PlanningError
from flatfloor.scenarios.base import Mission, TrackingScenario, scenario_file

Array = NDArray[np.float64]

WAYPOINT_KEYS = ("t", "pose", "theta", "theta_deg", "velocity")
"""The keys of one waypoint."""

FILE_KEYS = ("waypoints", "hold", "description")
"""The top-level keys of a mission file."""


def _number(value: object, where: str) -> float:
    """``value`` as a finite float (a YAML number, not text or a boolean)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{where}: must be a finite number, got {value!r}")
    return v


def _numbers(value: object, sizes: Sequence[int], what: str, where: str) -> list[float]:
    """``value`` as a list of one of ``sizes`` finite numbers (``what`` names them)."""
    if not isinstance(value, list) or len(value) not in sizes:
        raise ConfigError(f"{where}: expected {what}, got {value!r}")
    return [_number(v, f"{where}.{i}") for i, v in enumerate(value)]


def _waypoint(item: object, where: str) -> tuple[float, Array]:
    """One waypoint mapping → (t [s], state (7,)); ``where`` is ``SOURCE: waypoints.I``."""
    if not isinstance(item, dict):
        raise ConfigError(f"{where}: expected a mapping with t and pose, got {item!r}")
    for key in item:
        if key not in WAYPOINT_KEYS:
            raise ConfigError(f"{where}.{key}: unknown key (have {', '.join(WAYPOINT_KEYS)})")
    for key in ("t", "pose"):
        if key not in item:
            raise ConfigError(f"{where}.{key}: missing")
    t = _number(item["t"], f"{where}.t")
    pose = _numbers(item["pose"], (2, 3), "[x, y, theta] (m, m, rad) or [x, y]",
                    f"{where}.pose")
    given = [k for k in ("theta", "theta_deg") if k in item] + (["pose"] if len(pose) == 3
                                                               else [])
    if len(given) > 1:
        raise ConfigError(f"{where}: the heading is given twice ({' and '.join(given)}); "
                          "give one of pose's third value, theta [rad] or theta_deg [°]")
    if not given:
        raise ConfigError(f"{where}.pose: no heading: give [x, y, theta] (rad), or theta or "
                          "theta_deg beside [x, y]")
    if "theta" in item:
        pose.append(_number(item["theta"], f"{where}.theta"))
    elif "theta_deg" in item:
        pose.append(math.radians(_number(item["theta_deg"], f"{where}.theta_deg")))
    velocity = [0.0, 0.0, 0.0]
    if "velocity" in item:
        velocity = _numbers(item["velocity"], (3,), "[vx, vy, omega] (m/s, m/s, rad/s)",
                            f"{where}.velocity")
    return t, np.array([*pose, *velocity, 0.0])


Label = Callable[[int, str | None], str]
"""(waypoint index, key or None) → how an error names it, e.g. ``(2, "t")`` →
``"waypoints.2.t"``."""


def check_waypoints(times: Array, states: Array, cfg: Config, source: str,
                    label: Label, knots: int | None = None) -> None:
    """Check waypoints before anything runs: times strictly increasing, poses on the floor,
    and each segment one the planner accepts (velocity bounds, reachable in its time).

    Parameters
    ----------
    times : shape (M,) [s]; states : shape (M, 7)
    cfg : the run's config (platform, planner bounds, ``floor.area``)
    source : the file, first in every error
    label : how an error names a waypoint and its key (:data:`Label`)
    knots : the knots of each segment's plan (None: ``planner.knots``)

    Raises
    ------
    ConfigError : one line naming the file, the waypoint and the key.
    """
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            raise ConfigError(f"{source}: {label(i, 't')}: must be after {label(i - 1, 't')} "
                              f"({times[i - 1]:g} s)")
    model = cfg.platform.to_platform()
    try:
        planner = Planner(model, cfg.planner, cfg.floor.area)
    except PlanningError as e:
        raise ConfigError(f"{source}: {e}") from None
    lim = planner.position_limit
    for i, s in enumerate(states):
        if abs(s[0]) > lim[0] or abs(s[1]) > lim[1]:
            raise ConfigError(
                f"{source}: {label(i, 'pose')}: ({s[0]:g}, {s[1]:g}) m is off the floor: a "
                f"platform of radius {model.radius:g} m on the {cfg.floor.area[0]:g} m × "
                f"{cfg.floor.area[1]:g} m floor (floor.area) keeps |x| ≤ {lim[0]:g} m and "
                f"|y| ≤ {lim[1]:g} m")
    for i in range(1, len(times)):
        try:
            planner.check_request(states[i - 1], states[i], float(times[i] - times[i - 1]),
                                  knots)
        except PlanningError as e:
            raise ConfigError(f"{source}: {label(i, None)}: from {label(i - 1, None)}: {e}") \
                from None


def mission_from_data(data: object, cfg: Config, source: str) -> Mission:
    """The mission of a mission file's parsed content (module docstring), checked.

    Parameters
    ----------
    data : the parsed YAML document
    cfg : the run's config (floor, planner and platform bounds)
    source : how errors name the file

    Returns
    -------
    Mission — the waypoints (shape (M, 7), wheel at rest), their segment durations [s], not
    closed, with the file's hold [s].

    Raises
    ------
    ConfigError : one line naming the file, the waypoint and the key.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a mapping with waypoints (and hold), got "
                          f"{type(data).__name__}")
    for key in data:
        if key not in FILE_KEYS:
            raise ConfigError(f"{source}: {key}: unknown key (have {', '.join(FILE_KEYS)})")
    if "description" in data and not isinstance(data["description"], str):
        raise ConfigError(f"{source}: description: expected text")
    items: Any = data.get("waypoints")
    if not isinstance(items, list):
        raise ConfigError(f"{source}: waypoints: expected a list of at least 2 waypoints, got "
                          f"{items!r}")
    if len(items) < 2:
        raise ConfigError(f"{source}: waypoints: expected at least 2 waypoints, got {len(items)}")
    hold = _number(data.get("hold", 0.0), f"{source}: hold")
    if hold < 0:
        raise ConfigError(f"{source}: hold: must be at least 0 s, got {hold:g}")

    def label(i: int, key: str | None) -> str:
        return f"waypoints.{i}" if key is None else f"waypoints.{i}.{key}"

    parsed = [_waypoint(item, f"{source}: waypoints.{i}") for i, item in enumerate(items)]
    times = np.array([p[0] for p in parsed])
    states = np.stack([p[1] for p in parsed])
    if times[0] != 0.0:
        raise ConfigError(f"{source}: waypoints.0.t: must be 0 (the run starts at the first "
                          f"waypoint), got {times[0]:g}")
    check_waypoints(times, states, cfg, source, label)
    if hold > 0 and np.any(states[-1, 3:6] != 0.0):
        raise ConfigError(f"{source}: hold: the last waypoint (waypoints.{len(items) - 1}) "
                          "must be at rest to hold (leave out its velocity)")
    return Mission(states, [float(d) for d in np.diff(times)], False, hold)


def read_mission(path: str | Path, cfg: Config) -> Mission:
    """Read and check the mission file ``path`` (read safely: :func:`flatfloor.yaml12.load_file`);
    see :func:`mission_from_data`."""
    return mission_from_data(yaml12.load_file(path, "mission"), cfg, str(path))


class MissionScenario(TrackingScenario):
    name = "mission"
    summary = "your own waypoints from a mission file: flatfloor run mission FILE.yaml"

    def mission(self, cfg: Config) -> Mission:
        return read_mission(scenario_file(cfg, "mission_file", self.name, "a mission file "
                                          "(flatfloor run mission FILE.yaml)"), cfg)


SCENARIO = MissionScenario()
