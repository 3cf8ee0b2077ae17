"""Angles on the manifold: the state's heading lives on SO(2), never subtract it directly."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def wrap(angle: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap angles [rad] into [−π, π)."""
    a = np.asarray(angle, dtype=float)
    out = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return float(out) if out.ndim == 0 else out


def diff(x: ArrayLike, x_ref: ArrayLike) -> NDArray[np.float64]:
    """State difference x ⊖ x_ref with the heading (index 2) wrapped, shape like x."""
    d = np.asarray(x, dtype=float) - np.asarray(x_ref, dtype=float)
    d[..., 2] = wrap(d[..., 2])
    return d
