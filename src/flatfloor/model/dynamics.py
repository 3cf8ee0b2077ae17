"""The one definition of the platform dynamics (paper eq. (1) plus external wrenches).

:func:`state_derivative` is written with scalar arithmetic and indexing only, taking sin θ and
cos θ from the caller. The same Python function therefore runs

- on numpy floats (the reference, :func:`xdot`),
- compiled by numba inside the plant kernel (:mod:`flatfloor.sim.kernel`),
- on CasADi symbols in the planner (:func:`casadi_xdot`),

so the planner, the estimator and the plant cannot disagree by accident.

State ``x = [x, y, θ, ẋ, ẏ, θ̇, ω_w]`` in [m, m, rad, m/s, m/s, rad/s, rad/s]; control
``u = [τ, f_0 … f_{n-1}]`` in [N m, N …]. τ is the motor torque on the wheel; its reaction
−τ acts on the body. The external wrench ``ext = (F_x, F_y, T_body, T_wheel)`` holds world-frame
forces [N] and torques [N m] from the floor and wheel friction.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flatfloor.model.platform import NX, Platform


def state_derivative(
    x: Any,
    u: Any,
    s: Any,
    c: Any,
    mass: float,
    inertia: float,
    wheel_inertia: float,
    wrench: Any,
    fx: Any,
    fy: Any,
    tz: Any,
    tw: Any,
) -> tuple[Any, Any, Any, Any, Any, Any, Any]:
    """ẋ of the platform, as a 7-tuple of scalars.

    Parameters
    ----------
    x : indexable, length 7 — state
    u : indexable, length 1 + n — control [N m, N …]
    s, c : sin θ and cos θ
    mass, inertia, wheel_inertia : m [kg], I_b [kg m²], I_w [kg m²]
    wrench : ndarray, shape (3, 1 + n) — body-frame force (rows 0–1) and torque (row 2)
        per unit of each control (:attr:`Platform.wrench_matrix`)
    fx, fy : external world-frame force [N]
    tz, tw : external torque on the body and on the wheel [N m]
    """
    fbx = 0.0
    fby = 0.0
    tb = 0.0
    for j in range(wrench.shape[1]):
        fbx = fbx + wrench[0, j] * u[j]
        fby = fby + wrench[1, j] * u[j]
        tb = tb + wrench[2, j] * u[j]
    ax = (c * fbx - s * fby + fx) / mass
    ay = (s * fbx + c * fby + fy) / mass
    alpha = (tb + tz - tw) / inertia
    wdot = (u[0] + tw) / wheel_inertia
    return x[3], x[4], x[5], ax, ay, alpha, wdot


def xdot(
    x: NDArray[np.float64],
    u: NDArray[np.float64],
    p: Platform,
    ext: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
) -> NDArray[np.float64]:
    """Numpy reference of ẋ, shape (7,)."""
    th = float(x[2])
    return np.array(
        state_derivative(
            x, u, math.sin(th), math.cos(th), p.mass, p.inertia, p.wheel_inertia,
            p.wrench_matrix, *ext,
        ),
        dtype=float,
    )


def jacobians(
    x: NDArray[np.float64], u: NDArray[np.float64], p: Platform
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Analytic A = ∂ẋ/∂x, shape (7, 7), and B = ∂ẋ/∂u, shape (7, 1 + n), on a flat floor;
    for m states and inputs (shapes (m, 7) and (m, 1 + n)) the m of each, shapes (m, 7, 7)
    and (m, 7, 1 + n)."""
    x = np.asarray(x, dtype=float)
    th = x[..., 2]
    c, s = np.cos(th), np.sin(th)
    u = np.asarray(u, dtype=float)
    w = p.wrench_matrix[:2]
    # the body force (…, 2) [N], a product per point: the same bits for one point or many
    fb = w @ u if u.ndim == 1 else np.array([w @ row for row in u]).reshape(*th.shape, 2)
    a = np.zeros((*th.shape, NX, NX))
    a[..., 0, 3] = a[..., 1, 4] = a[..., 2, 5] = 1.0
    a[..., 3, 2] = (-s * fb[..., 0] - c * fb[..., 1]) / p.mass
    a[..., 4, 2] = (c * fb[..., 0] - s * fb[..., 1]) / p.mass
    return a, p.input_matrix(th)


def casadi_xdot(x: Any, u: Any, p: Platform) -> Any:
    """ẋ on CasADi symbols (SX or MX column vectors), as a (7, 1) expression."""
    import casadi as ca  # only for the planner's NLP: the simulation runs without casadi

    return ca.vertcat(
        *state_derivative(
            x, u, ca.sin(x[2]), ca.cos(x[2]), p.mass, p.inertia, p.wheel_inertia,
            p.wrench_matrix, 0.0, 0.0, 0.0, 0.0,
        )
    )


def rk4_step(
    x: NDArray[np.float64], u: NDArray[np.float64], p: Platform, dt: float
) -> NDArray[np.float64]:
    """One classical Runge–Kutta step of the flat-floor dynamics with u held, shape (7,)."""
    k1 = xdot(x, u, p)
    k2 = xdot(x + 0.5 * dt * k1, u, p)
    k3 = xdot(x + 0.5 * dt * k2, u, p)
    k4 = xdot(x + dt * k3, u, p)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
