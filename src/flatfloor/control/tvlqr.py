"""Time-varying LQR about a planned trajectory of the relaxed model (docs/design.md §4).

The relaxed model treats every thruster as a continuous force (possibly negative: the
allocation, :mod:`flatfloor.control.allocation`, turns a negative request on one thruster into
a positive one on thrusters that give the same wrench). The controller runs at a fixed period
h and holds its output over the period, so it is designed on the exact zero-order-hold
discretisation of the linearisation about the plan:

- at each controller tick t_k = t0 + k h (k = 0 … M−1, M = ⌈duration / h⌉) the Jacobians
  A(t_k), B(t_k) of the one dynamics definition (:func:`flatfloor.model.dynamics.jacobians`)
  at (x_ref(t_k), u_ref(t_k));
- A_d = e^{A h}, B_d = ∫_0^h e^{A s} ds B, both read off the augmented exponential
  exp([[A, B], [0, 0]] h);
- the discrete Riccati recursion backwards from P_M = Q_f::

      K_k = (R + B_dᵀ P_{k+1} B_d)⁻¹ B_dᵀ P_{k+1} A_d
      P_k = Q + A_dᵀ P_{k+1} (A_d − B_d K_k)

The control law is ``u = u_ref(t) − K_k · (x̂ ⊖ x_ref(t))`` with ⊖ the state difference whose
heading is wrapped (:func:`flatfloor.model.se2.diff`) and K_k the gain of the tick at or before
t. After the plan (t ≥ t_M) the controller regulates to the final state with the
infinite-horizon discrete LQR about it (:func:`scipy.linalg.solve_discrete_are`); its
input there is the hover input (zero for a rest state, else u_ref(tf)). By default the
terminal weight Q_f is that LQR's cost-to-go, so the gains run smoothly into the hold.

Weights (Bryson's rule, ``controller:`` config)
-----------------------------------------------
Q_ii = 1 / (largest acceptable error of state i)², R_jj = 1 / (largest input j)². Defaults:

==========  ==========  =============================================================
quantity    max         why
==========  ==========  =============================================================
x, y        2 cm        well below the paper's 3.3 cm (flat) and 7.6 cm (floor map)
θ           3°          below the paper's 4.5°; the wheel holds the heading finely
ẋ, ẏ        5 cm/s      a looser velocity weight: the velocity estimate is the noisiest
                        input of the law and one 0.1 s pulse is only 4.5 mm/s
θ̇           10 °/s      likewise for the angular rate
ω_w         31.4 rad/s  half the 62.8 rad/s speed limit: the wheel speed costs almost
                        nothing, just enough to bleed momentum off with the thrusters
                        before the wheel saturates
τ           1.44 N m    the wheel torque limit
f_i         f̄_i (10 N)  the thrust of the thruster
==========  ==========  =============================================================

What they give (ESA platform at rest, 10 Hz): a translational loop of about 2 rad/s with
damping 0.8 (840 N/m and 700 N s/m per axis): the ~2 N of a 10⁻³ floor slope leaves ~3 mm,
and millimetre-level estimation noise asks for 1–2 N, a fraction of a pulse per period.

They were chosen on closed-loop runs of the planned 200 s circle (truth plant at 1 kHz, Σ∆
modulator, binary thrusters, a Kalman filter on the paper's sensor noise): mean e_xy about
2.4 mm on the flat floor and 3.5 mm on the default map (3.7 mm with a few per cent of mass,
inertia and thrust error, 3° thruster misalignment and 20 ms valve delay), e_θ about 0.2°,
about 5 firings/s. Tighter weights (1 cm, 1°, 1 cm/s, 1°/s) gain only a few tenths of a
millimetre for 70 % more impulse: below ~2 mm the error is the limit cycle of the 1 N s
pulses (4.5 mm/s each), not the gains. Every maximum is a ``controller:`` key of the
TVLQR's type (:class:`~flatfloor.config.TVLQRConfig`: ``max_position_error``, …); ``q``, ``r``
and ``qf`` set the diagonals directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from flatfloor.config import (
    ControllerBase,
    LqrWeightsConfig,
    TVLQRConfig,
    builtin_settings,
)
from flatfloor.control.trajectory import Trajectory
from flatfloor.model.dynamics import jacobians
from flatfloor.model.platform import NX, Platform
from flatfloor.model.se2 import diff

Array = NDArray[np.float64]

_TICK_TOLERANCE = 1e-6
"""Fraction of a period by which a time may fall short of a tick and still count as that tick
(at 10 Hz, t = 0.3 s gives 0.3 / 0.1 = 2.9999999999999996 in floating point: tick 3)."""

_REST_TOLERANCE = 1e-9
"""Largest body velocity [m/s, rad/s] of a state that counts as at rest."""


@dataclass(frozen=True)
class LqrWeights:
    """Diagonal LQR weights.

    Attributes
    ----------
    q : ndarray, shape (7,) — state weights [1/m², 1/m², 1/rad², 1/(m/s)², …, 1/(rad/s)²]
    r : ndarray, shape (nu,) — input weights [1/(N m)², 1/N², …]
    qf : ndarray, shape (7,), or None — terminal weights; None: the hold LQR's cost-to-go
    """

    q: Array
    r: Array
    qf: Array | None


def bryson_weights(cfg: LqrWeightsConfig, input_scales: ArrayLike) -> LqrWeights:
    """Q, R and Q_f of a controller config: the given diagonals, else Bryson's rule,
    Q_ii = 1 / (the config's largest acceptable error i)², R_jj = 1 / input_scales_j².

    Parameters
    ----------
    cfg : the ``controller:`` section (its ``q``, ``r``, ``qf`` and ``max_*`` keys)
    input_scales : shape (m,) — the largest acceptable value of each design input

    Raises
    ------
    ValueError : a given diagonal has the wrong length, or R has a zero entry (R must be
        positive definite).
    """
    pos, vel = cfg.max_position_error, cfg.max_velocity_error
    ang, rate = math.radians(cfg.max_heading_error_deg), math.radians(
        cfg.max_angular_rate_error_deg
    )
    bryson_q = 1.0 / np.array([pos, pos, ang, vel, vel, rate, cfg.max_wheel_speed_error]) ** 2
    bryson_r = 1.0 / np.asarray(input_scales, dtype=float) ** 2

    def diagonal(value: list[float], n: int, key: str) -> Array:
        if len(value) != n:
            raise ValueError(f"controller.{key}: expected {n} values, got {len(value)}")
        return np.array(value, dtype=float)

    q = diagonal(cfg.q, NX, "q") if cfg.q is not None else bryson_q
    r = diagonal(cfg.r, bryson_r.size, "r") if cfg.r is not None else bryson_r
    if np.any(r <= 0):
        raise ValueError("controller.r: every entry must be positive (R must be invertible)")
    qf = diagonal(cfg.qf, NX, "qf") if cfg.qf is not None else None
    return LqrWeights(q=q, r=r, qf=qf)


def lqr_weights(platform: Platform, cfg: TVLQRConfig) -> LqrWeights:
    """Q, R and Q_f of the TVLQR (:func:`bryson_weights`), R over [τ, f_0 … f_{n-1}]: the
    wheel torque limit and each thruster's thrust unless ``max_wheel_torque`` /
    ``max_thrust`` are given.

    Raises
    ------
    ValueError : as :func:`bryson_weights`.
    """
    max_thrust = (
        np.full(platform.n_thrusters, cfg.max_thrust)
        if cfg.max_thrust is not None
        else np.asarray(platform.forces, dtype=float)
    )
    max_torque = (
        cfg.max_wheel_torque if cfg.max_wheel_torque is not None else platform.wheel_torque_limit
    )
    return bryson_weights(cfg, np.concatenate(([max_torque], max_thrust)))


def discretise(a: ArrayLike, b: ArrayLike, period_s: float) -> tuple[Array, Array]:
    """Exact zero-order-hold discretisation of ẋ = A x + B u over ``period_s``.

    A_d = e^{A h} and B_d = ∫_0^h e^{A s} ds B from the exponential of the augmented matrix
    [[A, B], [0, 0]] h.

    Parameters
    ----------
    a : shape (..., n, n); b : shape (..., n, m) — one system or a stack of them
    period_s : h [s]

    Returns
    -------
    (A_d, B_d) with the shapes of (a, b).

    The platform's A is nilpotent (positions integrate velocities, velocities depend on the
    heading only), so the augmented matrix is too and its exponential series ends after a few
    terms: it is then summed exactly, which is ~10 times faster than
    :func:`scipy.linalg.expm` on a stack. Any other A goes to :func:`scipy.linalg.expm`.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    h = float(period_s)
    series = _nilpotent_zoh(a, b, h)
    if series is not None:
        return series
    n, m = a.shape[-1], b.shape[-1]
    aug = np.zeros((*a.shape[:-2], n + m, n + m))
    aug[..., :n, :n] = a * h
    aug[..., :n, n:] = b * h
    out = scipy.linalg.expm(aug)
    return out[..., :n, :n], out[..., :n, n:]


