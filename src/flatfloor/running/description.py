"""One run description: everything a run is built from, made once from the config.

:func:`describe` resolves the scenario in the registry, loads nothing heavy, checks every
input once (the start on the floor, the rates, the roles' implementations) and returns a
:class:`RunDescription` that whichever runtime executes: in one process, lock-step
(:mod:`flatfloor.running.inproc`), or one process per node over Zenoh
(:mod:`flatfloor.running.zenoh`, each process describing the run again from the same config).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flatfloor.config import Config
from flatfloor.control.roles import RoleClasses, resolve_roles
from flatfloor.errors import ConfigError
from flatfloor.model.platform import Platform
from flatfloor.runtime.node import seconds_to_ns
from flatfloor.scenarios import registry
from flatfloor.scenarios.base import Mission, Scenario


@dataclass(frozen=True)
class RunDescription:
    """What every node of a run is built from (the same in every runtime).

    Attributes
    ----------
    scenario : the scenario (from :mod:`flatfloor.scenarios.registry`)
    cfg : the run's configuration
    mission : what the planner is asked for (None: a free-motion scenario)
    duration_s : the run's length [s]
    metrics_span_s : the span the tracking errors are taken over [s]
    period_ns : the controller's period [ns] (observer, controller, modulator, recorder)
    plant_period_ns : the plant's period [ns]: the finest common tick of the controller and
        every sensor (:func:`sensor_periods`), so each sensor samples a fresh truth
    model : the controller's platform model
    roles : the implementation of each role (``controller.type`` …); None for free motion
    config_files : the YAML files the config was loaded from, in order (the figures' titles)
    """

    scenario: Scenario
    cfg: Config
    mission: Mission | None
    duration_s: float
    metrics_span_s: float
    period_ns: int
    plant_period_ns: int
    model: Platform
    roles: RoleClasses | None
    config_files: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def tracking(self) -> bool:
        return self.mission is not None

    @property
    def duration_ns(self) -> int:
        return seconds_to_ns(self.duration_s)

    @property
    def period_s(self) -> float:
        return self.period_ns / 1e9

    @property
    def n_samples(self) -> int:
        """Samples the recorder takes at most (one per controller period, both ends)."""
        return self.duration_ns // self.period_ns + 1


MAX_DURATION_S = 1e6
"""The longest run accepted [s] (11.6 days of floor time; at 1 kHz about an hour of
computing on one core, shown by the progress bar)."""


def rate_keys(cfg: Config) -> list[tuple[str, float]]:
    """The run's rates [Hz] by config key: the controller's, the motion capture's
    (``sensors.rate``, also the wheel encoder's) and every enabled sensor sub-section's of
    ``sensors:`` (one with ``enabled`` and ``rate`` keys)."""
    rates = [("controller.rate", cfg.controller.rate), ("sensors.rate", cfg.sensors.rate)]
    for name in type(cfg.sensors).model_fields:
        section = getattr(cfg.sensors, name)
        if getattr(section, "enabled", False) is True and hasattr(section, "rate"):
            rates.append((f"sensors.{name}.rate", section.rate))
    return rates


def checked_period(key: str, rate_hz: float, dt_s: float) -> int:
    """The period [ns] of the rate ``key`` = ``rate_hz``: a whole number of physics steps
    ``dt_s``; otherwise a one-line ConfigError naming the key and the nearest rates that are."""
    dt_ns = seconds_to_ns(dt_s)
    steps = 1.0 / (rate_hz * dt_s)
    if steps < 1.0 - 1e-9:
        raise ConfigError(f"{key}: {rate_hz:g} Hz is faster than the physics step "
                          f"(sim.dt = {dt_s:g} s allows at most {1.0 / dt_s:g} Hz)")
    if steps > 1e12:
        raise ConfigError(f"{key}: {rate_hz:g} Hz is too slow (a period of {1 / rate_hz:g} s)")
    period = seconds_to_ns(1.0 / rate_hz)
    if period % dt_ns or abs(period - 1e9 / rate_hz) > 1e-3:
        k = max(1, math.floor(steps))
        near = sorted({1.0 / (n * dt_s) for n in (k, k + 1)}, reverse=True)
        shown = " or ".join(f"{r:.6g} Hz" for r in near)
        raise ConfigError(
            f"{key}: {rate_hz:g} Hz gives a period of {1e3 / rate_hz:.6g} ms, not a whole "
            f"number of physics steps (sim.dt = {dt_s * 1e3:g} ms); nearest: {shown}")
    return period


def sensor_periods(cfg: Config) -> list[int]:
    """The sampling periods [ns] of the run's sensors (:func:`rate_keys` but the
    controller's), each checked against ``sim.dt``."""
    return [checked_period(k, r, cfg.sim.dt) for k, r in rate_keys(cfg)[1:]]


def check_timing(scenario: Scenario, cfg: Config) -> tuple[int, list[int], float]:
    """The controller's period [ns], the sensors' periods [ns] and the run's duration [s],
    each checked: whole numbers of physics steps, a duration of at most
    :data:`MAX_DURATION_S`. A one-line ConfigError naming the key otherwise."""
    period = checked_period("controller.rate", cfg.controller.rate, cfg.sim.dt)
    periods = sensor_periods(cfg)
    duration_s = float(scenario.duration(cfg))
    if not math.isfinite(duration_s) or duration_s > MAX_DURATION_S:
        raise ConfigError(f"scenario.duration: the run would last {duration_s:g} s; at most "
                          f"{MAX_DURATION_S:g} s")
    return period, periods, duration_s


MAX_START_SPEED = 10.0
"""The fastest start accepted [m/s] (ten times the planner's default speed bound)."""

MAX_START_RATE = 2 * math.pi
"""The fastest start turn rate accepted [rad/s] (one turn a second)."""


def check_start_on_floor(cfg: Config, model: Platform) -> None:
    """A start outside the usable floor is a bad input."""
    x0 = cfg.scenario.initial_state
    speed = math.hypot(x0[3], x0[4])
    if speed > MAX_START_SPEED:
        raise ConfigError(f"scenario.initial_state: a speed of {speed:g} m/s; a start may move "
                          f"at most {MAX_START_SPEED:g} m/s")
    if abs(x0[5]) > MAX_START_RATE:
        raise ConfigError(f"scenario.initial_state: a turn rate of {x0[5]:g} rad/s; a start "
                          f"may turn at most {MAX_START_RATE:g} rad/s")
    limit = cfg.plant.wheel_speed_limit
    if abs(x0[6]) > limit:
        raise ConfigError(f"scenario.initial_state: a wheel speed of {x0[6]:g} rad/s beyond "
                          f"the wheel's limit {limit:g} rad/s (plant.wheel_speed_limit)")
    half = np.array(cfg.floor.area) / 2 - model.radius
    if abs(x0[0]) > half[0] or abs(x0[1]) > half[1]:
        raise ConfigError(
            f"scenario.initial_state: ({x0[0]}, {x0[1]}) puts the platform outside the "
            f"{cfg.floor.area[0]} × {cfg.floor.area[1]} m floor"
        )


def describe(scenario: str | Scenario, cfg: Config, *, check_roles: bool = True,
             config_files: Sequence[str | Path] = ()) -> RunDescription:
    """Describe a run of ``scenario`` with ``cfg``, checking every input once.

    With ``check_roles`` the implementation of every role is resolved and checked now (a
    one-line :class:`~flatfloor.errors.ConfigError` if one does not fit); otherwise each when
    its node is built (a process of the Zenoh runtime imports only its own).

    Raises
    ------
    ConfigError : an unknown scenario, a start off the floor, a role that does not fit, or a
        free-motion scenario asked to run over Zenoh
    """
    sc = registry.get(scenario) if isinstance(scenario, str) else scenario
    model = cfg.platform.to_platform()
    check_start_on_floor(cfg, model)
    mission = sc.mission(cfg)
    if mission is None and cfg.sim.runtime.type == "zenoh":
        raise ConfigError(
            f"sim.runtime.type: {sc.name} has no control nodes; run it in one process")
    period, periods, duration_s = check_timing(sc, cfg)
    return RunDescription(
        scenario=sc,
        cfg=cfg,
        mission=mission,
        duration_s=duration_s,
        metrics_span_s=sc.metrics_span(cfg),
        period_ns=period,
        plant_period_ns=math.gcd(period, *periods),
        model=model,
        roles=resolve_roles(cfg, check=check_roles) if mission is not None else None,
        config_files=tuple(str(f) for f in config_files),
    )
