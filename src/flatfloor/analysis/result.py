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
