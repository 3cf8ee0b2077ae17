"""Scenarios: what a run sets up, runs and measures (DESIGN §5).

``circle``, ``semicircle`` and ``line`` plan a trajectory through the scenario's states and
track it with the configured observer, controller and modulator, in lock-step with the plant:
plant → sensors → observer → controller → modulator → plant, the planner feeding the
controller.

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
    from flatfloor.control.trajectory import Trajectory
    from flatfloor.sim.floor import FloorMap

SCENARIOS = ("circle", "line", "semicircle", "coast")
COAST_DURATION_S = 60.0


@dataclass
class RunOutcome:
    """A finished run: the recorded result and its metrics."""

    result: SimResult
    metrics: dict[str, Any]


@dataclass
class Mission:
    """What a tracking scenario asks of the planner."""

    states: np.ndarray  # (M, 7) waypoints, the first is the start
    segment_durations: list[float]
    closed: bool  # plan back to the first state
    hold_s: float  # rest at the end this long (part of the reference)

    @property
    def planned_duration(self) -> float:
        return sum(self.segment_durations) + self.hold_s


def mission(name: str, cfg: Config) -> Mission:
    """The waypoints of a tracking scenario."""
    from flatfloor.control.waypoints import circle_states

    sc = cfg.scenario
    if name in ("circle", "semicircle"):
        period = sc.states * sc.segment_duration
        states = circle_states(sc.center, sc.radius, sc.states, period)
        if name == "circle":
            return Mission(states, [sc.segment_duration] * sc.states, True, 0.0)
        half = sc.states // 2
        return Mission(states[: half + 1], [sc.segment_duration] * half, False, 0.0)
    if name == "line":
        a = np.array([*sc.line_from, 0, 0, 0, 0, 0], dtype=float)
        b = np.array([*sc.line_to, 0, 0, 0, 0, 0], dtype=float)
        return Mission(np.stack([a, b]), [sc.line_duration], False, sc.hold)
    raise ValueError(f"{name} is not a tracking scenario")


def scenario_duration(name: str, cfg: Config) -> float:
    """The run length [s]: ``scenario.duration`` or the scenario's planned duration."""
    d = cfg.scenario.duration
    if d is not None:
        return float(d)
    return COAST_DURATION_S if name == "coast" else mission(name, cfg).planned_duration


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


def plan_mission(m: Mission, cfg: Config) -> tuple[Trajectory, float]:
    """Plan the mission's trajectory; return it and the planning wall time [s]."""
    from flatfloor.control.planner import Planner
    from flatfloor.control.trajectory import Trajectory

    model = Platform.from_config(cfg.platform)
    planner = Planner(model, cfg.planner, cfg.floor.area)
    t0 = time.perf_counter()
    if len(m.states) == 2 and not m.closed:
        traj = planner.plan(m.states[0], m.states[1], m.segment_durations[0]).trajectory
    else:
        traj = planner.plan_waypoints(m.states, m.segment_durations, closed=m.closed).trajectory
    plan_time = time.perf_counter() - t0
    if m.hold_s > 0:
        end = traj.x[-1].copy()
        end[3:6] = 0.0
        t = traj.tf + np.array([0.0, m.hold_s])
        x = np.stack([end, end])
        u = np.zeros((2, model.nu))
        hold = Trajectory.from_knots(t, x, u, model)
        traj = Trajectory.concatenate([traj, hold])
    return traj, plan_time


def run_tracking(name: str, cfg: Config, floor: FloorMap) -> RunOutcome:
    """Plan and track a scenario in one process, lock-step."""
    from flatfloor.control.allocation import allocator_for
    from flatfloor.control.modulators import make_modulator
    from flatfloor.control.nodes import ControllerNode, ModulatorNode, ObserverNode, PlannerNode
    from flatfloor.control.observer import KalmanFilter
    from flatfloor.control.tvlqr import tvlqr
    from flatfloor.runtime.recorder import ALL_PORTS, Recorder
    from flatfloor.sim.plant import Plant
    from flatfloor.sim.sensors import MotionCapture, WheelEncoderSensor, sensor_rngs

    wall0 = time.perf_counter()
    m = mission(name, cfg)
    traj, plan_time = plan_mission(m, cfg)
    duration = scenario_duration(name, cfg)
    model = Platform.from_config(cfg.platform)
    period = period_from_rate(cfg.controller.rate)
    h = period / 1e9

    mocap_rng, wheel_rng = sensor_rngs(cfg.seed)
    mocap = MotionCapture(cfg.sensors, mocap_rng)
    encoder = WheelEncoderSensor(cfg.sensors, wheel_rng)
    x_start = traj.x[0].copy()
    observer = ObserverNode(
        KalmanFilter(model, h, cfg.sensors, cfg.observer), model, x_start, period
    )
    planner = PlannerNode(traj, period)
    controller = ControllerNode(lambda tr: tvlqr(tr, model, cfg.controller, h), period)
    allocator = allocator_for(model)
    modulator = ModulatorNode(
        make_modulator(cfg.modulator, model.forces, h), lambda u: allocator.solve(u).u, model,
        period,
    )
    duration_ns = seconds_to_ns(duration)
    recorder = Recorder(period, duration_ns // period + 1, model.n_thrusters, tuple(ALL_PORTS))
    plant = Plant.from_config(cfg, floor, math.gcd(period, mocap.period_ns))
    plant.x0 = x_start

    ex = Executor()
    for node in (mocap, encoder, observer, planner, controller, modulator, recorder, plant):
        ex.add(node)
    ex.reset(0)
    ex.run(duration_ns + 1)

    result = recorder.result()
    result.meta.update(scenario=name, seed=cfg.seed, mocap_dropped=mocap.dropped)
    metrics = compute_metrics(
        result,
        duration_s=min(duration, m.planned_duration),
        valve_open_s=plant.stats.valve_open_s,
        impulse_Ns=plant.stats.impulse_Ns,
        wheel_saturated_s=plant.stats.wheel_saturated_s,
        wall_time_s=time.perf_counter() - wall0,
        plan_time_s=plan_time,
    )
    result.meta["trajectory"] = traj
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
    return run_tracking(name, cfg, floor)
