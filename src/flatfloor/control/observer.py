"""Kalman filter observer on the 7-state platform model (docs/design.md §4, paper eqs. (1) and (3)).

State ``x = [x, y, θ, ẋ, ẏ, θ̇, ω_w]`` in [m, m, rad, m/s, m/s, rad/s, rad/s]; the heading
estimate is kept wrapped into [−π, π).

Timing contract
---------------
The tracker calls the filter once per controller tick ``t_k``::

    x_hat = kf.step(t_k, y, y_time, u_sent)    # u_sent = u_{k-1}, the command sent at t_{k-1}
    u_k = controller.step(t_k, x_hat)           # then sent, and held over [t_k, t_{k+1})

    t_{k-1}                 t_k
       |------ u_{k-1} ------|
       x̂(t_{k-1})           x̂(t_k) = what step returns

``u_sent`` is the command that was applied over the interval that ends at ``t``, i.e. over
``[t_prev, t)`` where ``t_prev`` is the time of the previous call (or of :meth:`reset`). It is
``[τ, f_0 … f_{n-1}]`` in [N m, N …]: the wheel torque commanded and the *binary* thrusts as
forces (``platform.forces[i]`` when valve i was commanded open, 0 when closed), not the
continuous request. On the first call after ``reset(x0, t0=t_0)`` with ``t = t_0`` the interval
is empty and ``u_sent`` is not used (pass zeros).

``y`` is the latest measurement, shape (7,) — ``MocapPose.as_vector()`` followed by the wheel
encoder speed (:class:`MeasurementSync` pairs the two at one time stamp) — or None when
nothing new arrived. ``y_time`` [s] is when it was *taken* (``stamp_ns · 1e-9``); None means
``t``. A measurement taken before ``t`` (latency) is fused at its own time: the filter keeps
``cfg.history`` seconds of (time, state, covariance, command, transition) and rolls back to
``y_time``, updates there and carries the correction forward through the stored transitions
of the commands actually sent since. A measurement whose time stamp has already been seen is
ignored, so passing the latest value on the topic at every tick is safe.

Model
-----
Prediction over an interval of length h with the command held: the dynamics
(:mod:`flatfloor.model.dynamics`, one definition) are linearised about the state at the start
of the interval, ``ẋ ≈ f(x̄, u) + A (x − x̄)`` with ``A = ∂f/∂x`` and ``B(θ̄) = ∂f/∂u`` from
:func:`~flatfloor.model.dynamics.jacobians` and ``f = A₀ x̄ + B(θ̄) u`` (eq. (1); A₀ the
constant kinematic part), and this affine system is integrated exactly (zero-order hold)::

    x̂⁺ = x̄ + G f,     F = e^{A h},     G = ∫₀ʰ e^{A s} ds
    P⁺ = F P Fᵀ + Q

A is nilpotent (A⁴ = 0), so the series of F and G end after four terms and are exact. The
local linearisation keeps the first-order effect of the rotation during the interval on the
thrust direction; over 0.1 s it agrees with :func:`~flatfloor.model.dynamics.rk4_step` to
1e-7 in position, heading, rates and wheel speed and to 1e-5 m/s in velocity at the
platform's 30°/s (the neglected second-order rotation), against a process noise of ~1e-3 m/s
per period. The wheel torque used is the command clipped to the platform's torque limit and
to what keeps the wheel within its speed limit (the motor delivers no more), so a saturated
wheel does not make the prediction run away and the encoder's readings are not gated out.

A delayed measurement's correction is carried forward through the stored intervals with
their stored transitions, ``x_{k+1} = m_k ⊕ F_k (x_k ⊖ x̄_k)`` and ``P_{k+1} = F_k P_k F_kᵀ +
Q_k``: exact for the linear model, first order in the correction here (~1e-4 of a standard
deviation from re-running the prediction), and a few µs per interval instead of a new
linearisation.

Process noise (``observer:`` config): disturbances held constant over each interval, entering
like inputs, so ``Q = G M Gᵀ`` with ::

    M = B diag(σ_τ², (e f_0)², …, (e f_{n-1})²) Bᵀ + diag(0, 0, 0, σ_a², σ_a², σ_α², 0)

- σ_a ``accel_noise`` = 0.01 m/s²: unmodelled world-frame acceleration. The ORGL floor's
  0.8 mm peak-to-peak over metre-scale features is a slope of ~1e-3, i.e. g·1e-3 ≈ 1e-2 m/s².
- σ_α ``angular_accel_noise`` = 1e-3 rad/s² (≈ 0.012 N m on the body): a smooth floor makes
  almost no torque on three symmetric pads; this covers residual torques.
- e ``thruster_force_error`` = 5 % of each *open* thruster's force (the ESA thrusters measure
  10.36 N against a nominal 10 N; valve timing adds to it), so Q grows with the firings.
- σ_τ ``wheel_torque_noise`` = 0.005 N m: wheel bearing friction and motor-constant error
  (acts on the wheel and, as a reaction, on the body).

These are zero-mean white stand-ins for disturbances that are really slow (a slope is a bias
along the path); the measurements at 10 Hz keep the resulting lag small. Each is held over
one prediction interval, so Q scales with h²; an interval split by a measurement taken
between two ticks gets the noise of each part.

Measurement (eq. (3)): ``y = x + v``, H = I, ``R = diag(σ_p², σ_p², σ_θ², σ_v², σ_v², σ_ω²,
σ_w²)`` from the ``sensors:`` σ's. The heading innovation is wrapped. Update with the optimal
gain ``K = P S⁻¹``, ``S = P + R``, and ``P⁺ = (I − K) P = R S⁻¹ P`` (symmetrised).

Partial measurements: the components of y that are not finite are not measured. A pose-only
sample (a ``geometry_msgs/PoseStamped`` decodes to a :class:`MocapPose` with NaN velocity and
angular velocity; a missing encoder joint gives a NaN wheel speed) is fused on its finite
components f: H = the rows f of I, ``S = P_ff + R_ff``, ``K = P[:, f] S⁻¹``, ``x⁺ = x + K ν_f``,
``P⁺ = (I − K H) P`` (symmetrised). The velocities are then estimated from the pose through
the model. A full measurement takes the H = I path above, unchanged.

Gating: a measurement whose Mahalanobis distance ``ν_fᵀ S⁻¹ ν_f`` exceeds the chi-square
quantile at ``1 − cfg.gate_probability`` for as many degrees of freedom as it has finite
components (7 for a full measurement, 4 for a pose with the wheel speed, …;
:meth:`KalmanFilter.gate_for`), or that has no finite component at all, is rejected and
counted (:attr:`KalmanFilter.rejected`); the step is then prediction-only. Between the gate
and ``cfg.soft_gate`` times it, the prior is inflated to put the innovation on the gate and
the measurement is fused (:attr:`KalmanFilter.inflated`). If ``cfg.max_rejections``
measurements with finite components in a row are rejected, the filter concludes that its own
estimate is what is wrong and re-initialises from the measurement: x̂ = y and P = R on the
finite components, the prior (and its covariance) on the others, uncorrelated (counted in
:attr:`KalmanFilter.reinitialised`). The initial estimate is the one given to
:meth:`KalmanFilter.reset`, not a measurement.

Speed: a step costs ~30–50 µs (the Jacobians from :mod:`flatfloor.model.dynamics` are a third
of it); the 7 × 7 linear algebra runs in small numba kernels cached on disk, compiled once on
first use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtri  # chi2.isf of scipy.stats, without its import time

from flatfloor.config import KalmanConfig, ObserverBase, SensorsConfig, builtin_settings
from flatfloor.messages.types import MocapPose, WheelEncoder
from flatfloor.model.dynamics import jacobians
from flatfloor.model.platform import NX, Platform
from flatfloor.model.se2 import wrap

Array = NDArray[np.float64]

TIME_TOLERANCE_S = 1e-6
"""Two times closer than this [s] are the same instant (time stamps are integer ns)."""

MIN_VARIANCE = 1e-12
"""Floor on each measurement variance, so a σ of 0 in the config keeps R invertible."""


def measurement_covariance(cfg: SensorsConfig) -> Array:
    """R of the 7-vector measurement [x, y, θ, ẋ, ẏ, θ̇, ω_w], shape (7, 7), SI units."""
    sig = np.array(
        [
            cfg.sigma_position,
            cfg.sigma_position,
            math.radians(cfg.sigma_angle_deg),
            cfg.sigma_velocity,
            cfg.sigma_velocity,
            cfg.sigma_angular_velocity,
            cfg.sigma_wheel,
        ]
    )
    return np.diag(np.maximum(sig**2, MIN_VARIANCE))


# ----------------------------------------------------------------------------- kernels
# The filter's linear algebra on 7 × 7 matrices, compiled. With numpy each of the ~40 small
# matrix operations of a step costs 1–2 µs of call overhead, more than its arithmetic. Plain
# loops only (no BLAS/LAPACK wrappers), which keeps numba's one-off compile time short.


@numba.njit(cache=True)
def _wrap(a: float) -> float:  # pragma: no cover - compiled
    """:func:`flatfloor.model.se2.wrap` of one angle [rad], into [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True)
