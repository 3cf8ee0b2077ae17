"""A node that records the run at a fixed rate, block by block, into a :class:`RunStream`.

The recorder fills a block of :data:`BLOCK_SAMPLES` samples and hands each full block to its
stream, which accumulates the metrics, keeps what figures and the report need (all samples,
or a bounded thinning of them for long runs), writes ``timeseries.csv`` as it goes and passes
the block to any other consumer. Memory therefore does not grow with the length of a run
when the stream is bounded.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flatfloor.analysis.metrics import MetricsAccumulator
from flatfloor.analysis.result import ResultKeeper, SimResult
from flatfloor.model.platform import NX
from flatfloor.runtime.messages import (
    Message,
    MocapPose,
    PlatformState,
    ReferenceState,
    StateEstimate,
    ThrusterCommand,
    WheelCommand,
    WheelEncoder,
)
from flatfloor.runtime.node import NS_PER_S, Node, Port

ALL_PORTS: dict[str, Port] = {
    "truth": Port("/truth/state", PlatformState),
    "mocap": Port("/mocap/pose", MocapPose),
    "encoder": Port("/wheel/encoder", WheelEncoder),
    "estimate": Port("/observer/estimate", StateEstimate),
    "reference": Port("/controller/reference", ReferenceState),
    "thrusters": Port("/cmd/thrusters", ThrusterCommand),
    "wheel": Port("/cmd/wheel", WheelCommand),
}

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
    timeseries : write ``timeseries.csv`` there as the run goes (renamed into place by
        :meth:`close`)
    reference : fills the reference of samples that have none (``coast``: the motion a
        flat floor would give)
    consumers : called with every block after the above (e.g. the log's reference)
    """

    def __init__(
        self,
        t_end: float | None = None,
        *,
        keep: int | None = None,
        timeseries: Path | None = None,
        reference: ReferenceFn | None = None,
        consumers: Sequence[Callable[[SimResult], Any]] = (),
    ) -> None:
        self.metrics = MetricsAccumulator(t_end)
        self.keeper = ResultKeeper(keep)
        self.timeseries_path = timeseries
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
        if self.timeseries_path is not None:
            if self._writer is None:
                from flatfloor.io.outputs import TimeseriesWriter

                self._writer = TimeseriesWriter(self.timeseries_path, block.n_thrusters)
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
        m = self._block
        nan = np.full
        self._t = np.zeros(m)
        self._x = nan((m, NX), np.nan)
        self._ref = nan((m, NX), np.nan)
        self._est = nan((m, NX), np.nan)
        self._meas = nan((m, 7), np.nan)
        self._u = np.zeros((m, 1 + self.n_thrusters))
        self._k = 0  # samples in the block
        self._n = 0  # samples recorded
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        if self._n >= self.n_samples:
            return {}
        k = self._k
        self._t[k] = t_ns / NS_PER_S
        m = inputs.get("truth")
        if isinstance(m, PlatformState):
            self._x[k] = m.x
        m = inputs.get("reference")
        if isinstance(m, ReferenceState):
            self._ref[k] = m.x
        m = inputs.get("estimate")
        if isinstance(m, StateEstimate):
            self._est[k] = m.x
        m = inputs.get("mocap")
        if isinstance(m, MocapPose):
            self._meas[k, :6] = m.as_vector()
        m = inputs.get("encoder")
        if isinstance(m, WheelEncoder):
            self._meas[k, 6] = m.speed
        m = inputs.get("thrusters")
        if isinstance(m, ThrusterCommand):
            self._u[k, 1:] = m.on
        m = inputs.get("wheel")
        if isinstance(m, WheelCommand):
            self._u[k, 0] = m.torque
        self._k = k + 1
        self._n += 1
        if self._k == self._block:
            self.flush()
        return {}

    def flush(self) -> None:
        """Hand the samples of the unfinished block to the stream."""
        k = self._k
        if k == 0:
            return
        self.stream.add(SimResult(
            t=self._t[:k].copy(), x=self._x[:k].copy(), x_ref=self._ref[:k].copy(),
            x_est=self._est[:k].copy(), y=self._meas[:k].copy(), u=self._u[:k].copy(),
        ))
        self._x[:k] = np.nan
        self._ref[:k] = np.nan
        self._est[:k] = np.nan
        self._meas[:k] = np.nan
        self._u[:k] = 0.0
        self._k = 0

    def result(self) -> SimResult:
        """What was recorded so far, as the stream keeps it."""
        self.flush()
        return self.stream.result()
