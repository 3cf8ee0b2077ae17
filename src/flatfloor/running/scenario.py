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
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from flatfloor.analysis.metrics import MetricsAccumulator
from flatfloor.analysis.result import SimResult
from flatfloor.config import Config
from flatfloor.model.platform import Platform
from flatfloor.runtime.node import Executor, period_from_rate, seconds_to_ns

if TYPE_CHECKING:
    from flatfloor.analysis.recorder import RunStream
    from flatfloor.control.allocation import Allocator
    from flatfloor.control.roles import RoleClasses
    from flatfloor.control.trajectory import Trajectory
    from flatfloor.runtime.node import Node
    from flatfloor.sim.floor import FloorMap
    from flatfloor.sim.plant import PlantStats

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
    laps: int = 1  # a closed plan repeated

    @property
    def planned_duration(self) -> float:
        return self.laps * sum(self.segment_durations) + self.hold_s


def mission(name: str, cfg: Config) -> Mission:
    """The waypoints of a tracking scenario."""
    from flatfloor.control.waypoints import circle_states

    sc = cfg.scenario
    if name in ("circle", "semicircle"):
        period = sc.states * sc.segment_duration
        states = circle_states(sc.center, sc.radius, sc.states, period)
        if name == "circle":
            return Mission(states, [sc.segment_duration] * sc.states, True, 0.0, sc.laps)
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


def run_events(*nodes: object, gap_s: float = 1.0) -> list[dict[str, object]]:
    """Everything the nodes logged during the run (faults, saturation, …), in time order.

    Repeats of one event from one source less than ``gap_s`` apart are merged into one entry
    with ``count`` and ``until`` [s]."""
    raw: list[dict[str, object]] = []
    for node in nodes:
        raw.extend(getattr(node, "events", []))
    raw.sort(key=lambda e: float(e["t"]))  # type: ignore[arg-type]
    merged: list[dict[str, object]] = []
    last: dict[tuple[object, object], dict[str, object]] = {}
    for e in raw:
        key = (e["source"], e["event"])
        prev = last.get(key)
        t = float(e["t"])  # type: ignore[arg-type]
        if prev is not None and t - float(prev["until"]) <= gap_s:  # type: ignore[arg-type]
            prev["count"] = int(prev["count"]) + 1  # type: ignore[call-overload]
            prev["until"] = t
            continue
        entry = {**e, "count": 1, "until": t}
        merged.append(entry)
        last[key] = entry
    return merged


TickHook = Callable[[int, Executor], None]
"""``on_tick(t_ns, executor)`` of a run: called once after the executor's reset (``t_ns`` = the
start) and after every tick (``t_ns`` = the time of the tick that ran), when the executor's
topics hold that tick's messages. It only observes (logging, live view, progress)."""


def _run(ex: Executor, until_ns: int, stop: Callable[[], bool],
         on_tick: TickHook | None) -> None:
    if on_tick is None:
        ex.run(until_ns, stop=stop)
        return
    on_tick(ex.t_ns, ex)
    base = ex.base_period_ns
    ex.run(until_ns, lambda t: on_tick(t - base, ex), stop=stop)


def run_coast(cfg: Config, floor: FloorMap, on_tick: TickHook | None = None,
              stream: RunStream | None = None) -> RunOutcome:
    """Run the ``coast`` scenario in one process, lock-step (``on_tick``: see
    :data:`TickHook`; ``stream``: where the samples go, see :func:`run_stream`)."""
    from flatfloor.analysis.recorder import Recorder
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
    stream = stream if stream is not None else run_stream("coast", cfg)
    recorder = Recorder(out_period, n, plant.platform.n_thrusters, stream=stream)

    ex = Executor()
    for node in (mocap, encoder, recorder, plant):
        ex.add(node)
    ex.reset(0)
    _run(ex, duration_ns + 1, lambda: plant.left_floor, on_tick)

    result = recorder.result()
    result.meta.update(
        scenario="coast", seed=cfg.seed, mocap_dropped=mocap.dropped,
        events=run_events(plant, mocap),
    )
    metrics = stream.metrics.metrics(
        duration_s=min(duration, stream.metrics.t_last),
        valve_open_s=plant.stats.valve_open_s,
        impulse_Ns=plant.stats.impulse_Ns,
        wheel_saturated_s=plant.stats.wheel_saturated_s,
        wall_time_s=time.perf_counter() - wall0,
        plan_time_s=0.0,
    )
    return RunOutcome(result, metrics)


