"""Results are objects; plots and metrics only observe them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass
class SimResult:
    """A run sampled at the controller rate (M samples).

    Attributes
    ----------
    t : ndarray, shape (M,) — time [s]
    x : ndarray, shape (M, 7) — true state [x, y, θ, ẋ, ẏ, θ̇, ω_w]
    x_ref : ndarray, shape (M, 7) — reference (planned) state; NaN where there is none
    x_est : ndarray, shape (M, 7) — observer estimate; NaN without an observer
    y : ndarray, shape (M, 7) — last measurement [x, y, θ, ẋ, ẏ, θ̇, ω_w] (mocap + encoder)
    u : ndarray, shape (M, 1 + n) — commands sent: wheel torque [N m], valves (0/1)
    meta : dict — scenario, seed, stats and anything else worth keeping
    """

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    x_ref: NDArray[np.float64]
    x_est: NDArray[np.float64]
    y: NDArray[np.float64]
    u: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_thrusters(self) -> int:
        return self.u.shape[1] - 1


def _pack(r: SimResult) -> NDArray[np.float64]:
    return np.column_stack((r.t, r.x, r.x_ref, r.x_est, r.y, r.u))


def _unpack(table: NDArray[np.float64], meta: dict[str, Any]) -> SimResult:
    c = np.ascontiguousarray
    return SimResult(c(table[:, 0]), c(table[:, 1:8]), c(table[:, 8:15]), c(table[:, 15:22]),
                     c(table[:, 22:29]), c(table[:, 29:]), meta)


class ResultKeeper:
    """What figures and the report need of a run, in bounded memory.

    Every sample is kept up to ``max_samples``; past that the samples are thinned to every
    k-th (k doubles each time the limit is reached), a kept sample standing for the k
    samples from it: its state, reference, estimate, measurement and wheel torque are those
    of the sample itself, its valve commands the fraction of the k during which each valve
    was commanded open (0 or 1 while nothing is thinned; a firing anywhere in the k shows as
    a fraction above 0).

    Parameters
    ----------
    max_samples : samples to keep at most; None keeps all (the whole run)
    """

    def __init__(self, max_samples: int | None = None) -> None:
        if max_samples is not None and max_samples < 2:
            raise ValueError("max_samples must be at least 2")
        self.max_samples = max_samples
        self.stride = 1
        self.n_seen = 0
        self._parts: list[NDArray[np.float64]] = []  # kept samples, valves summed
        self._counts: list[NDArray[np.float64]] = []  # samples each kept one stands for
        self._n_kept = 0
        self._tail_window = -1  # window index of the last kept sample
        self._n_columns = 30  # t, 4 × 7 states, wheel torque, valves

    def add(self, block: SimResult) -> None:
        """Take the next samples of the run."""
        n = len(block.t)
        if n == 0:
            return
        rows = _pack(block)
        self._n_columns = rows.shape[1]
        idx = self.n_seen + np.arange(n)
        self.n_seen += n
        self._take(rows, idx)
        while self.max_samples is not None and self._n_kept > self.max_samples:
            self._thin()

    def _take(self, rows: NDArray[np.float64], idx: NDArray[np.int64]) -> None:
        win = idx // self.stride
        start = np.flatnonzero(np.diff(win, prepend=win[0] - 1))
        if win[0] == self._tail_window:  # the block continues the last kept window
            end = start[1] if len(start) > 1 else len(rows)
            self._parts[-1][-1, 30:] += rows[:end, 30:].sum(axis=0)
            self._counts[-1][-1] += end
            start = start[1:]
        if len(start):
            kept = rows[start].copy()
            kept[:, 30:] = np.add.reduceat(rows[:, 30:], start, axis=0)
            self._parts.append(kept)
            self._counts.append(np.diff(start, append=len(rows)).astype(float))
            self._n_kept += len(kept)
        self._tail_window = int(win[-1])

    def _thin(self) -> None:
        table = np.concatenate(self._parts)
        counts = np.concatenate(self._counts)
        even = table[0::2].copy()
        n_odd = len(table) // 2
        even[:n_odd, 30:] += table[1::2, 30:]
        merged = counts[0::2].copy()
        merged[:n_odd] += counts[1::2]
        self.stride *= 2
        self._parts = [even]
        self._counts = [merged]
        self._n_kept = len(even)
        self._tail_window = (self.n_seen - 1) // self.stride

    def result(self, meta: dict[str, Any] | None = None) -> SimResult:
        """The kept samples (``meta`` attached)."""
        if not self._parts:
            return _unpack(np.zeros((0, self._n_columns)), dict(meta or {}))
        table = np.concatenate(self._parts)
        counts = np.concatenate(self._counts)
        self._parts, self._counts = [table], [counts]
        out = table.copy()
        if self.stride > 1:
            out[:, 30:] /= counts[:, None]
        return _unpack(out, dict(meta or {}))
