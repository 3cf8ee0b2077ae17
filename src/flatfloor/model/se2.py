"""Angles on the manifold: the state's heading lives on SO(2), never subtract it directly.

Quaternions are (w, x, y, z), rotations about the world z axis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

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


def yaw_quaternion(theta: float) -> NDArray[np.float64]:
    """Unit quaternion (w, x, y, z) of a rotation by ``theta`` [rad] about z."""
    return np.array([math.cos(0.5 * theta), 0.0, 0.0, math.sin(0.5 * theta)])


def quaternion_multiply(
    a: Sequence[float], b: Sequence[float]
) -> tuple[float, float, float, float]:
    """Hamilton product a ⊗ b of quaternions (w, x, y, z)."""
    aw, ax, ay, az = (float(v) for v in a)
    bw, bx, by, bz = (float(v) for v in b)
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quaternion_yaw(q: Sequence[float]) -> float:
    """Heading [rad] in [−π, π) of a unit quaternion (w, x, y, z) (rotation about z)."""
    w, x, y, z = q
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return yaw if yaw < math.pi else -math.pi
