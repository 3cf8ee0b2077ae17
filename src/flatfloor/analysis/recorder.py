"""A node that records the run at a fixed rate, block by block, into a :class:`RunStream`.

The recorder fills a block of :data:`BLOCK_SAMPLES` samples and hands each full block to its
stream, which accumulates the metrics, keeps what figures and the report need (all samples,
or a bounded thinning of them for long runs), writes ``timeseries.csv`` as it goes and passes
the block to any other consumer. Memory therefore does not grow with the length of a run
when the stream is bounded.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flatfloor.analysis.effort import EffortModel
from flatfloor.analysis.metrics import MetricsAccumulator
from flatfloor.analysis.result import ResultKeeper, SimResult
from flatfloor.messages.registry import spec_of
from flatfloor.messages.types import (
    Message,
    MocapPose,
    NodeEvents,
    PlatformState,
    ReferenceState,
    StateEstimate,
    ThrusterCommand,
    WheelCommand,
    WheelEncoder,
)
from flatfloor.model.platform import NX
from flatfloor.runtime.node import NS_PER_S, Node, Port

RECORDED: dict[str, type[Message]] = {
    "truth": PlatformState,
    "mocap": MocapPose,
    "encoder": WheelEncoder,
    "estimate": StateEstimate,
    "reference": ReferenceState,
    "thrusters": ThrusterCommand,
    "wheel": WheelCommand,
}
"""What the recorder can record: port name → the message class (on its default topic)."""

ALL_PORTS: dict[str, Port] = {
    name: Port(spec_of(cls).topic, cls) for name, cls in RECORDED.items()
}
"""The recorder's ports: each message of :data:`RECORDED` on its default topic."""

_NAN7 = [math.nan] * 7


def _row(a: Any) -> list[float]:
    """A message's small array as a row of Python floats (the values numpy would store)."""
    return a.tolist() if isinstance(a, np.ndarray) and a.dtype == np.float64 else (
        np.asarray(a, dtype=float).ravel().tolist())


BLOCK_SAMPLES = 1024
"""Samples the recorder collects before handing them to its stream."""

KEEP_SAMPLES = 16384
"""Samples a bounded stream keeps for figures and the report (27 min at 10 Hz; a longer run
is thinned, see :class:`ResultKeeper`)."""

ReferenceFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]
"""Times [s], shape (k,) → reference states, shape (k, 7)."""


class RunStream:
    """Where a run's samples go, block by block.

    Parameters
    ----------
    t_end : the metrics' errors count samples with t ≤ t_end [s] (None: all)
    keep : samples kept for :meth:`result` — None: all of them (the whole run in memory);
        a number: at most that many (see :class:`ResultKeeper`)
    timeseries : makes the writer of ``timeseries.csv`` from the number of thrusters at the
        first block (e.g. :class:`flatfloor.io.outputs.TimeseriesWriter`): it takes every
        block with ``add``, and ``close`` (complete) or ``abort`` (dropped) at the end
    reference : fills the reference of samples that have none (``coast``: the motion a
        flat floor would give)
    consumers : called with every block after the above (e.g. the log's reference)
    bound : the least-thrust model of ``impulse_lower_bound_Ns`` (see
        :class:`~flatfloor.analysis.metrics.MetricsAccumulator`); None: no bound
    """

    def __init__(
        self,
        t_end: float | None = None,
        *,
        keep: int | None = None,
        timeseries: Callable[[int], Any] | None = None,
        reference: ReferenceFn | None = None,
        consumers: Sequence[Callable[[SimResult], Any]] = (),
        bound: EffortModel | None = None,
    ) -> None:
        self.metrics = MetricsAccumulator(t_end, bound)
        self.keeper = ResultKeeper(keep)
        self.timeseries = timeseries
        self.reference = reference
        self.consumers = list(consumers)
        self._writer: Any = None
        self.n_thrusters: int | None = None

    def add(self, block: SimResult) -> None:
        """Take the next block of samples."""
        if self.reference is not None and len(block.t):
            missing = ~np.isfinite(block.x_ref[:, 0])
            if missing.any():
                block.x_ref[missing] = self.reference(block.t[missing])
        self.n_thrusters = block.n_thrusters
        self.metrics.add(block)
        self.keeper.add(block)
        if self.timeseries is not None:
            if self._writer is None:
                self._writer = self.timeseries(block.n_thrusters)
            self._writer.add(block)
        for consume in self.consumers:
            consume(block)

    def result(self, meta: dict[str, Any] | None = None) -> SimResult:
        """The kept samples: the whole run, or its thinning (one kept sample per
        ``keeper.stride``)."""
        return self.keeper.result(meta)

    def close(self) -> None:
        """Finish ``timeseries.csv`` (renamed into place)."""
        if self._writer is not None:
            self._writer.close()

    def abort(self) -> None:
        """Drop the unfinished ``timeseries.csv``."""
        if self._writer is not None:
            self._writer.abort()