def run_stream(name: str, cfg: Config, **kwargs: Any) -> RunStream:
    """The :class:`~flatfloor.analysis.recorder.RunStream` of a scenario: its metrics' time
    span and (``coast``) its reference; ``kwargs`` as ``RunStream`` takes them (``keep``,
    ``timeseries``, ``consumers``). By default every sample is kept in memory."""
    from flatfloor.analysis.recorder import RunStream

    if name == "coast":
        x0 = np.array(cfg.scenario.initial_state, dtype=float)
        return RunStream(scenario_duration(name, cfg),
                         reference=lambda t: ballistic_reference(x0, t), **kwargs)
    return RunStream(metrics_span(scenario_duration(name, cfg), mission(name, cfg)), **kwargs)


def plan_mission(m: Mission, cfg: Config) -> tuple[Trajectory, float]:
    """Plan the mission's trajectory (one lap of a closed one); return it and the planning
    wall time [s]."""
    from flatfloor.control.planner import Planner
    from flatfloor.control.trajectory import Trajectory

    model = cfg.platform.to_platform()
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


TRACKING_NODES = (
    "mocap", "wheel_encoder", "observer", "planner", "controller", "modulator", "recorder",
    "plant",
)
"""The nodes of a tracking run, in the order they step within a tick (the paper's Figure 3:
sensors → observer → controller → modulator, the recorder, then the plant)."""


@dataclass(frozen=True)
class TrackingSetup:
    """What every node of a tracking run is built from (the same in every runtime).

    Attributes
    ----------
    name : the scenario
    cfg : the run's configuration
    mission : what the planner is asked for
    duration_s : the run length [s]
    period_ns : the controller period [ns] (observer, controller, modulator, recorder)
    plant_period_ns : the plant's period [ns]: the finest of the controller's and the motion
        capture's
    model : the controller's platform model
    roles : the implementation of each role (``controller.type`` …)
    """

    name: str
    cfg: Config
    mission: Mission
    duration_s: float
    period_ns: int
    plant_period_ns: int
    model: Platform
    roles: RoleClasses

    @property
    def duration_ns(self) -> int:
        return seconds_to_ns(self.duration_s)

    @property
    def period_s(self) -> float:
        return self.period_ns / 1e9

    @property
    def metrics_duration_s(self) -> float:
        """The span the tracking errors are taken over: the run, at most the plan."""
        return metrics_span(self.duration_s, self.mission)


def metrics_span(duration_s: float, m: Mission) -> float:
    """The span [s] a tracking run's errors are taken over: the run, at most the plan."""
    return min(duration_s, m.planned_duration)


def tracking_setup(name: str, cfg: Config, check_roles: bool = True) -> TrackingSetup:
    """Gather what the nodes of a tracking run are built from. With ``check_roles`` the
    implementation of every role is resolved and checked now (a one-line
    :class:`~flatfloor.errors.ConfigError` if one does not fit); otherwise each when its node
    is built (a process of the Zenoh runtime imports only its own)."""
    from flatfloor.control.roles import resolve_roles

    roles = resolve_roles(cfg, check=check_roles)
    period = period_from_rate(cfg.controller.rate)
    return TrackingSetup(
        name=name,
        cfg=cfg,
        mission=mission(name, cfg),
        duration_s=scenario_duration(name, cfg),
        period_ns=period,
        plant_period_ns=math.gcd(period, period_from_rate(cfg.sensors.rate)),
        model=cfg.platform.to_platform(),
        roles=roles,
    )


