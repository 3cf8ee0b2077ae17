"""Scenarios: what a run sets up, runs and measures (DESIGN §5).

``coast`` releases the platform at ``scenario.initial_state`` with no control for
``scenario.duration`` seconds. Its reference is the motion a flat, frictionless floor would
give (uniform straight-line motion and constant turn rate), so its errors measure what the
floor does to the platform.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from flatfloor.analysis.metrics import compute_metrics
from flatfloor.analysis.result import SimResult
from flatfloor.io.config import Config
from flatfloor.model.platform import Platform
from flatfloor.runtime.node import Executor, period_from_rate, seconds_to_ns

if TYPE_CHECKING:
    from flatfloor.sim.floor import FloorMap

SCENARIOS = ("coast",)
DEFAULT_DURATION_S = {"coast": 60.0}


@dataclass
class RunOutcome:
    """A finished run: the recorded result and its metrics."""

    result: SimResult
    metrics: dict[str, Any]


def scenario_duration(name: str, cfg: Config) -> float:
    """The run length [s]: ``scenario.duration`` or the scenario's default."""
    d = cfg.scenario.duration
    return float(d) if d is not None else DEFAULT_DURATION_S[name]


def ballistic_reference(x0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Free motion on a flat floor from x0, shape (len(t), 7)."""
    ref = np.tile(np.asarray(x0, dtype=float), (len(t), 1))
    ref[:, 0:3] += np.outer(t, x0[3:6])
    return ref


def run_coast(cfg: Config, floor: FloorMap) -> RunOutcome:
    """Run the ``coast`` scenario in one process, lock-step."""
    from flatfloor.runtime.recorder import Recorder
    from flatfloor.sim.plant import Plant
    from flatfloor.sim.sensors import MotionCapture, WheelEncoderSensor, sensor_rngs

    wall0 = time.perf_counter()
    duration = scenario_duration("coast", cfg)
    out_period = period_from_rate(cfg.controller.rate)
    mocap_rng, wheel_rng = sensor_rngs(cfg.seed)
    mocap = MotionCapture(cfg.sensors, mocap_rng)
    encoder = WheelEncoderSensor(cfg.sensors, wheel_rng)
    plant_period = math.gcd(out_period, mocap.period_ns)
    plant = Plant.from_config(cfg, floor, plant_period)
    duration_ns = seconds_to_ns(duration)
    n = duration_ns // out_period + 1
    recorder = Recorder(out_period, n, plant.platform.n_thrusters)

    ex = Executor()
    for node in (mocap, encoder, recorder, plant):
        ex.add(node)
    ex.reset(0)
    ex.run(duration_ns + 1)

    result = recorder.result()
    result.x_ref[:] = ballistic_reference(np.array(cfg.scenario.initial_state), result.t)
    result.meta.update(scenario="coast", seed=cfg.seed, mocap_dropped=mocap.dropped)
    metrics = compute_metrics(
        result,
        duration_s=duration,
        valve_open_s=plant.stats.valve_open_s,
        impulse_Ns=plant.stats.impulse_Ns,
        wheel_saturated_s=plant.stats.wheel_saturated_s,
        wall_time_s=time.perf_counter() - wall0,
        plan_time_s=0.0,
    )
    return RunOutcome(result, metrics)


def check_start_on_floor(cfg: Config) -> None:
    """A start outside the usable floor is a bad input."""
    from flatfloor.errors import ConfigError

    x0 = cfg.scenario.initial_state
    half = np.array(cfg.floor.area) / 2 - Platform.from_config(cfg.platform).radius
    if abs(x0[0]) > half[0] or abs(x0[1]) > half[1]:
        raise ConfigError(
            f"scenario.initial_state: ({x0[0]}, {x0[1]}) puts the platform outside the "
            f"{cfg.floor.area[0]} × {cfg.floor.area[1]} m floor"
        )


def run_scenario(name: str, cfg: Config, floor: FloorMap | None = None) -> RunOutcome:
    """Run a scenario by name (``floor`` defaults to the one ``cfg.floor`` names)."""
    from flatfloor.sim.floor import load_floor

    check_start_on_floor(cfg)
    floor = load_floor(cfg.floor) if floor is None else floor
    if name == "coast":
        return run_coast(cfg, floor)
    raise ValueError(f"unknown scenario {name!r}")
