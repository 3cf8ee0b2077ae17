"""The truth plant's integration kernel: fixed-step RK4 with floor and wheel effects.

:func:`advance` (numba, ``cache=True``) integrates the platform over a run of physics steps
with the input given per step (held within a step). It evaluates the single definition of the
dynamics, :func:`flatfloor.model.dynamics.state_derivative`, compiled by numba, and adds:

- the floor: at each of the three air-bearing pads a force −(m g / 3) ∇h, so a non-uniform
  slope also makes a torque; or, with a single contact, −m g ∇h at the centre (the paper's
  model: no floor torque);
- the wheel: the motor torque clipped to its limit, no torque that would drive the wheel past
  its speed limit, and viscous plus (smoothed) Coulomb bearing friction, which acts between
  wheel and body.

:func:`advance_reference` is the same model written with numpy and the numpy floor, used to
check the kernel.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from flatfloor.model import dynamics as _dyn
from flatfloor.model.platform import Platform
from flatfloor.sim.floor import FloorMap, floor_gradient_nb

GRAVITY = 9.80665
"""Standard gravity [m/s²]."""

COULOMB_SMOOTHING = 0.01
"""Wheel speed [rad/s] over which Coulomb friction ramps up (tanh), avoiding chattering."""

_f = numba.njit(cache=True, inline="always", error_model="numpy")(_dyn.state_derivative)

# The kernel sums the thrusters' body-frame wrench once per step (the input is held within a
# step) and hands the dynamics the reduced input [τ, F_x, F_y, T] with this wrench matrix.
_REDUCED_WRENCH = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 1.0]])


@numba.njit(cache=True, inline="always", error_model="numpy")
def wheel_torque(
    tau_cmd: float, w: float, torque_limit: float, speed_limit: float, visc: float, coul: float
) -> tuple[float, float, bool]:
    """Effective motor torque, bearing friction torque on the wheel [N m] and whether the
    wheel's speed limit withheld the command."""
    tau = min(max(tau_cmd, -torque_limit), torque_limit)
    saturated = False
    if (w >= speed_limit and tau > 0.0) or (w <= -speed_limit and tau < 0.0):
        tau = 0.0
        saturated = True
    friction = -visc * w
    if coul > 0.0:
        friction -= coul * math.tanh(w / COULOMB_SMOOTHING)
    return tau, friction, saturated


@numba.njit(cache=True, inline="always", error_model="numpy")
def floor_wrench(
    px: float,
    py: float,
    s: float,
    c: float,
    mass: float,
    pads: NDArray[np.float64],
    coeffs: NDArray[np.float64],
    x0: float,
    y0: float,
    inv_dx: float,
    inv_dy: float,
    nx: int,
    ny: int,
    flat: int,
) -> tuple[float, float, float]:
    """World-frame force [N] and torque [N m] of the floor's slope on the platform at (px, py)
    with heading (sin, cos) = (s, c). ``pads`` shape (k, 2) in the body frame; k = 1 with pad
    (0, 0) is the single-contact model."""
    if flat:
        return 0.0, 0.0, 0.0
    share = mass * GRAVITY / pads.shape[0]
    fx = 0.0
    fy = 0.0
    tz = 0.0
    for i in range(pads.shape[0]):
        rx = c * pads[i, 0] - s * pads[i, 1]
        ry = s * pads[i, 0] + c * pads[i, 1]
        _, gx, gy = floor_gradient_nb(
            coeffs, x0, y0, inv_dx, inv_dy, nx, ny, flat, px + rx, py + ry
        )
        fpx = -share * gx
        fpy = -share * gy
        fx += fpx
        fy += fpy
        tz += rx * fpy - ry * fpx
    return fx, fy, tz


@numba.njit(cache=True, inline="always", error_model="numpy")
def _rotate(s: float, c: float, delta: float) -> tuple[float, float]:
    """(sin, cos) of θ + δ from those of θ. For the small δ of a stage (|δ| < 0.01 rad) the
    Taylor series of sin δ and cos δ is exact to double precision and saves the library
    calls; larger δ falls back to them."""
    if abs(delta) < 0.01:
        d2 = delta * delta
        sd = delta * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)))
        cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)))
    else:
        sd = math.sin(delta)
        cd = math.cos(delta)
    return s * cd + c * sd, c * cd - s * sd


@numba.njit(cache=True, inline="always", error_model="numpy")
def _stage(
    xs,
    s,
    c,
    ur,
    mass,
    inertia,
    wheel_inertia,
    tlim,
    wlim,
    visc,
    coul,
    pads,
    coeffs,
    x0,
    y0,
    inv_dx,
    inv_dy,
    nx,
    ny,
    flat,
):  # pragma: no cover - compiled
    tau, tw, sat = wheel_torque(ur[0], xs[6], tlim, wlim, visc, coul)
    fx = fy = tz = 0.0
    if not flat:
        fx, fy, tz = floor_wrench(
            xs[0], xs[1], s, c, mass, pads, coeffs, x0, y0, inv_dx, inv_dy, nx, ny, flat
        )
    d = _f(
        xs,
        (tau, ur[1], ur[2], ur[3]),
        s,
        c,
        mass,
        inertia,
        wheel_inertia,
        _REDUCED_WRENCH,
        fx,
        fy,
        tz,
        tw,
    )
    return d, sat


