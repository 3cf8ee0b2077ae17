"""A node that records the run at a fixed rate into a :class:`SimResult`."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from flatfloor.analysis.result import SimResult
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


class Recorder(Node):
    """Samples the latest message of each recorded topic every ``period_ns``.

    Parameters
    ----------
    period_ns : sampling period [ns] (the controller's)
    n_samples : number of samples to hold (rows are preallocated)
    n_thrusters : thrusters in the commands
    record : which of :data:`ALL_PORTS` to subscribe to; the others stay NaN (or 0 for
        commands)
    """

    name = "recorder"

    def __init__(
        self,
        period_ns: int,
        n_samples: int,
        n_thrusters: int,
        record: tuple[str, ...] = ("truth", "mocap", "encoder"),
    ) -> None:
        self.period_ns = period_ns
        self.inputs = {k: ALL_PORTS[k] for k in record}
        self.outputs = {}
        self.n_samples = n_samples
        self.n_thrusters = n_thrusters
        self.reset(0)

    def reset(self, t_ns: int) -> dict[str, Message]:
        m = self.n_samples
        nan = np.full
        self._t = np.zeros(m)
        self._x = nan((m, NX), np.nan)
        self._ref = nan((m, NX), np.nan)
        self._est = nan((m, NX), np.nan)
        self._meas = nan((m, 7), np.nan)
        self._u = np.zeros((m, 1 + self.n_thrusters))
        self._k = 0
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        k = self._k
        if k >= self.n_samples:
            return {}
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
        return {}

    def result(self) -> SimResult:
        """What was recorded so far."""
        k = self._k
        return SimResult(
            t=self._t[:k].copy(),
            x=self._x[:k].copy(),
            x_ref=self._ref[:k].copy(),
            x_est=self._est[:k].copy(),
            y=self._meas[:k].copy(),
            u=self._u[:k].copy(),
        )