def build_tracking_nodes(
    setup: TrackingSetup,
    *,
    trajectory: Trajectory | None = None,
    floor: FloorMap | None = None,
    only: tuple[str, ...] = TRACKING_NODES,
    stream: RunStream | None = None,
) -> dict[str, Node]:
    """Build the nodes of a tracking run (all of them, or those named in ``only``), in the
    order of :data:`TRACKING_NODES`.

    Both runtimes build their nodes here: the in-process one all of them, each process of the
    Zenoh runtime its own. ``trajectory`` (the plan) is needed by the planner, the observer
    (its initial estimate) and the plant (its start); ``floor`` by the plant; ``stream``
    (where the recorder's samples go; default: all kept in memory) by the recorder.
    """
    from flatfloor.analysis.recorder import ALL_PORTS, Recorder
    from flatfloor.control.allocation import allocator_for
    from flatfloor.control.nodes import ControllerNode, ModulatorNode, ObserverNode, PlannerNode
    from flatfloor.sim.plant import Plant
    from flatfloor.sim.sensors import MotionCapture, WheelEncoderSensor, sensor_rngs

    unknown = set(only) - set(TRACKING_NODES)
    if unknown:
        raise ValueError(f"no tracking node named {sorted(unknown)[0]!r}")
    cfg, model, roles = setup.cfg, setup.model, setup.roles
    period, h = setup.period_ns, setup.period_s

    def start() -> np.ndarray:
        if trajectory is None:
            raise ValueError("the planner, the observer and the plant need the trajectory")
        return trajectory.x[0].copy()

    nodes: dict[str, Node] = {}
    mocap_rng, wheel_rng = sensor_rngs(cfg.seed)
    for name in TRACKING_NODES:
        if name not in only:
            continue
        if name == "mocap":
            nodes[name] = MotionCapture(cfg.sensors, mocap_rng)
        elif name == "wheel_encoder":
            nodes[name] = WheelEncoderSensor(cfg.sensors, wheel_rng)
        elif name == "observer":
            observer = roles.make_observer(model, h, cfg.sensors, cfg.observer)
            nodes[name] = ObserverNode(observer, model, start(), period)
        elif name == "planner":
            assert trajectory is not None, "the planner node needs the trajectory"
            nodes[name] = PlannerNode(trajectory, period, setup.mission.laps)
        elif name == "controller":
            nodes[name] = ControllerNode(
                lambda tr: roles.make_controller(tr, model, cfg.controller, h), period
            )
        elif name == "modulator":
            nodes[name] = ModulatorNode(
                roles.make_modulator(model.forces, h, cfg.modulator),
                _allocation(allocator_for(model)), model, period,
            )
        elif name == "recorder":
            nodes[name] = Recorder(
                period, setup.duration_ns // period + 1, model.n_thrusters, tuple(ALL_PORTS),
                stream=stream,
            )
        elif name == "plant":
            if floor is None:
                raise ValueError("the plant needs the floor")
            plant = Plant.from_config(cfg, floor, setup.plant_period_ns)
            plant.x0 = start()
            nodes[name] = plant
    return nodes


def _allocation(allocator: Allocator) -> Callable[[np.ndarray], np.ndarray]:
    return lambda u: allocator.solve(u).u