@numba.njit(cache=True, error_model="numpy")
def advance(
    x: NDArray[np.float64],
    u_steps: NDArray[np.float64],
    dt: float,
    mass: float,
    inertia: float,
    wheel_inertia: float,
    wrench: NDArray[np.float64],
    torque_limit: float,
    speed_limit: float,
    visc: float,
    coul: float,
    pads: NDArray[np.float64],
    coeffs: NDArray[np.float64],
    x0: float,
    y0: float,
    inv_dx: float,
    inv_dy: float,
    nx: int,
    ny: int,
    flat: int,
) -> tuple[NDArray[np.float64], int]:
    """Integrate ``len(u_steps)`` RK4 steps of ``dt`` [s].

    Parameters
    ----------
    x : ndarray, shape (7,) — initial state
    u_steps : ndarray, shape (k, 1 + n) — input of each step: [τ command, thruster forces]
        [N m, N …]
    wrench : ndarray, shape (3, 1 + n) — :attr:`Platform.wrench_matrix`
    pads : ndarray, shape (p, 2) — floor contacts, body frame [m]
    coeffs … flat : :meth:`FloorMap.kernel_args`

    Returns
    -------
    x : ndarray, shape (7,) — state after the steps
    saturated : int — number of steps in which the wheel's speed limit withheld torque
    """
    a0, a1, a2, a3, a4, a5, a6 = x[0], x[1], x[2], x[3], x[4], x[5], x[6]
    h = 0.5 * dt
    w = dt / 6.0
    saturated = 0
    s0 = math.sin(a2)
    c0 = math.cos(a2)
    # fmt: off
    for k in range(u_steps.shape[0]):
        fbx = 0.0
        fby = 0.0
        tb = 0.0
        for j in range(1, wrench.shape[1]):
            f = u_steps[k, j]
            fbx += wrench[0, j] * f
            fby += wrench[1, j] * f
            tb += wrench[2, j] * f
        ur = (u_steps[k, 0], fbx, fby, tb)
        k1, sat = _stage((a0, a1, a2, a3, a4, a5, a6), s0, c0, ur, mass, inertia,
                         wheel_inertia, torque_limit, speed_limit, visc, coul, pads, coeffs,
                         x0, y0, inv_dx, inv_dy, nx, ny, flat)
        if sat:
            saturated += 1
        sb, cb = _rotate(s0, c0, h * k1[2])
        k2, _ = _stage((a0 + h * k1[0], a1 + h * k1[1], a2 + h * k1[2], a3 + h * k1[3],
                        a4 + h * k1[4], a5 + h * k1[5], a6 + h * k1[6]), sb, cb, ur, mass,
                       inertia, wheel_inertia, torque_limit, speed_limit, visc, coul, pads,
                       coeffs, x0, y0, inv_dx, inv_dy, nx, ny, flat)
        sc, cc = _rotate(s0, c0, h * k2[2])
        k3, _ = _stage((a0 + h * k2[0], a1 + h * k2[1], a2 + h * k2[2], a3 + h * k2[3],
                        a4 + h * k2[4], a5 + h * k2[5], a6 + h * k2[6]), sc, cc, ur, mass,
                       inertia, wheel_inertia, torque_limit, speed_limit, visc, coul, pads,
                       coeffs, x0, y0, inv_dx, inv_dy, nx, ny, flat)
        sd, cd = _rotate(s0, c0, dt * k3[2])
        k4, _ = _stage((a0 + dt * k3[0], a1 + dt * k3[1], a2 + dt * k3[2], a3 + dt * k3[3],
                        a4 + dt * k3[4], a5 + dt * k3[5], a6 + dt * k3[6]), sd, cd, ur, mass,
                       inertia, wheel_inertia, torque_limit, speed_limit, visc, coul, pads,
                       coeffs, x0, y0, inv_dx, inv_dy, nx, ny, flat)
        a0 += w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        a1 += w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        a2 += w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        a3 += w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
        a4 += w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
        a5 += w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
        a6 += w * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6])
        s0 = math.sin(a2)
        c0 = math.cos(a2)
    # fmt: on
    return np.array([a0, a1, a2, a3, a4, a5, a6]), saturated


def contact_points(platform: Platform, contact: str) -> NDArray[np.float64]:
    """Floor contacts in the body frame, shape (p, 2): the three pads, or the centre."""
    if contact == "single":
        return np.zeros((1, 2))
    return np.ascontiguousarray(platform.pad_positions())


def advance_reference(
    x: NDArray[np.float64],
    u_steps: NDArray[np.float64],
    dt: float,
    platform: Platform,
    floor: FloorMap,
    pads: NDArray[np.float64],
    visc: float = 0.0,
    coul: float = 0.0,
) -> NDArray[np.float64]:
    """Numpy reference of :func:`advance` (slow; for tests and the benchmark's peer)."""

    def f(xx: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        w = xx[6]
        tau = float(np.clip(u[0], -platform.wheel_torque_limit, platform.wheel_torque_limit))
        lim = platform.wheel_speed_limit
        if (w >= lim and tau > 0.0) or (w <= -lim and tau < 0.0):
            tau = 0.0
        friction = -visc * w - coul * np.tanh(w / COULOMB_SMOOTHING)
        fx = fy = tz = 0.0
        if not floor.flat:
            c, s = np.cos(xx[2]), np.sin(xx[2])
            r = pads @ np.array([[c, s], [-s, c]])
            gx, gy = floor.gradient(xx[0] + r[:, 0], xx[1] + r[:, 1])
            share = platform.mass * GRAVITY / len(pads)
            px, py = -share * np.asarray(gx), -share * np.asarray(gy)
            fx, fy = float(px.sum()), float(py.sum())
            tz = float(np.sum(r[:, 0] * py - r[:, 1] * px))
        uu = u.copy()
        uu[0] = tau
        return _dyn.xdot(xx, uu, platform, (fx, fy, tz, friction))

    xs = np.array(x, dtype=float)
    for u in u_steps:
        k1 = f(xs, u)
        k2 = f(xs + 0.5 * dt * k1, u)
        k3 = f(xs + 0.5 * dt * k2, u)
        k4 = f(xs + dt * k3, u)
        xs = xs + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return xs
