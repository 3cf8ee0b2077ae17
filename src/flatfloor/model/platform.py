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

STANDARD_GRAVITY = 9.80665
"""Standard gravity g₀ [m/s²]: the platform's weight on its pads (the floor's slope force),
the g₀ of a thruster's specific impulse, what an accelerometer's z axis reads when level."""


@dataclass(frozen=True)
class Platform:
    """Rigid planar body with a reaction wheel and n thrusters.

    Attributes
    ----------
    mass : float — [kg]
    inertia : float — whole-system moment of inertia about z through the centre of mass,
        I_b [kg m²]
    wheel_inertia : float — I_w [kg m²]
    radius : float — outer radius [m]
    positions : ndarray, shape (n, 2) — thruster points of application, body frame [m]
    directions : ndarray, shape (n, 2) — unit force directions, body frame
    forces : ndarray, shape (n,) — thrust of each thruster when open [N]
    wheel_torque_limit : float — [N m]
    wheel_speed_limit : float — [rad/s]
    pad_radius : float — radius of the circle of the three air-bearing pads [m]
    com_offset : ndarray, shape (2,) — the centre of mass from the geometric centre, body
        frame [m] (default zero). The positions above are from the geometric centre; the
        wrench matrix's torques are about the centre of mass, and the state the dynamics
        integrate is the centre of mass's (:meth:`com_state`, :meth:`centre_state`)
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
    com_offset: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    wrench_matrix: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.forces)
        com = np.array(self.com_offset, dtype=float).reshape(2)
        object.__setattr__(self, "com_offset", com)
        # lever arms about the centre of mass (the positions themselves when it is the centre)
        arm = self.positions - com if com.any() else self.positions
        w = np.zeros((3, 1 + n))
        w[2, 0] = -1.0  # the wheel's motor torque reacts on the body (a couple: no lever arm)
        w[0, 1:] = self.directions[:, 0]
        w[1, 1:] = self.directions[:, 1]
        w[2, 1:] = arm[:, 0] * self.directions[:, 1] - arm[:, 1] * self.directions[:, 0]
        w.setflags(write=False)
        for a in (self.positions, self.directions, self.forces, com):
            a.setflags(write=False)
        object.__setattr__(self, "wrench_matrix", w)

    @property
    def n_thrusters(self) -> int:
        return len(self.forces)

    @property
    def nu(self) -> int:
        """Control size: 1 + n, u = [τ, f_0 … f_{n-1}] in [N m, N …]."""
        return 1 + len(self.forces)

    def input_matrix(self, theta: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """The paper's B(θ) of eq. (1): ẋ = A x + B(θ) u, shape (7, 1 + n); for headings of
        shape (m,), the m matrices, shape (m, 7, 1 + n).

        Rows 3–4 are the world-frame forces over m, row 5 the body torque over I_b and row 6
        the wheel torque over I_w.
        """
        th = np.asarray(theta, dtype=float)
        c, s = np.cos(th)[..., None], np.sin(th)[..., None]
        w = self.wrench_matrix
        b = np.zeros((*th.shape, NX, self.nu))
        b[..., 3, :] = (c * w[0] - s * w[1]) / self.mass
        b[..., 4, :] = (s * w[0] + c * w[1]) / self.mass
        b[..., 5, :] = w[2] / self.inertia
        b[..., 6, 0] = 1.0 / self.wheel_inertia
        return b

    def pad_positions(self) -> NDArray[np.float64]:
        """Body-frame positions of the three air-bearing pads, 120° apart, shape (3, 2) [m]."""
        a = np.radians([90.0, 210.0, 330.0])
        return self.pad_radius * np.column_stack((np.cos(a), np.sin(a)))

    def pad_loads(self, weight: float) -> NDArray[np.float64]:
        """The normal load on each pad of :meth:`pad_positions` [N], shape (3,), for the
        weight ``weight`` [N] acting at the centre of mass: the statics of three supports,
        Σ N_k = W and Σ N_k (p_k − c) = 0. Equal thirds (``weight / 3``) when the centre of
        mass is the geometric centre. A load ≤ 0 means the centre of mass is outside the
        pads' triangle (the platform would tip)."""
        pads = self.pad_positions()
        if not self.com_offset.any():
            return np.full(len(pads), weight / len(pads))
        a = np.vstack((np.ones(len(pads)), pads.T))  # rows: Σ N, Σ N x, Σ N y
        b = weight * np.array([1.0, self.com_offset[0], self.com_offset[1]])
        return np.linalg.solve(a, b)

    def com_state(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The state of the centre of mass from that of the geometric centre, shape (7,):
        position + R(θ) c, velocity + θ̇ ẑ × R(θ) c (the same array when c = 0)."""
        return _moved(x, self.com_offset, 1.0)

    def centre_state(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The state of the geometric centre from that of the centre of mass, shape (7,)
        (the inverse of :meth:`com_state`; the same array when c = 0)."""
        return _moved(x, self.com_offset, -1.0)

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


def _moved(x: NDArray[np.float64], c: NDArray[np.float64], sign: float) -> NDArray[np.float64]:
    """The state ``x`` (shape (7,)) of the body point ``sign · c`` (body frame [m]) away."""
    if not c.any():
        return x
    th, w = float(x[2]), float(x[5])
    cs, sn = math.cos(th), math.sin(th)
    rx = sign * (cs * c[0] - sn * c[1])
    ry = sign * (sn * c[0] + cs * c[1])
    out = np.array(x, dtype=float)
    out[0] += rx
    out[1] += ry
    out[3] -= w * ry
    out[4] += w * rx
    return out
