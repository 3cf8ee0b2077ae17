"""Tracking metrics as the paper's Table 2 (docs/design.md §6).

The metrics are accumulated as the run goes (:class:`MetricsAccumulator`), block by block,
so a run of hours needs no more memory than a run of minutes. Sums are taken over fixed
chunks of :data:`CHUNK_ROWS` samples counted from the start of the run, whatever the blocks
the samples arrive in: a run's metrics and those rebuilt from its log agree bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flatfloor.analysis.effort import EffortModel, ImpulseBound, impulse_ratio
from flatfloor.analysis.result import SimResult
from flatfloor.model.se2 import wrap

METRIC_KEYS = (
    "e_x_m",
    "e_y_m",
    "e_xy_m",
    "e_xy_paper_m",
    "e_theta_deg",
    "max_e_xy_m",
    "firings_per_s",
    "valve_open_s",
    "impulse_Ns",
    "impulse_lower_bound_Ns",
    "impulse_ratio",
    "wheel_saturated_s",
    "gas_used_kg",
    "endurance_s",
    "duration_s",
    "wall_time_s",
    "plan_time_s",
)

ERROR_KEYS = ("e_x_m", "e_y_m", "e_xy_m", "e_xy_paper_m", "e_theta_deg", "max_e_xy_m")

CHUNK_ROWS = 4096
"""Samples per partial sum (counted from the first sample of the run)."""


def _none_if_nan(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def endurance(gas_used_kg: float | None, gas_usable_kg: float | None,
              duration_s: float) -> float | None:
    """How long a filled tank lasts at the run's mean consumption [s]:
    ``gas_usable_kg · duration_s / gas_used_kg``; None when no gas was used or the tank is
    not known."""
    if not gas_used_kg or not gas_usable_kg or not duration_s > 0:
        return None
    return _none_if_nan(gas_usable_kg * duration_s / gas_used_kg)


class MetricsAccumulator:
    """Mean absolute tracking errors, the largest position error and the valve openings of
    a run, fed block by block with :meth:`add`.

    Parameters
    ----------
    t_end : errors count the samples with t ≤ ``t_end`` [s] (the planned duration) that
        have a reference and a pose; None: every sample with both (a recording's rows
        before its first motion-capture pose have no pose)
    bound : the model of the least thrust (:class:`~flatfloor.analysis.effort.EffortModel`)
        that gives ``impulse_lower_bound_Ns`` over every sample; None: that metric and
        ``impulse_ratio`` are null (free motion, or a log without a plan)
    """

    def __init__(self, t_end: float | None = None, bound: EffortModel | None = None) -> None:
        self.t_end = t_end
        self.bound = ImpulseBound(bound, CHUNK_ROWS) if bound is not None else None
        self._pending: list[NDArray[np.float64]] = []  # per-sample |e_x|, |e_y|, e_xy, |e_θ|
        self._n_pending = 0
        self._sums = np.zeros(4)
        self._count = 0
        self._max_exy = -math.inf
        self._any_nan = False
        self._prev_on: NDArray[np.bool_] | None = None
        self._rises = 0
        self.n_samples = 0
        self.t_last = math.nan  # time of the last sample [s]

    def add(self, block: SimResult) -> None:
        """Account for the samples of ``block`` (the next ones of the run, in order)."""
        n = len(block.t)
        if n == 0:
            return
        self.n_samples += n
        self.t_last = float(block.t[-1])
        on = block.u[:, 1:] > 0.5
        prev = np.zeros(on.shape[1], dtype=bool) if self._prev_on is None else self._prev_on
        self._rises += int(np.count_nonzero(on[0] & ~prev))
        self._rises += int(np.count_nonzero(on[1:] & ~on[:-1]))
        self._prev_on = on[-1].copy()
        if self.bound is not None:
            self.bound.add(block.t, block.x, block.x_ref)

        sel = np.all(np.isfinite(block.x_ref[:, :3]), axis=1)
        # a recording's rows before its first motion-capture pose have none: not counted
        sel &= ~np.isnan(block.x[:, :3]).any(axis=1)
        if self.t_end is not None:
            sel &= block.t <= self.t_end + 1e-9
        d = block.x[sel, :3] - block.x_ref[sel, :3]
        if len(d) == 0:
            return
        e = np.column_stack((np.abs(d[:, 0]), np.abs(d[:, 1]), np.hypot(d[:, 0], d[:, 1]),
                             np.abs(wrap(d[:, 2]))))
        mx = float(np.max(e[:, 2]))
        if math.isnan(mx):
            self._any_nan = True
        else:
            self._max_exy = max(self._max_exy, mx)
        self._pending.append(e)
        self._n_pending += len(e)
        self._count += len(e)
        if self._n_pending >= CHUNK_ROWS:
            rows = np.concatenate(self._pending)
            full = len(rows) - len(rows) % CHUNK_ROWS
            for i in range(0, full, CHUNK_ROWS):
                self._sums += np.sum(rows[i:i + CHUNK_ROWS], axis=0)
            self._pending = [rows[full:].copy()] if full < len(rows) else []
            self._n_pending = len(rows) - full

    @property
    def firings(self) -> int:
        """Valve openings commanded so far (rising edges over all thrusters)."""
        return self._rises

    def errors(self) -> dict[str, float | None]:
        """The mean absolute errors e_x, e_y, e_xy [m], the paper's e_|x,y| = √(e_x² + e_y²)
        [m], e_θ [°] and the largest e_xy [m]."""
        if self._count == 0:
            return {k: None for k in ERROR_KEYS}
        sums = self._sums.copy()
        if self._pending:
            sums += np.sum(np.concatenate(self._pending), axis=0)
        mean = sums / self._count
        return {
            "e_x_m": _none_if_nan(float(mean[0])),
            "e_y_m": _none_if_nan(float(mean[1])),
            "e_xy_m": _none_if_nan(float(mean[2])),
            "e_xy_paper_m": _none_if_nan(math.hypot(float(mean[0]), float(mean[1]))),
            "e_theta_deg": _none_if_nan(float(np.degrees(mean[3]))),
            "max_e_xy_m": None if self._any_nan else _none_if_nan(self._max_exy),
        }

    def metrics(
        self,
        *,
        duration_s: float,
        valve_open_s: float,
        impulse_Ns: float,
        wheel_saturated_s: float,
        wall_time_s: float,
        plan_time_s: float,
        gas_used_kg: float | None = None,
        gas_usable_kg: float | None = None,
    ) -> dict[str, Any]:
        """The metrics of ``metrics.json`` (keys :data:`METRIC_KEYS`); ``gas_used_kg``: the
        gas the thrusters drew [kg], ``gas_usable_kg``: what a filled tank delivers [kg] (None
        or 0: not known, and ``endurance_s`` is null)."""
        out: dict[str, Any] = dict(self.errors())
        lower = _none_if_nan(self.bound.value()) if self.bound is not None else None
        out.update(
            firings_per_s=self.firings / duration_s if duration_s > 0 else 0.0,
            valve_open_s=float(valve_open_s),
            impulse_Ns=float(impulse_Ns),
            impulse_lower_bound_Ns=lower,
            impulse_ratio=impulse_ratio(impulse_Ns, lower),
            wheel_saturated_s=float(wheel_saturated_s),
            gas_used_kg=None if gas_used_kg is None else float(gas_used_kg),
            endurance_s=endurance(gas_used_kg, gas_usable_kg, duration_s),
            duration_s=float(duration_s),
            wall_time_s=float(wall_time_s),
            plan_time_s=float(plan_time_s),
        )
        return {k: out[k] for k in METRIC_KEYS}


def compute_metrics(
    result: SimResult,
    *,
    duration_s: float,
    valve_open_s: float,
    impulse_Ns: float,
    wheel_saturated_s: float,
    wall_time_s: float,
    plan_time_s: float,
    bound: EffortModel | None = None,
    gas_used_kg: float | None = None,
    gas_usable_kg: float | None = None,
) -> dict[str, Any]:
    """The metrics of ``metrics.json`` (keys :data:`METRIC_KEYS`) of a whole recorded run:
    the same numbers as a :class:`MetricsAccumulator` fed the run block by block
    (``bound``: as it takes it)."""
    acc = MetricsAccumulator(duration_s, bound)
    acc.add(result)
    return acc.metrics(duration_s=duration_s, valve_open_s=valve_open_s,
                       impulse_Ns=impulse_Ns, wheel_saturated_s=wheel_saturated_s,
                       wall_time_s=wall_time_s, plan_time_s=plan_time_s,
                       gas_used_kg=gas_used_kg, gas_usable_kg=gas_usable_kg)
