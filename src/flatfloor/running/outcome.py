"""A finished run: what its nodes recorded, its metrics and its events."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from flatfloor.analysis.effort import EffortModel
from flatfloor.analysis.figures import FigureLabel
from flatfloor.analysis.metrics import MetricsAccumulator
from flatfloor.analysis.recorder import RunStream
from flatfloor.analysis.result import SimResult
from flatfloor.control.trajectory import Trajectory
from flatfloor.errors import RunFault
from flatfloor.running.description import RunDescription
from flatfloor.sim.floor import FloorMap
from flatfloor.sim.plant import ActuatorTotals


@dataclass
class RunOutcome:
    """A finished run: the recorded result (``result.meta`` holds the scenario, the seed, the
    events, the trajectory) and the metrics (the keys of ``metrics.json``)."""

    result: SimResult
    metrics: dict[str, Any]


class NodeFailure(RunFault):
    """A run cut short by one of its nodes: it died, stopped answering, raised or published
    what it must not (or the run was interrupted). The message names the node and the time;
    ``outcome`` is what was recorded up to then (None if nothing)."""

    exit_status = 1

    def __init__(self, message: str, outcome: RunOutcome | None = None, status: int = 1) -> None:
        super().__init__(message)
        self.outcome = outcome
        self.exit_status = status


def effort_model(desc: RunDescription, floor: FloorMap | None = None) -> EffortModel | None:
    """The least-thrust model of a tracking run's ``impulse_lower_bound_Ns`` (None for free
    motion); ``floor``: the run's floor map if it is loaded already."""
    return EffortModel.from_config(desc.cfg, floor) if desc.tracking else None


def run_stream(desc: RunDescription, floor: FloorMap | None = None, **kwargs: Any
               ) -> RunStream:
    """The :class:`~flatfloor.analysis.recorder.RunStream` of a run: its metrics' time span,
    (free motion) its reference and (tracking) the least-thrust model on ``floor`` (loaded
    from the config if None); ``kwargs`` as ``RunStream`` takes them (``keep``,
    ``timeseries``, ``consumers``). By default every sample is kept in memory."""
    return RunStream(desc.metrics_span_s, reference=desc.scenario.reference(desc.cfg),
                     bound=effort_model(desc, floor), **kwargs)


def run_events(events: Iterable[dict[str, object]], gap_s: float = 1.0
               ) -> list[dict[str, object]]:
    """The run's events (faults, saturation, …) in time order.

    Repeats of one event from one source less than ``gap_s`` apart are merged into one entry
    with ``count`` and ``until`` [s]."""
    raw = sorted(events, key=lambda e: float(e["t"]))  # type: ignore[arg-type]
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


def run_outcome(
    desc: RunDescription,
    result: SimResult,
    plant_stats: ActuatorTotals,
    *,
    wall_time_s: float,
    plan_time_s: float,
    trajectory: Trajectory | None,
    accumulated: MetricsAccumulator | None = None,
    **meta: Any,
) -> RunOutcome:
    """The outcome of a run (whole or cut short) from what its nodes recorded.

    ``plant_stats`` has the actuators' totals (``impulse_Ns``, ``valve_open_s``,
    ``wheel_saturated_s``); ``accumulated``: the metrics accumulated as the run went
    (default: from ``result``, which must then hold every sample)."""
    result.meta.update(scenario=desc.name, seed=desc.cfg.seed, **meta)
    result.meta[FigureLabel.META_KEY] = FigureLabel.of_run(desc.name, desc.config_files,
                                                           desc.cfg.seed, desc.model)
    if accumulated is None:
        accumulated = MetricsAccumulator(desc.metrics_span_s, effort_model(desc))
        accumulated.add(result)
    duration = (min(desc.metrics_span_s, accumulated.t_last)
                if accumulated.n_samples else 0.0)
    metrics = accumulated.metrics(
        duration_s=duration,
        valve_open_s=plant_stats.valve_open_s,
        impulse_Ns=plant_stats.impulse_Ns,
        wheel_saturated_s=plant_stats.wheel_saturated_s,
        gas_used_kg=plant_stats.gas_used_kg,
        gas_usable_kg=plant_stats.gas_usable_kg,
        wall_time_s=wall_time_s,
        plan_time_s=plan_time_s,
    )
    if trajectory is not None:
        result.meta["trajectory"] = trajectory
    return RunOutcome(result, metrics)