def _mm(a: Array, b: Array) -> Array:  # pragma: no cover - compiled
    """a @ b."""
    n, k = a.shape
    m = b.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for j in range(k):
            aij = a[i, j]
            for c in range(m):
                out[i, c] += aij * b[j, c]
    return out


@numba.njit(cache=True)
def _mmt(a: Array, b: Array) -> Array:  # pragma: no cover - compiled
    """a @ b.T."""
    n, k = a.shape
    m = b.shape[0]
    out = np.empty((n, m))
    for i in range(n):
        for c in range(m):
            acc = 0.0
            for j in range(k):
                acc += a[i, j] * b[c, j]
            out[i, c] = acc
    return out


@numba.njit(cache=True)
def _mv(a: Array, v: Array) -> Array:  # pragma: no cover - compiled
    """a @ v."""
    n, k = a.shape
    out = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(k):
            acc += a[i, j] * v[j]
        out[i] = acc
    return out


@numba.njit(cache=True)
def _sandwich(f: Array, p: Array, q: Array) -> Array:  # pragma: no cover - compiled
    """f p fᵀ + q, symmetrised."""
    out = _mmt(_mm(f, p), f) + q
    return 0.5 * (out + out.T)


@numba.njit(cache=True)
def _spd_inverse(s: Array) -> tuple[Array, bool]:  # pragma: no cover - compiled
    """Inverse of a symmetric positive-definite matrix by Cholesky, and whether s was one."""
    n = s.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        d = s[j, j]
        for k in range(j):
            d -= low[j, k] * low[j, k]
        if not d > 0.0:
            return low, False
        low[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            v = s[i, j]
            for k in range(j):
                v -= low[i, k] * low[j, k]
            low[i, j] = v / low[j, j]
    inv_low = np.zeros((n, n))  # L⁻¹, lower triangular
    for j in range(n):
        inv_low[j, j] = 1.0 / low[j, j]
        for i in range(j + 1, n):
            v = 0.0
            for k in range(j, i):
                v -= low[i, k] * inv_low[k, j]
            inv_low[i, j] = v / low[i, i]
    out = np.empty((n, n))  # S⁻¹ = L⁻ᵀ L⁻¹
    for i in range(n):
        for j in range(i, n):
            v = 0.0
            for k in range(j, n):
                v += inv_low[k, i] * inv_low[k, j]
            out[i, j] = v
            out[j, i] = v
    return out, True


@numba.njit(cache=True)
def _predict_kernel(
    x: Array,
    p: Array,
    u: Array,
    a: Array,
    b: Array,
    a0: Array,
    h: float,
    m_const: Array,
    force_err2: float,
    torque_var: float,
) -> tuple[Array, Array, Array, Array]:  # pragma: no cover - compiled
    """Mean, F, Q and covariance at the end of an interval h from (x, p) under u held.

    ẋ ≈ f + A (x − x̄), f = A₀ x̄ + B u, integrated exactly: A⁴ = 0, so
    G = ∫₀ʰ e^{As} ds = h (I + Ah/2 + (Ah)²/6 + (Ah)³/24) and F = e^{Ah} = I + A G.
    """
    n = x.shape[0]
    fx = _mv(a0, x) + _mv(b, u)
    eye = np.eye(n)
    ah = a * h
    g = h * (eye + _mm(ah, eye / 2.0 + _mm(ah, eye / 6.0 + ah / 24.0)))
    f = eye + _mm(a, g)
    m = x + _mv(g, fx)
    m[2] = _wrap(m[2])
    s2 = force_err2 * u * u
    s2[0] = torque_var
    q = _sandwich(g, _mmt(b * s2, b) + m_const, np.zeros((n, n)))
    return m, f, q, _sandwich(f, p, q)


@numba.njit(cache=True)
def _carry_kernel(
    x: Array, lin: Array, m: Array, f: Array, q: Array, p: Array
) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """A stored interval applied to a corrected start: m ⊕ F (x ⊖ lin), F p Fᵀ + Q."""
    d = x - lin
    d[2] = _wrap(d[2])
    xn = m + _mv(f, d)
    xn[2] = _wrap(xn[2])
    return xn, _sandwich(f, p, q)


@numba.njit(cache=True)
def _update_kernel(
    x: Array, p: Array, y: Array, r: Array
) -> tuple[Array, Array, float]:  # pragma: no cover - compiled
    """Kalman update with H = I: (x⁺, P⁺, νᵀ S⁻¹ ν). The distance is NaN if y is not finite
    (and infinite if S is not positive definite); x and P are then returned unchanged. A y with
    some finite entries goes to :func:`_update_partial_kernel` instead.

    K = P S⁻¹, S = P + R; P⁺ = (I − K) P = R S⁻¹ P (symmetrised); ν has its heading wrapped.
    """
    for i in range(y.shape[0]):
        if not math.isfinite(y[i]):
            return x, p, math.nan
    s_inv, ok = _spd_inverse(p + r)
    if not ok:
        return x, p, math.inf
    nu = y - x
    nu[2] = _wrap(nu[2])
    w = _mv(s_inv, nu)
    d2 = 0.0
    for i in range(nu.shape[0]):
        d2 += nu[i] * w[i]
    xn = x + _mv(p, w)
    xn[2] = _wrap(xn[2])
    pn = _mm(_mm(r, s_inv), p)
    return xn, 0.5 * (pn + pn.T), d2


@numba.njit(cache=True)
def _update_partial_kernel(
    x: Array, p: Array, y: Array, r: Array, idx: NDArray[np.int64]
) -> tuple[Array, Array, float]:  # pragma: no cover - compiled
    """Kalman update with the components ``idx`` of y only (H = the rows ``idx`` of I):
    (x⁺, P⁺, ν_fᵀ S⁻¹ ν_f); the distance is infinite (x, P unchanged) if S is not positive
    definite.

    S = P_ff + R_ff, K = P[:, f] S⁻¹, ν_f = y_f − x_f (heading wrapped), x⁺ = x + K ν_f,
    P⁺ = (I − K H) P = P − P[:, f] S⁻¹ P[f, :] (symmetrised).
    """
    n = x.shape[0]
    m = idx.shape[0]
    s = np.empty((m, m))
    pcol = np.empty((n, m))  # P[:, f] = P Hᵀ
    nu = np.empty(m)
    for a in range(m):
        ia = idx[a]
        for b in range(m):
            s[a, b] = p[ia, idx[b]] + r[ia, idx[b]]
        for i in range(n):
            pcol[i, a] = p[i, ia]
        v = y[ia] - x[ia]
        if ia == 2:
            v = _wrap(v)
        nu[a] = v
    s_inv, ok = _spd_inverse(s)
    if not ok:
        return x, p, math.inf
    w = _mv(s_inv, nu)
    d2 = 0.0
    for a in range(m):
        d2 += nu[a] * w[a]
    xn = x + _mv(pcol, w)
    xn[2] = _wrap(xn[2])
    gain = _mm(pcol, s_inv)  # K
    pn = p - _mmt(gain, pcol)  # P − K (P Hᵀ)ᵀ = P − K H P
    return xn, 0.5 * (pn + pn.T), d2


@dataclass(slots=True)
class _Node:
    """One instant of the filter's history and the interval that follows it.

    ``x_prior, p_prior``: the prediction at ``t``; ``x, p``: after the measurement taken at
    ``t`` (if any). The interval to the next node is described by the command ``u`` and the
    affine transition ``x_next = m ⊕ F (x ⊖ lin)``, ``P_next = F P Fᵀ + Q`` computed about
    the state ``lin`` it was first predicted from (None on the newest node).
    """

    t: float
    x_prior: Array
    p_prior: Array
    x: Array
    p: Array
    y: Array | None = None  # measurement fused here
    reinit: bool = False  # the filter was re-initialised from y here
    seen: bool = False  # a measurement stamped at t was processed (fused or rejected)
    u: Array | None = None
    lin: Array | None = None
    m: Array | None = None
    f: Array | None = None
    q: Array | None = None


class KalmanFilter:
    """Kalman filter on [x, y, θ, ẋ, ẏ, θ̇, ω_w] predicting with the commands actually sent.

    See the module documentation for the model, the process noise and the timing contract.

    Parameters
    ----------
    platform : the controller's platform model (inertia, thruster geometry, wheel limits)
    period_s : nominal interval between calls of :meth:`step` [s] (the controller period);
        any interval is handled exactly, this one only bounds the history from below
    sensors_cfg : the ``sensors:`` section; its σ's give R
    cfg : the ``observer:`` section (process noise, gate, history, re-initialisation): a
        :class:`~flatfloor.config.KalmanConfig` (the section of a plug-in derived from
        :class:`KalmanFilter`: its ``params`` are the Kalman filter's keys)
    """

    def __init__(
        self,
        platform: Platform,
        period_s: float,
        sensors_cfg: SensorsConfig,
        cfg: ObserverBase,
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        self.platform = platform
        self.period_s = float(period_s)
        cfg = builtin_settings(KalmanConfig, cfg)
        self.cfg = cfg
        self.nu = platform.nu
        self._r = measurement_covariance(sensors_cfg)
        self._gate = float(chdtri(NX, cfg.gate_probability))  # the χ²(NX) quantile
        self._gates = {NX: self._gate}  # χ² quantile by degrees of freedom (finite entries)
        self._history = max(cfg.history, self.period_s)
        # constant kinematic part of eq. (1): ∂ẋ/∂x with no force applied
        self._a0 = jacobians(np.zeros(NX), np.zeros(self.nu), platform)[0]
        self._m_const = np.diag(
            [0.0, 0.0, 0.0, cfg.accel_noise**2, cfg.accel_noise**2,
             cfg.angular_accel_noise**2, 0.0]
        )
        self._force_err2 = cfg.thruster_force_error**2
        self._torque_var = cfg.wheel_torque_noise**2
        self._tau_limit = platform.wheel_torque_limit
        self._w_limit = platform.wheel_speed_limit
        self._iw = platform.wheel_inertia
        self._nodes: list[_Node] = []
        self._rejected = 0
        self._stale = 0
        self._reinitialised = 0
        self._inflated = 0
        self._consecutive = 0
        self._last_stamp = -math.inf
        self.reset(np.zeros(NX))

    # ------------------------------------------------------------------ public interface

    def reset(self, x0: ArrayLike, P0: ArrayLike | None = None, t0: float = 0.0) -> None:
        """Start over from the estimate ``x0`` at time ``t0``.

        Parameters
        ----------
        x0 : shape (7,) — initial estimate [m, m, rad, m/s, m/s, rad/s, rad/s]
        P0 : shape (7, 7) — its covariance; default R, as if x0 came from one measurement
        t0 : time of x0 [s]
        """
        x = np.array(x0, dtype=float).reshape(NX)
        x[2] = wrap(x[2])
        p = self._r.copy() if P0 is None else np.array(P0, dtype=float).reshape(NX, NX)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(p))):
            raise ValueError("x0 and P0 must be finite")
        p = 0.5 * (p + p.T)
        self._nodes = [_Node(float(t0), x.copy(), p.copy(), x, p)]
        self._rejected = 0
        self._stale = 0
        self._reinitialised = 0
        self._inflated = 0
        self._consecutive = 0
        self._last_stamp = -math.inf

    def step(
        self,
        t: float,
        y: ArrayLike | None,
        y_time: float | None,
        u_sent: ArrayLike,
    ) -> Array:
        """Advance the estimate to time ``t`` and fuse the measurement ``y``, if any.

        Parameters
        ----------
        t : current time [s], not before the previous call
        y : shape (7,) — [x, y, θ, ẋ, ẏ, θ̇, ω_w] measured, or None (prediction only);
            NaN entries are not measured (a pose-only sample has NaN velocities): the finite
            ones are fused
        y_time : when ``y`` was taken [s], in [t − cfg.history, t]; None means ``t``. Older
            measurements are ignored and counted in :attr:`stale`
        u_sent : shape (1 + n,) — [τ, f_0 … f_{n-1}] in [N m, N …], the command held over the
            interval from the previous call to ``t`` (binary thrusts as forces)

        Returns
        -------
        ndarray, shape (7,) — the estimate x̂(t), heading in [−π, π)
        """
        t = float(t)
        last = self._nodes[-1]
        dt = t - last.t
        if dt < -TIME_TOLERANCE_S:
            raise ValueError(f"time went backwards: t = {t} s after {last.t} s")
        u = np.asarray(u_sent, dtype=float)
        if u.shape != (self.nu,):
            raise ValueError(f"u_sent must have shape ({self.nu},), got {u.shape}")
        tau = None
        if y is not None:
            tau = t if y_time is None else float(y_time)
            if tau > t + TIME_TOLERANCE_S:
                raise ValueError(f"measurement taken at {tau} s is after t = {t} s")
            if tau <= last.t + TIME_TOLERANCE_S:
                # taken at or before the previous estimate: fuse it first, then predict on
                self._measure(y, tau)
                y = None
        if dt > TIME_TOLERANCE_S:
            if not math.isfinite(float(u.sum())):
                raise ValueError("u_sent must be finite")
            self._extend(t, u)
        if y is not None and tau is not None:
            self._measure(y, tau)
        self._prune(t)
        return self._nodes[-1].x.copy()

    @property
    def x(self) -> Array:
        """Current estimate, shape (7,) [m, m, rad, m/s, m/s, rad/s, rad/s]."""
        return self._nodes[-1].x.copy()

    @property
    def P(self) -> Array:
        """Covariance of the current estimate, shape (7, 7), SI units squared."""
        return self._nodes[-1].p.copy()

    @property
    def t(self) -> float:
        """Time of the current estimate [s]."""
        return self._nodes[-1].t

    @property
    def rejected(self) -> int:
        """Measurements rejected (no finite component, or gated out) since the last reset."""
        return self._rejected

    @property
    def stale(self) -> int:
        """Measurements ignored because they were taken more than ``cfg.history`` ago."""
        return self._stale

    @property
    def reinitialised(self) -> int:
        """Times the filter re-initialised from a measurement after a run of rejections."""
        return self._reinitialised

    @property
    def inflated(self) -> int:
        """Measurements fused with an inflated prior (beyond the gate, within the soft gate)."""
        return self._inflated

    @property
    def gate(self) -> float:
        """Mahalanobis distance squared above which a full (7-component) measurement is
        rejected; see :meth:`gate_for` for one with fewer finite components."""
        return self._gate

    def gate_for(self, dof: int) -> float:
        """The gate of a measurement with ``dof`` finite components: the χ²(dof) quantile at
        ``1 − cfg.gate_probability`` (:attr:`gate` for a full measurement)."""
        gate = self._gates.get(dof)
        if gate is None:
            if not 1 <= dof <= NX:
                raise ValueError(f"dof must be in [1, {NX}], got {dof}")
            gate = self._gates[dof] = float(chdtri(dof, self.cfg.gate_probability))
        return gate

    @property
    def R(self) -> Array:
        """Measurement covariance, shape (7, 7)."""
        return self._r.copy()

    # ------------------------------------------------------------------ prediction

    def _set_interval(self, node: _Node, u: Array, t_next: float) -> tuple[Array, Array]:
        """Give ``node`` the interval to ``t_next`` under the command ``u``, predicted from
        its current estimate; return the predicted (x, P) at ``t_next``."""
        h = t_next - node.t
        tau = self._wheel_torque(float(u[0]), float(node.x[6]), h)
        u_eff = u
        if tau != u[0]:
            u_eff = u.copy()
            u_eff[0] = tau
        a, b = jacobians(node.x, u_eff, self.platform)
        m, f, q, p = _predict_kernel(
            node.x, node.p, u_eff, a, b, self._a0, h, self._m_const, self._force_err2,
            self._torque_var,
        )
        node.u = u
        node.lin = node.x
        node.m, node.f, node.q = m, f, q
        return m, p

    def _wheel_torque(self, tau: float, w: float, h: float) -> float:
        """The torque the wheel motor delivers [N m]: clipped to its limit and to what keeps
        the wheel speed within its limit over the interval."""
        tau = min(max(tau, -self._tau_limit), self._tau_limit)
        if tau > 0.0:
            tau = min(tau, max((self._w_limit - w) * self._iw / h, 0.0))
        elif tau < 0.0:
            tau = max(tau, min((-self._w_limit - w) * self._iw / h, 0.0))
        return tau

    def _extend(self, t: float, u: Array) -> None:
        """Predict from the newest node to ``t`` under ``u`` and append the new node."""
        x, p = self._set_interval(self._nodes[-1], u.copy(), t)
        self._nodes.append(_Node(t, x, p, x, p))

    def _propagate(self, k: int) -> None:
        """Recompute node k+1's prediction from node k's (corrected) estimate through the
        stored interval: first order in the correction, exact for the linear model."""
        node, nxt = self._nodes[k], self._nodes[k + 1]
        assert node.lin is not None and node.m is not None and node.f is not None
        assert node.q is not None
        nxt.x_prior, nxt.p_prior = _carry_kernel(node.x, node.lin, node.m, node.f, node.q, node.p)

    # ------------------------------------------------------------------ measurement

    def _measure(self, y_in: ArrayLike, tau: float) -> None:
        """Fuse (or reject) a measurement taken at ``tau`` [s], rolling back if needed."""
        if abs(tau - self._last_stamp) <= TIME_TOLERANCE_S:
            return  # the same sample delivered again
        self._last_stamp = tau
        nodes = self._nodes
        if tau < nodes[0].t - TIME_TOLERANCE_S:
            self._stale += 1
            return
        j = len(nodes) - 1
        while nodes[j].t > tau + TIME_TOLERANCE_S:
            j -= 1
        if abs(nodes[j].t - tau) > TIME_TOLERANCE_S:
            j = self._split(j, tau)
        node = nodes[j]
        if node.seen:
            return
        node.seen = True
        y = np.array(y_in, dtype=float).reshape(NX)
        x, p, d2, gate = self._update(node.x_prior, node.p_prior, y)
        if d2 > gate and d2 <= gate * self.cfg.soft_gate:
            # the prediction is worse than its covariance says (model mismatch): inflate the
            # prior so the innovation sits on the gate, and fuse
            x, p, _, _ = self._update(node.x_prior, node.p_prior * (d2 / gate), y)
            self._inflated += 1
            d2 = gate
        if d2 <= gate:
            self._consecutive = 0
            node.y, node.x, node.p = y, x, p
        else:
            self._rejected += 1
            if math.isnan(d2):
                return
            self._consecutive += 1
            if not (0 < self.cfg.max_rejections <= self._consecutive):
                return
            self._consecutive = 0
            self._reinitialised += 1
            node.y = y
            node.reinit = True
            self._fuse(node)
        for k in range(j, len(nodes) - 1):
            self._propagate(k)
            self._fuse(nodes[k + 1])

    def _split(self, j: int, tau: float) -> int:
        """Insert a node at ``tau`` inside the interval after node j; return its index."""
        nodes = self._nodes
        left = nodes[j]
        assert left.u is not None  # tau is before the newest node, so left has an interval
        u = left.u
        t_next = nodes[j + 1].t
        x, p = self._set_interval(left, u, tau)
        new = _Node(tau, x, p, x, p)
        self._set_interval(new, u, t_next)
        nodes.insert(j + 1, new)
        return j + 1

    def _update(self, x: Array, p: Array, y: Array) -> tuple[Array, Array, float, float]:
        """Kalman update with the finite components of y: (x⁺, P⁺, d², gate of its dof).

        A full measurement goes through :func:`_update_kernel` (H = I); one with some
        non-finite entries (a ``geometry_msgs/PoseStamped`` has no velocities) through
        :func:`_update_partial_kernel` with H the rows of I where y is finite; one with no
        finite entry gives d² = NaN and (x, P) unchanged.
        """
        xn, pn, d2 = _update_kernel(x, p, y, self._r)
        if not math.isnan(d2):  # y finite: the full update, as it always was
            return xn, pn, d2, self._gate
        idx = np.flatnonzero(np.isfinite(y))
        if idx.size == 0:
            return x, p, math.nan, self._gate
        xn, pn, d2 = _update_partial_kernel(x, p, y, self._r, idx)
        return xn, pn, d2, self.gate_for(idx.size)

    def _reinit_estimate(self, x_prior: Array, p_prior: Array, y: Array) -> tuple[Array, Array]:
        """The estimate re-initialised from y: x̂ = y, P = R where y is finite; the prior (and
        its covariance) for the components y does not measure, uncorrelated with the rest."""
        finite = np.isfinite(y)
        if finite.all():
            x = y.copy()
            x[2] = wrap(x[2])
            return x, self._r.copy()
        x = x_prior.copy()
        x[finite] = y[finite]
        x[2] = wrap(x[2])
        p = p_prior.copy()
        p[finite, :] = 0.0
        p[:, finite] = 0.0
        both = np.ix_(finite, finite)
        p[both] = self._r[both]
        return x, p

    def _fuse(self, node: _Node) -> None:
        """Node estimate from its prediction and the measurement already accepted there."""
        if node.y is None:
            node.x, node.p = node.x_prior, node.p_prior
        elif node.reinit:
            node.x, node.p = self._reinit_estimate(node.x_prior, node.p_prior, node.y)
        else:
            node.x, node.p, _, _ = self._update(node.x_prior, node.p_prior, node.y)

    def _prune(self, t: float) -> None:
        """Forget nodes that no measurement within the history can reach."""
        nodes = self._nodes
        horizon = t - self._history
        n_drop = 0
        while n_drop + 1 < len(nodes) and nodes[n_drop + 1].t <= horizon:
            n_drop += 1
        if n_drop:
            del nodes[:n_drop]