def _nilpotent_zoh(a: Array, b: Array, h: float) -> tuple[Array, Array] | None:
    """The augmented exponential's series when A is nilpotent, else None.

    The powers of [[A, B], [0, 0]] h are [[Aᵏ hᵏ, Aᵏ⁻¹ B hᵏ], [0, 0]], so
    A_d = Σ Aᵏ hᵏ / k! and B_d = Σ Aᵏ hᵏ⁺¹ / (k + 1)! · B; both sums end once a power of A is
    exactly zero (at the latest at k = n for an n × n nilpotent A).
    """
    n = a.shape[-1]
    eye = np.broadcast_to(np.eye(n), a.shape)
    a_d = eye.copy()
    phi = eye * h
    power = eye  # A^k h^k / k!
    for k in range(1, n + 1):
        power = (power @ a) * (h / k)
        if not power.any():
            return a_d, phi @ b
        a_d = a_d + power
        phi = phi + power * (h / (k + 1))
    return None


def _gain(a: Array, b: Array, p: Array, r: Array) -> Array:
    """(R + Bᵀ P B)⁻¹ Bᵀ P A, shape (m, n)."""
    pb = p @ b
    return np.linalg.solve(r + b.T @ pb, pb.T @ a)


def riccati_backward(
    a_d: Array, b_d: Array, q: Array, r: Array, p_final: Array
) -> tuple[Array, Array]:
    """The discrete Riccati recursion backwards over a stack of systems.

    ``K_k = (R + BᵀPB)⁻¹ BᵀPA`` and ``P_k = Q + Aᵀ P (A − B K_k)`` with P = P_{k+1}, computed
    in the equivalent form (R invertible, by the matrix inversion lemma)::

        X_k = (I + P G_k)⁻¹ P A,   G_k = B R⁻¹ Bᵀ,   P_k = Q + Aᵀ X_k,   K_k = R⁻¹ Bᵀ X_k

    so that the sequential loop only solves n × n systems and every K_k comes afterwards from
    one stacked product.

    Parameters
    ----------
    a_d : shape (M, n, n); b_d : shape (M, n, m) — the discrete system of each step
    q : shape (n, n); r : shape (m, m), positive definite — stage weights
    p_final : shape (n, n) — terminal weight P_M

    Returns
    -------
    gains : shape (M, m, n) — K_k
    p0 : shape (n, n) — P_0, the cost-to-go at the first step
    """
    r_inv_bt = np.linalg.solve(r, np.swapaxes(b_d, 1, 2))  # R⁻¹ Bᵀ, shape (M, m, n)
    g = b_d @ r_inv_bt  # B R⁻¹ Bᵀ, shape (M, n, n)
    try:
        x, p = _riccati_sweep(np.ascontiguousarray(a_d, dtype=float), np.ascontiguousarray(g),
                              np.ascontiguousarray(q, dtype=float),
                              np.array(p_final, dtype=float))
    except np.linalg.LinAlgError as e:
        raise np.linalg.LinAlgError(f"Riccati recursion: singular I + P G ({e})") from None
    return r_inv_bt @ x, p


