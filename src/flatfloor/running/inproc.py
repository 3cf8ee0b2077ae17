"""The in-process runtime: every node of a run in one process, lock-step with the plant."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from flatfloor.analysis.recorder import EventRecorder, Recorder, RunStream, event_topics
from flatfloor.running.description import RunDescription
from flatfloor.running.nodes import build_nodes
from flatfloor.running.outcome import (
    NodeFailure,
    RunOutcome,
    run_events,
    run_outcome,
    run_stream,
)
from flatfloor.running.planning import plan_mission
from flatfloor.runtime.node import Executor, NodeError
from flatfloor.sim.floor import FloorMap
from flatfloor.sim.plant import Plant
from flatfloor.sim.sensors import MotionCapture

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


def run_inproc(desc: RunDescription, floor: FloorMap, on_tick: TickHook | None = None,
               stream: RunStream | None = None) -> RunOutcome:
    """Plan (a tracking run) and run ``desc`` in one process, lock-step, until its end or
    until the platform leaves the floor (``on_tick``: see :data:`TickHook`; ``stream``: where
    the samples go, see :func:`~flatfloor.running.outcome.run_stream`)."""
    wall0 = time.perf_counter()
    traj, plan_time = plan_mission(desc) if desc.tracking else (None, 0.0)
    stream = stream if stream is not None else run_stream(desc, floor)
    nodes = build_nodes(desc, trajectory=traj, floor=floor, stream=stream)
    plant, mocap, recorder = nodes["plant"], nodes["mocap"], nodes["recorder"]
    assert isinstance(plant, Plant) and isinstance(mocap, MotionCapture)
    assert isinstance(recorder, Recorder)

    ex = Executor()
    for node in nodes.values():
        ex.add(node)
    # the events reported on the nodes' ports, collected after every tick
    events = EventRecorder(event_topics(nodes.values()), math.gcd(
        *(n.period_ns for n in nodes.values())))
    ex.add(events)
    ex.reset(0)

    def outcome() -> RunOutcome:
        return run_outcome(
            desc, recorder.result(), plant.stats,
            wall_time_s=time.perf_counter() - wall0, plan_time_s=plan_time, trajectory=traj,
            accumulated=stream.metrics, mocap_dropped=mocap.dropped,
            events=run_events(events.entries),
        )

    try:
        _run(ex, desc.duration_ns + 1, lambda: plant.left_floor, on_tick)
    except NodeError as e:  # a module's fault: what ran up to the tick before is kept
        raise NodeFailure(str(e), outcome()) from e
    return outcome()