class MeasurementSync:
    """Pairs each motion-capture sample with the wheel-encoder reading of the same time.

    The motion capture arrives with latency while the encoder does not, so the latest values
    of the two topics belong to different instants. Call :meth:`pair` once per tick with the
    latest message of each topic (None if none yet); it returns the 7-vector ``y`` and its time
    ``y_time`` [s] for :meth:`KalmanFilter.step`, or ``(None, None)`` when there is no new
    pose. The encoder speed at the pose's stamp is the reading with that stamp, else
    linearly interpolated between the readings around it (the nearest one outside their
    span); with no encoder reading yet it is NaN (a platform without an encoder: the pose is
    fused alone). A pose without velocities (``geometry_msgs/PoseStamped``) gives NaN
    ``ẋ, ẏ, θ̇`` in y, which :meth:`KalmanFilter.step` does not fuse (it fuses the rest).

    Parameters
    ----------
    history_s : how long encoder readings are kept [s]
    """

    def __init__(self, history_s: float = 1.0) -> None:
        self.history_ns = int(round(history_s * 1e9))
        self._stamps: list[int] = []
        self._speeds: list[float] = []
        self._last_pose_ns: int | None = None

    def reset(self) -> None:
        """Forget all readings."""
        self._stamps.clear()
        self._speeds.clear()
        self._last_pose_ns = None

    def pair(
        self, pose: MocapPose | None, wheel: WheelEncoder | None
    ) -> tuple[Array | None, float | None]:
        """(y, shape (7,), y_time [s]) for a new pose, else (None, None)."""
        if wheel is not None and (not self._stamps or wheel.stamp_ns > self._stamps[-1]):
            self._stamps.append(wheel.stamp_ns)
            self._speeds.append(float(wheel.speed))
            cut = wheel.stamp_ns - self.history_ns
            n_drop = 0
            while n_drop + 1 < len(self._stamps) and self._stamps[n_drop + 1] <= cut:
                n_drop += 1
            if n_drop:
                del self._stamps[:n_drop], self._speeds[:n_drop]
        if pose is None or pose.stamp_ns == self._last_pose_ns:
            return None, None
        self._last_pose_ns = pose.stamp_ns
        # no encoder (yet): the pose alone, its wheel speed unknown (fused as measured)
        speed = (float(np.interp(pose.stamp_ns, self._stamps, self._speeds)) if self._stamps
                 else math.nan)
        y = np.empty(NX)
        y[:6] = pose.as_vector()
        y[6] = speed
        return y, pose.stamp_ns * 1e-9