def tracking_outcome(
    setup: TrackingSetup,
    result: SimResult,
    plant_stats: PlantStats,
    *,
    wall_time_s: float,
    plan_time_s: float,
    trajectory: Trajectory | None,
    accumulated: MetricsAccumulator | None = None,
    **meta: Any,
) -> RunOutcome:
    """The outcome of a tracking run (whole or cut short) from what its nodes recorded
    (``accumulated``: the metrics accumulated as the run went; default: from ``result``,
    which must then hold every sample)."""
    result.meta.update(scenario=setup.name, seed=setup.cfg.seed, **meta)
    if accumulated is None:
        accumulated = MetricsAccumulator(setup.metrics_duration_s)
        accumulated.add(result)
    duration = (min(setup.metrics_duration_s, accumulated.t_last)
                if accumulated.n_samples else 0.0)
    metrics = accumulated.metrics(
        duration_s=duration,
        valve_open_s=plant_stats.valve_open_s,
        impulse_Ns=plant_stats.impulse_Ns,
        wheel_saturated_s=plant_stats.wheel_saturated_s,
        wall_time_s=wall_time_s,
        plan_time_s=plan_time_s,
    )
    result.meta["trajectory"] = trajectory
    return RunOutcome(result, metrics)


def run_tracking(
    name: str, cfg: Config, floor: FloorMap, on_tick: TickHook | None = None,
    stream: RunStream | None = None,
) -> RunOutcome:
    """Plan and track a scenario in one process, lock-step (``on_tick``: see
    :data:`TickHook`; ``stream``: where the samples go, see :func:`run_stream`)."""
    from flatfloor.analysis.recorder import Recorder
    from flatfloor.sim.plant import Plant
    from flatfloor.sim.sensors import MotionCapture

    wall0 = time.perf_counter()
    setup = tracking_setup(name, cfg)
    traj, plan_time = plan_mission(setup.mission, cfg)
    stream = stream if stream is not None else run_stream(name, cfg)
    nodes = build_tracking_nodes(setup, trajectory=traj, floor=floor, stream=stream)
    plant, mocap, recorder = nodes["plant"], nodes["mocap"], nodes["recorder"]
    assert isinstance(plant, Plant) and isinstance(mocap, MotionCapture)
    assert isinstance(recorder, Recorder)

    ex = Executor()
    for node in nodes.values():
        ex.add(node)
    ex.reset(0)
    _run(ex, setup.duration_ns + 1, lambda: plant.left_floor, on_tick)

    return tracking_outcome(
        setup, recorder.result(), plant.stats,
        wall_time_s=time.perf_counter() - wall0, plan_time_s=plan_time, trajectory=traj,
        accumulated=stream.metrics, mocap_dropped=mocap.dropped,
        events=run_events(plant, mocap, nodes["observer"]),
    )


def check_start_on_floor(cfg: Config) -> None:
    """A start outside the usable floor is a bad input."""
    from flatfloor.errors import ConfigError

    x0 = cfg.scenario.initial_state
    half = np.array(cfg.floor.area) / 2 - cfg.platform.to_platform().radius
    if abs(x0[0]) > half[0] or abs(x0[1]) > half[1]:
        raise ConfigError(
            f"scenario.initial_state: ({x0[0]}, {x0[1]}) puts the platform outside the "
            f"{cfg.floor.area[0]} × {cfg.floor.area[1]} m floor"
        )


def run_scenario(
    name: str, cfg: Config, floor: FloorMap | None = None, on_tick: TickHook | None = None,
    stream: RunStream | None = None,
) -> RunOutcome:
    """Run a scenario by name (``floor`` defaults to the one ``cfg.floor`` names;
    ``on_tick``: see :data:`TickHook`; ``stream``: where the samples go, see
    :func:`run_stream` — a multi-process run keeps every sample and ignores it)."""
    from flatfloor.sim.floor import load_floor

    check_start_on_floor(cfg)
    if cfg.sim.runtime.type == "zenoh":  # one process per node (the simulator loads the floor)
        from flatfloor.running.zenoh import run_zenoh

        return run_zenoh(name, cfg, on_tick=on_tick)
    floor = load_floor(cfg.floor) if floor is None else floor
    if name == "coast":
        return run_coast(cfg, floor, on_tick, stream)
    return run_tracking(name, cfg, floor, on_tick, stream)