@numba.njit(cache=True)
def _riccati_sweep(a_d: Array, g: Array, q: Array, p_final: Array) -> tuple[Array, Array]:
    """The sequential part of :func:`riccati_backward`: X_k for k = M − 1 … 0, shape
    (M, n, n), and P_0 (compiled: the same BLAS and LAPACK calls as numpy's, ~4 times
    faster on the platform's 7 × 7 systems than the loop in Python)."""
    steps, n = a_d.shape[0], a_d.shape[1]
    x = np.empty((steps, n, n))
    eye = np.eye(n)
    p = p_final.copy()
    for k in range(steps - 1, -1, -1):
        a = a_d[k]
        xk = np.linalg.solve(eye + p @ g[k], p @ a)
        p = a.T @ xk
        p = (p + p.T) * 0.5 + q
        x[k] = xk
    return x, p


def is_rest(x: ArrayLike) -> bool:
    """True when the body's velocities (ẋ, ẏ, θ̇) of state x are zero (the wheel may spin)."""
    v = np.asarray(x, dtype=float)[3:6]
    return bool(np.all(np.abs(v) <= _REST_TOLERANCE))


class TVLQR:
    """A time-varying LQR tracking a planned trajectory (build it with :func:`tvlqr`).

    Attributes
    ----------
    trajectory : the plan tracked
    platform : the model the gains were designed for
    period_s : controller period h [s]
    times : ndarray, shape (M,) — controller ticks t_k = t0 + k h [s]
    gains : ndarray, shape (M, nu, 7) — K_k, applied on [t_k, t_k + h)
    weights : the Q, R, Q_f used
    hold_state : ndarray, shape (7,) — the final state regulated to after the plan
    hold_input : ndarray, shape (nu,) — the input there (zero for a rest state)
    hold_gain : ndarray, shape (nu, 7) — the infinite-horizon gain about the hold state
    hold_cost : ndarray, shape (7, 7) — its cost-to-go (the default Q_f)
    input_map : ndarray, shape (nu, m), or None — the gains act on m design inputs v, and
        the feedback is u = T v (:func:`design`); None: on u itself (T = I, m = nu)
    """

    def __init__(
        self,
        trajectory: Trajectory,
        platform: Platform,
        period_s: float,
        times: Array,
        gains: Array,
        weights: LqrWeights,
        hold_state: Array,
        hold_input: Array,
        hold_gain: Array,
        hold_cost: Array,
        tick_states: Array | None = None,
        tick_inputs: Array | None = None,
        input_map: Array | None = None,
    ) -> None:
        self.trajectory = trajectory
        self.platform = platform
        self.period_s = float(period_s)
        self.times = times
        self.gains = gains
        self.weights = weights
        self.hold_state = hold_state
        self.hold_input = hold_input
        self.hold_gain = hold_gain
        self.hold_cost = hold_cost
        self.input_map = input_map
        # the reference at the ticks (where step is normally called), evaluated once
        self._tick_x = trajectory.state(times) if tick_states is None else tick_states
        self._tick_u = trajectory.input(times) if tick_inputs is None else tick_inputs
        for arr in (times, gains, hold_state, hold_input, hold_gain, hold_cost, self._tick_x,
                    self._tick_u, *(() if input_map is None else (input_map,))):
            arr.setflags(write=False)
        self._t0 = float(times[0])
        self._m = int(times.size)
        self._on_tick = _TICK_TOLERANCE * self.period_s

    def tick(self, t: float) -> int:
        """Index of the gain applied at time t: the tick at or before t, clamped to 0 before
        the plan; M (``len(times)``) after the last tick's period (the hold)."""
        k = math.floor((t - self._t0) / self.period_s + _TICK_TOLERANCE)
        return min(max(k, 0), self._m)

    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """(x_ref, u_ref, K) used at time t: shapes (7,), (nu,), (m, 7) (m = nu without an
        :attr:`input_map`)."""
        k = self.tick(t)
        if k >= self._m:
            return self.hold_state, self.hold_input, self.hold_gain
        if abs(t - self.times[k]) <= self._on_tick:
            return self._tick_x[k], self._tick_u[k], self.gains[k]
        return self.trajectory.state(t), self.trajectory.input(t), self.gains[k]

    def step(self, t: float, x_hat: ArrayLike) -> Array:
        """The relaxed-model control to hold over [t, t + h).

        Parameters
        ----------
        t : time [s]
        x_hat : shape (7,) — state estimate [x, y, θ, ẋ, ẏ, θ̇, ω_w]
            [m, m, rad, m/s, m/s, rad/s, rad/s]

        Returns
        -------
        ndarray, shape (nu,) — u = u_ref(t) − T K(t)·(x̂ ⊖ x_ref(t)) = [τ, f_0 … f_{n-1}]
        [N m, N …] (T the :attr:`input_map`, or I); thruster forces may be negative or
        above their thrust (the allocation and the modulator deal with that).
        """
        x_ref, u_ref, k = self.reference(t)
        v = k @ diff(x_hat, x_ref)
        return u_ref - (v if self.input_map is None else self.input_map @ v)

    def with_input_map(self, input_map: ArrayLike) -> TVLQR:
        """The same gains acting through another input map T (shape (nu, m)), without a
        Riccati pass: right for a T that gives the same B T as this one's (e.g. another
        least-norm map of the body wrench onto fewer thrusters, when the dynamics see the
        thrusters only through the wrench they give).

        Raises
        ------
        ValueError : this LQR has no input map, or T's shape is not its map's.
        """
        t_map = np.array(input_map, dtype=float)
        if self.input_map is None:
            raise ValueError("this LQR acts on the inputs themselves: re-design it instead")
        if t_map.shape != self.input_map.shape:
            raise ValueError(f"the input map must have shape {self.input_map.shape}, got "
                             f"{t_map.shape}")
        return TVLQR(self.trajectory, self.platform, self.period_s, self.times, self.gains,
                     self.weights, self.hold_state, self.hold_input, self.hold_gain,
                     self.hold_cost, self._tick_x, self._tick_u, t_map)

    def reset(self) -> None:
        """No state: the controller is a pure function of (t, x̂). Present for the node API."""


