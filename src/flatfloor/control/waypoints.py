"""Waypoint lists for the scenarios (docs/design.md §5)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


def circle_states(
    center: tuple[float, float],
    radius: float,
    n: int,
    period: float,
    clockwise: bool = False,
    phase: float = 0.0,
) -> NDArray[np.float64]:
    """``n`` states evenly spaced on a circle, moving along it at constant speed.

    State i sits at polar angle φ_i = phase ± 2π i / n about ``center`` (+ counter-clockwise),
    moves tangentially at v = 2π·radius/period, has its heading along the tangent
    (θ = φ + π/2 counter-clockwise, φ − π/2 clockwise; not wrapped, so it grows continuously
    with i), turns at θ̇ = ±2π/period and has the wheel at rest.

    Parameters
    ----------
    center : (x, y) of the circle [m]
    radius : [m], > 0
    n : number of states, ≥ 1
    period : time for one lap [s], > 0
    clockwise : direction of travel
    phase : polar angle of state 0 [rad]

    Returns
    -------
    ndarray, shape (n, 7) — [x, y, θ, ẋ, ẏ, θ̇, ω_w] in [m, m, rad, m/s, m/s, rad/s, rad/s]
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if not radius > 0 or not period > 0:
        raise ValueError("radius and period must be positive")
    sign = -1.0 if clockwise else 1.0
    phi = phase + sign * 2.0 * math.pi * np.arange(n) / n
    v = 2.0 * math.pi * radius / period
    out = np.empty((n, 7))
    out[:, 0] = center[0] + radius * np.cos(phi)
    out[:, 1] = center[1] + radius * np.sin(phi)
    out[:, 2] = phi + sign * math.pi / 2.0
    out[:, 3] = -sign * v * np.sin(phi)
    out[:, 4] = sign * v * np.cos(phi)
    out[:, 5] = sign * 2.0 * math.pi / period
    out[:, 6] = 0.0
    return out
