"""A user's own feedback controller, plugged into flatfloor through the config.

A PD law on the pose error about the planned trajectory, with the plan's input as feed-forward:
the world-frame force ``m (−k_p e_xy − k_d e_v)`` and the body torque
``I (−k_pθ e_θ − k_dθ e_θ̇)`` are turned into wheel torque and thruster forces with the
minimum-norm inverse of the platform's wrench matrix (the modulator node then allocates the
forces to non-negative ones that give the same wrench, and modulates them).

It fits the ``controller`` role (:mod:`flatfloor.control.roles`): a classmethod
``from_config(trajectory, platform, cfg, period_s)`` and ``step(t, x_hat) -> u``. Its own
settings are ``controller.params`` in the config, validated here (a misspelt key is an
error, not a silent default)::

    controller:
      type: examples/my_controller.py:PDController
      params: {position_frequency: 0.8, position_damping: 0.9}

Run: ``flatfloor run circle --config examples/plugins.yaml --out out/pd``
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from flatfloor.control.trajectory import Trajectory
from flatfloor.model.platform import Platform
from flatfloor.model.se2 import diff


class PDParams(BaseModel):
    """``controller.params`` of :class:`PDController`: natural frequencies [rad/s] and
    damping ratios of the translational and rotational loops."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    position_frequency: float = Field(0.8, gt=0)
    position_damping: float = Field(0.9, gt=0)
    heading_frequency: float = Field(2.0, gt=0)
    heading_damping: float = Field(0.9, gt=0)


class PDController:
    """PD tracking of a planned trajectory with feed-forward of its input.

    Parameters
    ----------
    trajectory : the plan to follow
    platform : the controller's model (mass, inertia, wrench matrix)
    params : the gains
    """

    def __init__(self, trajectory: Trajectory, platform: Platform, params: PDParams) -> None:
        self.trajectory = trajectory
        self.platform = platform
        wn, zeta = params.position_frequency, params.position_damping
        self.kp, self.kd = wn * wn, 2.0 * zeta * wn
        wn, zeta = params.heading_frequency, params.heading_damping
        self.kp_theta, self.kd_theta = wn * wn, 2.0 * zeta * wn
        self._inverse = np.linalg.pinv(platform.wrench_matrix)  # (1 + n, 3)

    @classmethod
    def from_config(
        cls, trajectory: Trajectory, platform: Platform, cfg: Any, period_s: float
    ) -> PDController:
        """Built once per planned trajectory from the ``controller:`` section."""
        return cls(trajectory, platform, PDParams.model_validate(cfg.params))

    def step(self, t: float, x_hat: ArrayLike) -> NDArray[np.float64]:
        """u = [τ, f_0 … f_{n-1}] [N m, N …] to hold over the coming period, given the
        estimate x̂, shape (7,)."""
        tt = min(t, self.trajectory.tf)
        x_ref = self.trajectory.state(tt)
        u_ref = self.trajectory.input(tt) if t <= self.trajectory.tf else 0.0 * x_ref[:1]
        if t > self.trajectory.tf:  # after the plan: hold the final pose at rest
            x_ref = x_ref.copy()
            x_ref[3:6] = 0.0
        e = diff(np.asarray(x_hat, dtype=float), x_ref)
        p = self.platform
        force_world = p.mass * (-self.kp * e[0:2] - self.kd * e[3:5])
        torque = p.inertia * (-self.kp_theta * e[2] - self.kd_theta * e[5])
        c, s = math.cos(float(x_hat[2])), math.sin(float(x_hat[2]))
        force_body = np.array(
            [c * force_world[0] + s * force_world[1], -s * force_world[0] + c * force_world[1]]
        )
        du = self._inverse @ np.array([force_body[0], force_body[1], torque])
        return np.broadcast_to(u_ref, du.shape) + du