class Recorder(Node):
    """Samples the latest message of each recorded topic every ``period_ns`` and hands them
    to ``stream`` in blocks.

    Parameters
    ----------
    period_ns : sampling period [ns] (the controller's)
    n_samples : number of samples to record at most
    n_thrusters : thrusters in the commands
    record : which of :data:`ALL_PORTS` to subscribe to; the others stay NaN (or 0 for
        commands)
    stream : where the samples go (default: a :class:`RunStream` keeping all of them)
    """

    name = "recorder"

    def __init__(
        self,
        period_ns: int,
        n_samples: int,
        n_thrusters: int,
        record: tuple[str, ...] = ("truth", "mocap", "encoder"),
        stream: RunStream | None = None,
    ) -> None:
        self.period_ns = period_ns
        self.inputs = {k: ALL_PORTS[k] for k in record}
        self.outputs = {}
        self.n_samples = n_samples
        self.n_thrusters = n_thrusters
        self.stream = stream if stream is not None else RunStream()
        self._block = min(BLOCK_SAMPLES, max(n_samples, 1))
        self.reset(0)

    def reset(self, t_ns: int) -> dict[str, Message]:
        # the block in progress, as rows of Python floats (one list per recorded port; the
        # ports not recorded stay NaN, or 0 for the commands)
        self._t: list[float] = []
        self._x: list[list[float]] = []
        self._ref: list[list[float]] = []
        self._est: list[list[float]] = []
        self._meas: list[list[float]] = []
        self._u: list[list[float]] = []
        self._n = 0  # samples recorded
        self._valves_closed = [0.0] * self.n_thrusters
        # which rows come from inputs: truth, reference, estimate, measurement, commands
        ports = self.inputs
        self._records = ("truth" in ports, "reference" in ports, "estimate" in ports,
                         "mocap" in ports or "encoder" in ports,
                         "thrusters" in ports or "wheel" in ports)
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        if self._n >= self.n_samples:
            return {}
        self._t.append(t_ns / NS_PER_S)
        truth, reference, estimate, measurement, commands = self._records
        if truth:
            m = inputs.get("truth")
            self._x.append(_row(m.x) if isinstance(m, PlatformState) else _NAN7)
        if reference:
            m = inputs.get("reference")
            self._ref.append(_row(m.x) if isinstance(m, ReferenceState) else _NAN7)
        if estimate:
            m = inputs.get("estimate")
            self._est.append(_row(m.x) if isinstance(m, StateEstimate) else _NAN7)
        if measurement:
            m = inputs.get("mocap")
            row = m.as_list() if isinstance(m, MocapPose) else _NAN7[:6]
            m = inputs.get("encoder")
            row.append(float(m.speed) if isinstance(m, WheelEncoder) else np.nan)
            self._meas.append(row)
        if commands:
            m = inputs.get("wheel")
            row = [float(m.torque) if isinstance(m, WheelCommand) else 0.0]
            m = inputs.get("thrusters")
            row += _row(m.on) if isinstance(m, ThrusterCommand) else self._valves_closed
            self._u.append(row)
        self._n += 1
        if len(self._t) == self._block:
            self.flush()
        return {}

    def flush(self) -> None:
        """Hand the samples of the unfinished block to the stream."""
        k = len(self._t)
        if k == 0:
            return

        def table(rows: list[list[float]], width: int, fill: float) -> NDArray[np.float64]:
            if not rows:
                return np.full((k, width), fill)
            return np.array(rows, dtype=float).reshape(k, width)

        nu = 1 + self.n_thrusters
        self.stream.add(SimResult(
            t=np.array(self._t, dtype=float), x=table(self._x, NX, np.nan),
            x_ref=table(self._ref, NX, np.nan), x_est=table(self._est, NX, np.nan),
            y=table(self._meas, 7, np.nan), u=table(self._u, nu, 0.0),
        ))
        for rows in (self._t, self._x, self._ref, self._est, self._meas, self._u):
            rows.clear()

    def result(self) -> SimResult:
        """What was recorded so far, as the stream keeps it."""
        self.flush()
        return self.stream.result()


class EventRecorder(Node):
    """Collects what the nodes report: subscribes to every ``events`` port of the run (each
    node's :class:`~flatfloor.messages.types.NodeEvents` on ``/NAME/events``) and keeps each
    new message's entries, in the order they arrive.

    Parameters
    ----------
    topics : the event topics to collect (optional inputs: a run without events wires)
    period_ns : how often it looks [ns]: the executor's tick, so it sees every message
    """

    name = "event_recorder"
    outputs: Mapping[str, Port] = {}

    def __init__(self, topics: Sequence[str], period_ns: int) -> None:
        self.period_ns = period_ns
        self.inputs = {f"events{k}": Port(topic, NodeEvents, optional=True)
                       for k, topic in enumerate(topics)}
        self.reset(0)

    def reset(self, t_ns: int) -> dict[str, Message]:
        self.entries: list[dict[str, object]] = []
        self._last: dict[str, Message | None] = dict.fromkeys(self.inputs)
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        for port, msg in inputs.items():
            if isinstance(msg, NodeEvents) and msg is not self._last[port]:
                self._last[port] = msg
                self.entries.extend(msg.entries())
        return {}


def event_topics(nodes: Iterable[Node]) -> list[str]:
    """The topics of the nodes' event ports (outputs carrying ``NodeEvents``), in node
    order."""
    return [p.topic for n in nodes for p in n.outputs.values() if p.type is NodeEvents]
