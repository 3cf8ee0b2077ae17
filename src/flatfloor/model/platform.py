"""The platform description: inertia, thruster geometry and the allocation matrix.

One definition of the thruster geometry: a platform lists any number of thrusters, each with a
body-frame point of application, a direction and a force; the body-frame wrench matrix
(:attr:`Platform.wrench_matrix`) and the paper's B matrix (:func:`Platform.input_matrix`)
follow from that list.

The default list is the ESA layout (DESIGN §1): four counter-facing pairs on the arm r.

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
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from flatfloor.io.config import PlantConfig, PlatformConfig

# (position in units of the arm r, direction) of the ESA layout
_ESA_LAYOUT: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = (
    ((1.0, 0.0), (0.0, 1.0)),
    ((1.0, 0.0), (0.0, -1.0)),
    ((0.0, 1.0), (-1.0, 0.0)),
    ((0.0, 1.0), (1.0, 0.0)),
    ((-1.0, 0.0), (0.0, -1.0)),
    ((-1.0, 0.0), (0.0, 1.0)),
    ((0.0, -1.0), (1.0, 0.0)),
    ((0.0, -1.0), (-1.0, 0.0)),
)

NX = 7
"""State size: [x, y, θ, ẋ, ẏ, θ̇, ω_w] in [m, m, rad, m/s, m/s, rad/s, rad/s]."""


def thruster_specs(
    cfg: PlatformConfig,
) -> list[tuple[tuple[float, float], tuple[float, float], float]]:
    """(position [m], unit direction, force [N]) of each thruster of a platform config."""
    if cfg.thrusters is None:
        r = cfg.thruster_arm
        return [
            ((p[0] * r, p[1] * r), d, cfg.thruster_force) for p, d in _ESA_LAYOUT
        ]
    out = []
    for t in cfg.thrusters:
        n = math.hypot(*t.direction)
        out.append(
            (
                (float(t.position[0]), float(t.position[1])),
                (t.direction[0] / n, t.direction[1] / n),
                float(t.force if t.force is not None else cfg.thruster_force),
            )
        )
    return out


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

    @classmethod
    def from_config(cls, cfg: PlatformConfig | PlantConfig) -> Platform:
        """The platform described by a ``platform:`` (or ``plant:``) config section.

        For a plant section, per-thruster force scales, direction (angle) errors and position
        errors are applied to the geometry.
        """
        specs = thruster_specs(cfg)
        pos = np.array([s[0] for s in specs], dtype=float).reshape(-1, 2)
        dirs = np.array([s[1] for s in specs], dtype=float).reshape(-1, 2)
        forces = np.array([s[2] for s in specs], dtype=float)
        scale = getattr(cfg, "thruster_force_scale", None)
        if scale is not None:
            forces = forces * np.asarray(scale, dtype=float)
        angle = getattr(cfg, "thruster_angle_error_deg", None)
        if angle is not None:
            a = np.radians(np.asarray(angle, dtype=float))
            c, s = np.cos(a), np.sin(a)
            dirs = np.column_stack(
                (c * dirs[:, 0] - s * dirs[:, 1], s * dirs[:, 0] + c * dirs[:, 1])
            )
        offset = getattr(cfg, "thruster_position_error", None)
        if offset is not None:
            pos = pos + np.asarray(offset, dtype=float).reshape(-1, 2)
        return cls(
            mass=cfg.mass,
            inertia=cfg.inertia,
            wheel_inertia=cfg.wheel_inertia,
            radius=cfg.radius,
            positions=pos,
            directions=dirs,
            forces=forces,
            wheel_torque_limit=cfg.wheel_torque_limit,
            wheel_speed_limit=cfg.wheel_speed_limit,
            pad_radius=cfg.pad_radius,
        )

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
