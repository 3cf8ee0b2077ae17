"""A user's modulator: each valve opens for whole periods while its force request is above a
threshold (a relay with hysteresis), honouring the valves' minimum on and off times.

Plugged in through the config (``examples/modulator.yaml``)::

    modulator:
      type: examples/my_modulator.py:RelayModulator
      params: {on_fraction: 0.5, off_fraction: 0.2}
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


class RelayModulator:
    """Open valve i while f_i ≥ on_fraction · F_i, close it once f_i < off_fraction · F_i.

    Parameters
    ----------
    forces : shape (n,) — each thruster's force when open [N]
    period_s : the control period h [s]
    min_on_s, min_off_s : the valves' minimum on and off times [s]
    on_fraction, off_fraction : the thresholds, as fractions of the thrust
    """

    def __init__(self, forces: ArrayLike, period_s: float, min_on_s: float, min_off_s: float,
                 on_fraction: float = 0.5, off_fraction: float = 0.2) -> None:
        if not 0.0 <= off_fraction <= on_fraction:
            raise ValueError("need 0 ≤ off_fraction ≤ on_fraction")
        self.forces = np.asarray(forces, dtype=float)
        self.h = period_s
        self.min_on = round(min_on_s / period_s)
        self.min_off = round(min_off_s / period_s)
        self.on_fraction = on_fraction
        self.off_fraction = off_fraction
        self.reset()

    @classmethod
    def from_config(cls, forces: ArrayLike, period_s: float, cfg: object) -> RelayModulator:
        """Built from the ``modulator:`` section: its ``min_on``, ``min_off`` and ``params``."""
        params = dict(getattr(cfg, "params", {}) or {})
        return cls(forces, period_s, getattr(cfg, "min_on", 0.1), getattr(cfg, "min_off", 0.2),
                   **params)

    def reset(self) -> None:
        self.on = np.zeros(len(self.forces), dtype=bool)
        self.held = np.full(len(self.forces), 10**9)  # periods in the current state

    def step(self, t: float, f_request: ArrayLike) -> NDArray[np.bool_]:
        f = np.asarray(f_request, dtype=float)
        want = np.where(self.on, f >= self.off_fraction * self.forces,
                        f >= self.on_fraction * self.forces)
        may_switch = np.where(self.on, self.held >= self.min_on, self.held >= self.min_off)
        new = np.where(may_switch, want, self.on)
        self.held = np.where(new == self.on, self.held + 1, 1)
        self.on = new
        return self.on.copy()
