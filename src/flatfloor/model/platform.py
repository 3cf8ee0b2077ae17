"""The platform description: inertia, thruster geometry and the allocation matrix.

One definition of the thruster geometry: a platform lists any number of thrusters, each with a
body-frame point of application, a direction and a force; the body-frame wrench matrix
(:attr:`Platform.wrench_matrix`) and the paper's B matrix (:func:`Platform.input_matrix`)
follow from that list.

The default list is the ESA layout (docs/design.md §1): four counter-facing pairs on the arm r.

=== ========= ========= ======
 i  position  direction torque
=== ========= ========= ======
 0  ( r, 0)   +y        +r f
 1  ( r, 0)   −y        −r f
 2  (0,  r)   −x        +r f
 3  (0,  r)   +x        −r f
 4  (−r, 0)   −y        +r f
 5  (−r, 0)   +y        −r f
 6  (0, −r)   +x        +r f
 7  (0, −r)   −x        −r f
=== ========= ========= ======
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

ESA_LAYOUT: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = (
    ((1.0, 0.0), (0.0, 1.0)),
    ((1.0, 0.0), (0.0, -1.0)),
    ((0.0, 1.0), (-1.0, 0.0)),
    ((0.0, 1.0), (1.0, 0.0)),
    ((-1.0, 0.0), (0.0, -1.0)),
    ((-1.0, 0.0), (0.0, 1.0)),
    ((0.0, -1.0), (1.0, 0.0)),
    ((0.0, -1.0), (-1.0, 0.0)),
)
"""(position in units of the thruster arm r, unit direction) of each thruster of the ESA
layout, body frame."""

NX = 7
"""State size: [x, y, θ, ẋ, ẏ, θ̇, ω_w] in [m, m, rad, m/s, m/s, rad/s, rad/s]."""


@dataclass(frozen=True)
class Platform:
    """Rigid planar body with a reaction wheel and n thrusters.

    Attributes
    ----------
    mass : float — [kg]
    inertia : float — whole-system moment of inertia about z, I_b [kg m²]
    wheel_inertia : float — I_w [kg m²]
    radius : float — outer radius [m]
    positions : ndarray, shape (n, 2) — thruster points of application, body frame [m]
    directions : ndarray, shape (n, 2) — unit force directions, body frame
    forces : ndarray, shape (n,) — thrust of each thruster when open [N]
    wheel_torque_limit : float — [N m]
    wheel_speed_limit : float — [rad/s]
    pad_radius : float — radius of the circle of the three air-bearing pads [m]
    """

    mass: float
    inertia: float
    wheel_inertia: float
    radius: float
    positions: NDArray[np.float64]
    directions: NDArray[np.float64]
    forces: NDArray[np.float64]
    wheel_torque_limit: float
    wheel_speed_limit: float
    pad_radius: float
    wrench_matrix: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.forces)
        w = np.zeros((3, 1 + n))
        w[2, 0] = -1.0  # the wheel's motor torque reacts on the body
        w[0, 1:] = self.directions[:, 0]
        w[1, 1:] = self.directions[:, 1]
        w[2, 1:] = self.positions[:, 0] * self.directions[:, 1] - (
            self.positions[:, 1] * self.directions[:, 0]
        )
        w.setflags(write=False)
        for a in (self.positions, self.directions, self.forces):
            a.setflags(write=False)
        object.__setattr__(self, "wrench_matrix", w)

    @property
    def n_thrusters(self) -> int:
        return len(self.forces)

    @property
    def nu(self) -> int:
        """Control size: 1 + n, u = [τ, f_0 … f_{n-1}] in [N m, N …]."""
        return 1 + len(self.forces)

    def input_matrix(self, theta: float) -> NDArray[np.float64]:
        """The paper's B(θ) of eq. (1): ẋ = A x + B(θ) u, shape (7, 1 + n).

        Rows 3–4 are the world-frame forces over m, row 5 the body torque over I_b and row 6
        the wheel torque over I_w.
        """
        c, s = math.cos(theta), math.sin(theta)
        w = self.wrench_matrix
        b = np.zeros((NX, self.nu))
        b[3] = (c * w[0] - s * w[1]) / self.mass
        b[4] = (s * w[0] + c * w[1]) / self.mass
        b[5] = w[2] / self.inertia
        b[6, 0] = 1.0 / self.wheel_inertia
        return b

    def pad_positions(self) -> NDArray[np.float64]:
        """Body-frame positions of the three air-bearing pads, 120° apart, shape (3, 2) [m]."""
        a = np.radians([90.0, 210.0, 330.0])
        return self.pad_radius * np.column_stack((np.cos(a), np.sin(a)))

    def max_acceleration(self) -> tuple[float, float]:
        """Largest linear [m/s²] and angular [rad/s²] accelerations the thrusters alone can give
        along the worst body direction (a lower bound on authority, used to check requests)."""
        w = self.wrench_matrix[:, 1:] * self.forces
        worst = min(
            float(np.clip(np.array([math.cos(a), math.sin(a)]) @ w[:2], 0.0, None).sum())
            for a in np.linspace(0.0, 2 * math.pi, 72, endpoint=False)
        )
        torque = min(float(np.clip(w[2], 0, None).sum()), float(np.clip(-w[2], 0, None).sum()))
        return worst / self.mass, torque / self.inertia
