"""The nodes of a run, built from its :class:`~flatfloor.running.description.RunDescription`.

:data:`NODES` is the one table of what a run is made of, in the order the nodes step within a
tick (the paper's Figure 3: sensors → observer → controller → modulator, the recorder, then
the plant). Every runtime builds its nodes here: the in-process one all of them, each process
of the Zenoh runtime its own. A free-motion scenario has no tracker: its run is the sensors,
the recorder and the plant.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flatfloor.analysis.recorder import ALL_PORTS, Recorder, RunStream
from flatfloor.control.allocation import Allocator, allocator_for
from flatfloor.control.nodes import ControllerNode, ModulatorNode, ObserverNode, PlannerNode
from flatfloor.control.roles import RoleClasses
from flatfloor.control.trajectory import Trajectory
from flatfloor.running.description import RunDescription
from flatfloor.runtime.node import Node, Port
from flatfloor.sim.floor import FloorMap
from flatfloor.sim.plant import Plant
from flatfloor.sim.registry import SensorSpec, sensors
from flatfloor.sim.sensors import sensor_rngs


@dataclass
class BuildContext:
    """What the node factories take: the description and what exists only at run time.

    ``trajectory`` (the plan) is needed by the planner, the observer (its initial estimate)
    and the plant (its start); ``floor`` by the plant; ``stream`` (where the recorder's
    samples go; default: all kept in memory) by the recorder; ``rngs`` are the sensors'
    generators, one per node that draws (see :attr:`NodeSpec.stream`), from the run's seed."""

    desc: RunDescription
    trajectory: Trajectory | None
    floor: FloorMap | None
    stream: RunStream | None
    rngs: dict[str, np.random.Generator]

    def start(self) -> np.ndarray:
        """The state the run starts in, shape (7,): the plan's first state."""
        if self.trajectory is None:
            raise ValueError("the planner, the observer and the plant need the trajectory")
        return self.trajectory.x[0].copy()

    def roles(self) -> RoleClasses:
        """The tracker's implementations (a tracking run has them)."""
        assert self.desc.roles is not None, "a free-motion run has no tracker"
        return self.desc.roles


def _observer(c: BuildContext) -> Node:
    d = c.desc
    observer = c.roles().make_observer(d.model, d.period_s, d.cfg.sensors, d.cfg.observer)
    extra = {s.name: s.observed for s in NODES if s.observed is not None and s.enabled(d)}
    return ObserverNode(observer, d.model, c.start(), d.period_ns, extra)


def _planner(c: BuildContext) -> Node:
    if c.trajectory is None:
        raise ValueError("the planner node needs the trajectory")
    assert c.desc.mission is not None
    return PlannerNode(c.trajectory, c.desc.period_ns, c.desc.mission.laps)


def _controller(c: BuildContext) -> Node:
    d, roles = c.desc, c.roles()
    return ControllerNode(
        lambda tr: roles.make_controller(tr, d.model, d.cfg.controller, d.period_s),
        d.period_ns)


def _allocation(allocator: Allocator) -> Callable[[np.ndarray], np.ndarray]:
    return lambda u: allocator.solve(u).u


def _modulator(c: BuildContext) -> Node:
    d = c.desc
    return ModulatorNode(
        c.roles().make_modulator(d.model.forces, d.period_s, d.cfg.modulator),
        _allocation(allocator_for(d.model)), d.model, d.period_ns)


def _recorder(c: BuildContext) -> Node:
    d = c.desc
    record = tuple(ALL_PORTS) if d.tracking else ("truth", "mocap", "encoder")
    return Recorder(d.period_ns, d.n_samples, d.model.n_thrusters, record, stream=c.stream)


def _plant(c: BuildContext) -> Node:
    if c.floor is None:
        raise ValueError("the plant needs the floor")
    plant = Plant.from_config(c.desc.cfg, c.floor, c.desc.plant_period_ns)
    if c.desc.tracking:
        plant.x0 = c.start()
    return plant


NodeFactory = Callable[[BuildContext], Node]


def _always(desc: RunDescription) -> bool:
    return True


@dataclass(frozen=True)
class NodeSpec:
    """One kind of node a run may have.

    Attributes
    ----------
    name : the node's name (and its port name at the observer, if ``observed``)
    build : makes the node from the run's :class:`BuildContext`
    tracker : only a tracking run has it (it plays a role of the tracker)
    enabled : whether a run of this description has it (e.g. a sensor its config turns on)
    observed : the port the observer subscribes to (optional input): a measurement for the
        observer's ``measure(name, message)``
    stream : which child of the run's seed (``SeedSequence(seed).spawn``) the node's random
        generator is; each node that draws has its own, fixed, so adding a sensor changes no
        other sensor's numbers
    """

    name: str
    build: NodeFactory
    tracker: bool = False
    enabled: Callable[[RunDescription], bool] = field(default=_always)
    observed: Port | None = None
    stream: int | None = None


def _sensor_node(sensor: SensorSpec) -> NodeSpec:
    return NodeSpec(sensor.name, lambda c: sensor.build(c.desc.cfg, c.rngs[sensor.name]),
                    enabled=lambda d: sensor.enabled(d.cfg), observed=sensor.observed,
                    stream=sensor.stream)


NODES: tuple[NodeSpec, ...] = (
    *(_sensor_node(s) for s in sensors()),
    NodeSpec("observer", _observer, tracker=True),
    NodeSpec("planner", _planner, tracker=True),
    NodeSpec("controller", _controller, tracker=True),
    NodeSpec("modulator", _modulator, tracker=True),
    NodeSpec("recorder", _recorder),
    NodeSpec("plant", _plant),
)
"""What a run is made of, in stepping order: the sensors (:func:`flatfloor.sim.registry.sensors`),
the tracker, the recorder, the plant (which steps last: it advances the truth with the
tick's commands)."""


def node_names(desc: RunDescription) -> tuple[str, ...]:
    """The nodes of a run of ``desc``, in stepping order."""
    return tuple(s.name for s in NODES
                 if (desc.tracking or not s.tracker) and s.enabled(desc))


def simulator_node_names(desc: RunDescription) -> tuple[str, ...]:
    """The nodes of the Zenoh runtime's simulator process: all but the tracker's (the truth,
    the sensors and what records them)."""
    tracker = {s.name for s in NODES if s.tracker}
    return tuple(n for n in node_names(desc) if n not in tracker)


def build_nodes(
    desc: RunDescription,
    *,
    trajectory: Trajectory | None = None,
    floor: FloorMap | None = None,
    only: tuple[str, ...] | None = None,
    stream: RunStream | None = None,
) -> dict[str, Node]:
    """Build the nodes of a run (all of them, or those named in ``only``), in stepping order
    (see :class:`BuildContext` for what each needs)."""
    names = node_names(desc)
    if only is not None:
        unknown = set(only) - set(names)
        if unknown:
            raise ValueError(f"no node named {sorted(unknown)[0]!r} in a {desc.name} run")
        names = tuple(n for n in names if n in only)
    streams = {s.name: s.stream for s in NODES if s.stream is not None}
    rngs = sensor_rngs(desc.cfg.seed, max(streams.values()) + 1)
    ctx = BuildContext(desc, trajectory, floor, stream,
                       {name: rngs[k] for name, k in streams.items()})
    build = {s.name: s.build for s in NODES}
    return {name: build[name](ctx) for name in names}