def tvlqr(
    trajectory: Trajectory,
    platform: Platform,
    cfg: ControllerBase | None = None,
    period_s: float | None = None,
) -> TVLQR:
    """Design the time-varying LQR about a plan.

    Parameters
    ----------
    trajectory : the plan (relaxed model: continuous thrusters)
    platform : the controller's model of the platform
    cfg : ``controller:`` settings (Q, R, Q_f diagonals or Bryson maxima): a
        :class:`~flatfloor.config.TVLQRConfig`, default its defaults (the section of a
        plug-in derived from :class:`TVLQR`: its ``params`` are the TVLQR's keys)
    period_s : controller period h [s]; default 1 / ``cfg.rate``

    Returns
    -------
    TVLQR — gains at every tick t0 + k h, k = 0 … ⌈duration / h⌉ − 1.

    Raises
    ------
    ValueError : the trajectory's input size is not the platform's, a weight diagonal has
        the wrong length, the period is not positive, or ``params`` that are not the TVLQR's
        keys.
    """
    cfg = builtin_settings(TVLQRConfig, cfg)
    h = float(period_s) if period_s is not None else 1.0 / cfg.rate
    return design(trajectory, platform, lqr_weights(platform, cfg), h)


def design(
    trajectory: Trajectory,
    platform: Platform,
    weights: LqrWeights,
    period_s: float,
    input_map: ArrayLike | None = None,
    terminal_cost: ArrayLike | None = None,
) -> TVLQR:
    """The time-varying LQR about a plan for given weights (what :func:`tvlqr` builds).

    Parameters
    ----------
    trajectory : the plan (relaxed model: continuous thrusters)
    platform : the controller's model of the platform
    weights : Q, R (over the design inputs) and Q_f
    period_s : controller period h [s]
    input_map : shape (nu, m) — T: the gains are designed for m inputs v with u = T v
        (B becomes B T), e.g. a body wrench instead of the n thruster forces; default I
    terminal_cost : shape (7, 7) — P_M for a plan that hands over to another controller at
        its end (a re-plan): the hold LQR is then not solved, and the hold is the last
        tick's gain; default the hold LQR's cost-to-go (or ``weights.qf``)

    Raises
    ------
    ValueError : the trajectory's input size is not the platform's, R or T have the wrong
        size, or the period is not positive.
    """
    h = float(period_s)
    if not h > 0 or not math.isfinite(h):
        raise ValueError(f"the controller period must be positive, got {period_s!r}")
    if trajectory.nu != platform.nu:
        raise ValueError(
            f"the trajectory has {trajectory.nu} inputs, the platform {platform.nu}"
        )
    t_map = None if input_map is None else np.array(input_map, dtype=float)
    m_in = platform.nu if t_map is None else t_map.shape[1]
    if t_map is not None and t_map.shape != (platform.nu, m_in):
        raise ValueError(f"the input map must have {platform.nu} rows, got {t_map.shape}")
    if weights.r.shape != (m_in,):
        raise ValueError(f"R must have {m_in} entries, got {weights.r.shape[0]}")
    q, r = np.diag(weights.q), np.diag(weights.r)

    def mapped(b: Array) -> Array:
        return b if t_map is None else b @ t_map

    # the hold about the final state: infinite-horizon discrete LQR
    x_f = np.array(trajectory.x[-1], dtype=float)
    u_f = np.zeros(platform.nu) if is_rest(x_f) else np.array(trajectory.u[-1], dtype=float)
    a_f, b_f = discretise(*jacobians(x_f, u_f, platform), h)
    b_f = mapped(b_f)
    if terminal_cost is None:
        p_hold = scipy.linalg.solve_discrete_are(a_f, b_f, q, r)
        p_hold = 0.5 * (p_hold + p_hold.T)
    else:
        p_hold = np.array(terminal_cost, dtype=float)
    k_hold = _gain(a_f, b_f, p_hold, r)

    # linearise and discretise at every tick, then the recursion backwards
    m = max(1, math.ceil(trajectory.duration / h - _TICK_TOLERANCE))
    times = trajectory.t0 + h * np.arange(m)
    xs = trajectory.state(times)
    us = trajectory.input(times)
    a_d, b_d = discretise(*jacobians(xs, us, platform), h)
    p_final = np.diag(weights.qf) if weights.qf is not None and terminal_cost is None else p_hold
    gains, _ = riccati_backward(a_d, mapped(b_d), q, r, p_final)
    return TVLQR(trajectory, platform, h, times, gains, weights, x_f, u_f, k_hold, p_hold, xs,
                 us, t_map)
