"""Finding a failed thruster: the tracker's fault monitor (docs/design.md §4, "The default
tracker").

Two tests run side by side each controller period:

- :class:`PulseTest` holds each thruster's pulses against the measured velocity. A pulse of
  the ESA platform's thrusters (10 N for 0.1 s) changes its heading rate by about 1.5 °/s,
  three times the motion capture's noise on it, and its velocity by 4.4 mm/s: a few missing
  pulses are found within a second or two, where the estimate's velocity (which predicted
  each pulse) shows them only as the Kalman filter gives up its prediction. It needs a measured
  velocity (a motion capture that gives only the pose leaves it idle).
- :class:`ThrusterMonitor` regresses the wrench the estimate's change does not explain on
  each thruster's commanded impulse (a slower test, used for a failed thruster when no
  velocity is measured), and finds a thruster stuck open from the push common to the
  windows.
"""

from __future__ import annotations

import copy
import math

import numba
import numpy as np
from numpy.typing import NDArray

from flatfloor.model.platform import Platform

Array = NDArray[np.float64]


@numba.njit(cache=True)
def _pulse_fit(
    s: Array, nu: Array, tk: Array, dk: Array, h: float, variance: Array,
    wheel: bool = True,
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """The window's fit of :class:`PulseTest`: samples at ``s`` (N,) [s] of the velocity
    ``nu`` (N, 3), commands at ``tk`` (K,) [s] with their velocity changes ``dk``
    (K, 3, n + 1) (the wheel's last; left out of e without ``wheel``), period ``h`` [s],
    the channels' noise ``variance`` (3,) (zeros: the window's own).

    Returns pe (N, 3), the unexplained velocity off the lines; pg (N, 3, n), each
    thruster's g off the lines; centred (N,), s − s̄ [s]; v (3,), the window's residual
    variance; gram (n, n) ⟨g_a, P g_b⟩ and cross (n,) ⟨g_a, P e⟩, weighted by 1 / variance.
    """
    n_s, n_k, m = s.size, tk.size, dk.shape[2]
    x = np.zeros((n_s, 3, m + 1))  # [:, :, 0] e, [:, :, 1 + i] g_i (the wheel's last)
    for j in range(n_s):
        for k in range(n_k):
            share = (s[j] - tk[k]) / h
            if share <= 0.0:
                continue
            share = min(share, 1.0)
            for c in range(3):
                for i in range(m):
                    x[j, c, 1 + i] += share * dk[k, c, i]
        for c in range(3):
            total = 0.0
            for i in range(m if wheel else m - 1):
                total += x[j, c, 1 + i]
            x[j, c, 0] = nu[j, c] - total
    mean_s = 0.0
    for j in range(n_s):
        mean_s += s[j]
    mean_s /= n_s
    centred = np.empty(n_s)
    cc = 0.0
    for j in range(n_s):
        centred[j] = s[j] - mean_s
        cc += centred[j] * centred[j]
    for c in range(3):  # each column off its line a + b (s − s̄)
        for i in range(m + 1):
            mean = 0.0
            slope = 0.0
            for j in range(n_s):
                mean += x[j, c, i]
                slope += centred[j] * x[j, c, i]
            mean /= n_s
            slope /= cc
            for j in range(n_s):
                x[j, c, i] -= mean + slope * centred[j]
    pe = np.empty((n_s, 3))
    pg = np.empty((n_s, 3, m - 1))
    for j in range(n_s):
        for c in range(3):
            pe[j, c] = x[j, c, 0]
            for i in range(m - 1):
                pg[j, c, i] = x[j, c, 1 + i]
    v = np.zeros(3)
    for c in range(3):
        for j in range(n_s):
            v[c] += pe[j, c] * pe[j, c]
        v[c] /= n_s - 2
    w = np.zeros(3)
    for c in range(3):
        w[c] = 1.0 / max(variance[c] if variance[c] > 0.0 else v[c], 1e-12)
    gram = np.zeros((m - 1, m - 1))
    cross = np.zeros(m - 1)
    for j in range(n_s):
        for c in range(3):
            for a in range(m - 1):
                ga = w[c] * pg[j, c, a]
                if ga == 0.0:
                    continue
                cross[a] += ga * pe[j, c]
                for b in range(a, m - 1):
                    gram[a, b] += ga * pg[j, c, b]
    for a in range(m - 1):
        for b in range(a):
            gram[a, b] = gram[b, a]
    return pe, pg, centred, v, gram, cross


@numba.njit(cache=True)
def _joint_deficits(gram: Array, cross: Array, usable: NDArray[np.bool_]
                    ) -> tuple[Array, Array]:
    """δ̂ and s_i of :class:`PulseTest` for the ``usable`` thrusters with a column in the
    window (zero elsewhere): the least squares of G δ = −c on them at once, s_i =
    δ̂_i² / (G⁻¹)_ii; ``gram`` (n, n), ``cross`` (n,), ``usable`` (n,)."""
    n = cross.size
    delta = np.zeros(n)
    score = np.zeros(n)
    active = np.array([i for i in range(n) if usable[i] and gram[i, i] > 1e-12])
    if active.size == 0:
        return delta, score
    sub = np.empty((active.size, active.size))
    rhs = np.empty(active.size)
    for a in range(active.size):
        rhs[a] = cross[active[a]]
        for b in range(active.size):
            sub[a, b] = gram[active[a], active[b]]
    cov = np.linalg.pinv(sub)
    d = -cov @ rhs
    for a in range(active.size):
        delta[active[a]] = d[a]
        score[active[a]] = d[a] ** 2 / max(cov[a, a], 1e-300)
    return delta, score


@numba.njit(cache=True)
def _window_test(s: Array, nu: Array, tk: Array, dk: Array, h: float, variance: Array,
                 usable: NDArray[np.bool_], low: float, high: float, min_score: float,
                 ws: Array, wv: Array, ratio: float
                 ) -> tuple[Array, Array, Array, Array, Array, Array, int]:
    """:func:`_pulse_fit` then :func:`_joint_deficits`: pe, pg, centred, v (the fit's
    residual variance per channel), δ̂, s, and the
    thruster of the highest s among those with δ̂ in (``low``, ``high``) and s above
    ``min_score`` (−1: none; −2: too few samples the encoder covers). With two or more
    encoder readings (``ws`` [s], ``wv`` [rad/s]) the heading rate is θ̇ + ``ratio`` ω_w
    at the samples they cover, and the wheel's commands are left out."""
    wheel = ws.size < 2
    if not wheel:
        n_use = 0
        while n_use < s.size and s[n_use] <= ws[-1]:
            n_use += 1
        if n_use < 4:
            return (np.zeros((0, 3)), np.zeros((0, 3, usable.size)), np.zeros(0),
                    np.zeros(3), np.zeros(usable.size), np.zeros(usable.size), -2)
        s = s[:n_use]
        nu = nu[:n_use].copy()
        nu[:, 2] += ratio * np.interp(s, ws, wv)
    pe, pg, centred, v, gram, cross = _pulse_fit(s, nu, tk, dk, h, variance, wheel)
    delta, score = _joint_deficits(gram, cross, usable)
    # the fit's own spread against the noise it was weighted by: a window the model does
    # not hold (a residual above the noise) weighs its scores down, as an F-test does
    n_s = s.size
    rss = 0.0
    active = 0
    for i in range(delta.size):
        if delta[i] != 0.0:
            active += 1
    dof = max(3 * n_s - 6 - active, 1)
    for c in range(3):  # v becomes the residual variance of the fit (the noise, not a fault)
        w = 1.0 / max(variance[c] if variance[c] > 0.0 else v[c], 1e-12)
        sq = 0.0
        for j in range(n_s):
            r = pe[j, c]
            for i in range(delta.size):
                r += delta[i] * pg[j, c, i]
            sq += r * r
        rss += w * sq
        v[c] = sq * 3.0 / dof
    spread = rss / dof
    if spread > 1.0:
        for i in range(delta.size):
            score[i] /= spread
    best = -1
    for i in range(delta.size):
        if low < delta[i] < high and score[i] > min_score and (
                best < 0 or score[i] > score[best]):
            best = i
    return pe, pg, centred, v, delta, score, best


@numba.njit(cache=True)
def _increments(push: Array, inv_h: Array, on: NDArray[np.bool_], tau: float,
                theta: float) -> Array:
    """Δ of one command (see :class:`PulseTest`), shape (3, n + 1): each open thruster's
    and the wheel's change of (ẋ, ẏ, θ̇) over a period; ``push`` (3, n + 1) the body
    wrenches (the wheel's per N m last), ``inv_h`` (3,) h / (m, m, I)."""
    m = push.shape[1]
    c, s = math.cos(theta), math.sin(theta)
    out = np.zeros((3, m))
    for i in range(m):
        k = tau if i == m - 1 else (1.0 if on[i] else 0.0)
        if k == 0.0:
            continue
        fx, fy = k * push[0, i], k * push[1, i]
        out[0, i] = (c * fx - s * fy) * inv_h[0]
        out[1, i] = (s * fx + c * fy) * inv_h[1]
        out[2, i] = k * push[2, i] * inv_h[2]
    return out


class _Rows:
    """The last rows of a time-stamped series, kept in one array (views, no copies): a
    bounded FIFO of (stamp, row of ``shape``) that forgets its oldest half when it is full
    (a window never holds that many)."""

    def __init__(self, shape: tuple[int, ...], capacity: int = 256) -> None:
        self.t = np.empty(capacity)
        self.rows = np.empty((capacity, *shape))
        self.start = self.end = 0

    def __len__(self) -> int:
        return self.end - self.start

    def append(self, t: float, row: Array | float) -> None:
        if self.end == len(self.t):  # full: the live rows (at most half) back to the front
            self.start = max(self.start, self.end - len(self.t) // 2)
            n = len(self)
            self.t[:n] = self.t[self.start:self.end]
            self.rows[:n] = self.rows[self.start:self.end]
            self.start, self.end = 0, n
        self.t[self.end] = t
        self.rows[self.end] = row
        self.end += 1

    def drop_before(self, t: float, keep: int = 0) -> None:
        """Drop the rows stamped before ``t``, keeping at least ``keep``."""
        i = self.start + int(np.searchsorted(self.t[self.start:self.end], t))
        self.start = max(self.start, min(i, self.end - keep))

    def drop_through(self, t: float) -> None:
        """Drop the rows stamped at or before ``t`` but the last of them (and the newest)."""
        i = self.start + int(np.searchsorted(self.t[self.start:self.end], t, side="right"))
        self.start = max(self.start, min(i - 1, self.end - 1))

    @property
    def times(self) -> Array:
        return self.t[self.start:self.end]

    @property
    def values(self) -> Array:
        return self.rows[self.start:self.end]


class PulseTest:
    """Each thruster's pulses against the measured velocity: a generalised likelihood-ratio
    test of a thrust deficit.

    A command held over [t_k, t_k + h) changes the velocity ν = (ẋ, ẏ, θ̇) (world frame) by
    Δ_ik = M⁻¹ R(θ_k) w_i f̄_i h for each open thruster i (w_i its body wrench per newton,
    M = diag(m, m, I), R(θ_k) turning the force into the world frame at the heading the
    controller had then) and by −M⁻¹ (0, 0, τ_k h) for the wheel's torque τ_k. By a
    measurement taken at s it has given the share φ(s − t_k) = clip((s − t_k) / h, 0, 1).
    Over the last N measured velocities ν_j (``window_s``) the part the commands do not
    explain,

        e_j = ν_j − Σ_k φ(s_j − t_k) (Σ_i on_ik Δ_ik + Δ_wheel,k),

    is, with every thruster healthy, a + b (s_j − s̄) + noise in each channel: the velocity
    before the window and a constant unexplained acceleration (the floor's push, the
    disturbance observer's error). Thruster i giving only a fraction 1 − δ_i of its thrust
    adds −δ_i g_ij, g_ij = Σ_k φ(s_j − t_k) on_ik Δ_ik: a step at each of its pulses, which
    a straight line cannot take. With P the projection off the straight lines and the
    channels weighted by their noise variance σ_c², the δ of every thruster that fired in
    the window are estimated at once (least squares, G δ̂ = −⟨g, P e⟩ with G_ab = ⟨g_a, P
    g_b⟩), so that a burst of pulses a few per cent off their nominal thrust is not blamed
    on one of them, and each is tested by its likelihood-ratio statistic s_i = δ̂_i² /
    (G⁻¹)_ii (χ² of one degree of freedom when thruster i is healthy), divided by the fit's
    own spread (its weighted residual sum of squares over its degrees of freedom) when that
    is above 1, as an F-test does: a window the model does not hold weighs less. The noise
    variances are learnt from the fits' residuals, so a fault's own signal does not inflate
    them. With a wheel encoder (:meth:`wheel`) the heading rate is taken as the body's share
    of the angular momentum, θ̇ + (I_w / I) ω_w, and the wheel's commands drop out. Thruster
    i is reported failed when s_i > ``min_score``, δ̂_i is within ``deficit`` (a thruster
    cannot push backwards, nor miss more than all its thrust), no sample is left more than
    ``outlier`` σ from the fit (a measurement fault is not a thruster's), without an encoder
    the wheel was not at its speed limit in the window, and no thruster stuck open from some
    sample of the window on (a ramp of its push, its coefficient within ``deficit``)
    explains the window as well: just after a valve sticks open, the thrusters fighting it
    fire into a velocity that bends, which a missing pulse of theirs would also explain.

    Parameters
    ----------
    platform : the controller's model (mass, inertia, thruster wrenches and forces)
    period_s : controller period h [s]
    window_s : length of the window of measured velocities [s]
    min_score : s_i above which a thruster is failed [-]
    deficit : (low, high) range of δ̂_i for a failed thruster [-]
    outlier : largest residual of a fault's fit, in σ [-]
    """

    def __init__(
        self,
        platform: Platform,
        period_s: float,
        window_s: float = 2.0,
        min_score: float = 40.0,
        deficit: tuple[float, float] = (0.6, 1.5),
        outlier: float = 6.0,
    ) -> None:
        self.h = float(period_s)
        self.window_s = float(window_s)
        self.min_score = float(min_score)
        self.deficit_range = (float(deficit[0]), float(deficit[1]))
        self.outlier = float(outlier)
        w = np.asarray(platform.wrench_matrix, dtype=float)
        inv = 1.0 / np.array([platform.mass, platform.mass, platform.inertia])
        # body wrench of each thruster when open, and the wheel's per N m, shape (3, n + 1)
        self._push = np.column_stack((w[:, 1:] * np.asarray(platform.forces, dtype=float),
                                      w[:, :1]))
        self._inv = inv
        self.n = platform.n_thrusters
        self._variance: Array | None = None  # per channel [(m/s)², (m/s)², (rad/s)²]
        self._theta = 0.0  # the heading of the last command [rad]
        self._speed_limit = float(platform.wheel_speed_limit)
        self._wheel_ratio = float(platform.wheel_inertia / platform.inertia)  # I_w / I
        self._no_wheel = np.zeros(0)
        self._no_variance = np.zeros(3)
        self._held_until = -math.inf  # the end of the last command the wheel may not have given
        self.restart()

    def restart(self) -> None:
        """Forget the commands and measurements seen (the noise variances stay)."""
        self._commands = _Rows((3, self.n + 1))  # t_k, Δ_k
        self._samples = _Rows((3,))  # s_j, ν_j
        self._wheel = _Rows(())  # the encoder's stamps and ω_w
        self.estimate = np.zeros(self.n)
        """δ̂ of each thruster in the last window [-] (0 where not tested)."""
        self.score = np.zeros(self.n)
        """s_i of each thruster in the last window [-]."""

    def command(self, t: float, on: Array, tau: float, theta: float,
                wheel_speed: float = 0.0) -> None:
        """The command sent at ``t`` [s] for one period: valves ``on`` (bool, shape (n,)),
        wheel torque ``tau`` [N m] (within its limit), the heading ``theta`` [rad] and wheel
        speed ``wheel_speed`` [rad/s] the controller estimated then. A wheel within 5 % of
        its speed limit and asked to go on may not give the torque: no window that holds
        such a command is tested."""
        held = abs(wheel_speed) >= 0.95 * self._speed_limit and tau * wheel_speed > 0.0
        if held:
            self._held_until = float(t) + self.h
        self._commands.append(float(t), _increments(
            self._push, self._inv * self.h, np.asarray(on, dtype=np.bool_), float(tau),
            float(theta)))
        self._theta = float(theta)

    def wheel(self, stamp: float, speed: float) -> None:
        """A measured wheel speed [rad/s] (the encoder's) taken at ``stamp`` [s]. With them
        the heading rate is tested as the body's share of the angular momentum,
        θ̇ + (I_w / I) ω_w, which only the thrusters and the floor change: the wheel's torque,
        its motor's lag, its friction and its speed limit drop out. A non-finite speed is
        left out."""
        if not math.isfinite(speed) or (len(self._wheel) and stamp <= self._wheel.times[-1]):
            return
        self._wheel.append(float(stamp), float(speed))
        self._wheel.drop_before(stamp - self.window_s - 2 * self.h, keep=2)

    def measure(self, stamp: float, velocity: Array) -> None:
        """A measured velocity (ẋ, ẏ, θ̇) [m/s, m/s, rad/s], world frame, taken at ``stamp``
        [s]; a sample with a non-finite component is left out."""
        v = np.asarray(velocity, dtype=float).reshape(3)
        if not (math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])):
            return
        if len(self._samples) and stamp <= self._samples.times[-1]:
            return
        self._samples.append(float(stamp), v)
        self._samples.drop_before(stamp - self.window_s + 1e-9)
        # commands that ended before the window's first sample give it all their impulse
        # (the one before them stays: a constant the lines take)
        self._commands.drop_through(self._samples.times[0] - 2 * self.h)

    def warm_up(self) -> None:
        """Load the compiled kernels now (numba loads them from its cache on first use,
        a few hundred milliseconds): a copy of the test is fed a window of pulses, without
        and with the encoder, so that a real-time run's first steps do not wait for them.
        This test is untouched."""
        twin = copy.deepcopy(self)
        usable = np.ones(self.n, dtype=np.bool_)
        for encoder in (False, True):
            twin.restart()
            for k in range(round(self.window_s / self.h) + 3):
                t = k * self.h
                twin.command(t, np.arange(self.n) == k % self.n, 0.0, 0.0)
                twin.measure(t, np.zeros(3))
                if encoder:
                    twin.wheel(t, 0.0)
            twin.test(usable)

    @property
    def ready(self) -> bool:
        """Whether a full window of measured velocities is there."""
        n = len(self._samples)
        return n >= 4 and self._samples.times[-1] - self._samples.times[0] >= (
            self.window_s - 1.5 * self.h)

    def test(self, usable: Array) -> tuple[int, float] | None:
        """Test each ``usable`` thruster (bool, shape (n,)) on the window: (index, δ̂) of
        the one found failed (the highest s_i), or None."""
        self.estimate[:] = 0.0
        self.score[:] = 0.0
        if not self.ready or not len(self._commands):
            return None
        s = self._samples.times
        ws, wv = self._wheel.times, self._wheel.values
        if len(ws) < 2 or ws[0] > s[0]:  # no encoder over the window: the wheel commanded
            ws = wv = self._no_wheel
            if self._held_until > s[0]:
                return None
        prior = self._variance if self._variance is not None else self._no_variance
        # every thruster that fired in the window at once: a burst of pulses whose thrusts
        # are a few per cent off is not blamed on one of them; with the encoder, the body's
        # share of the angular momentum at the samples it covers
        lo, hi = self.deficit_range
        pe, pg, centred, v, delta, score, best = _window_test(
            s, self._samples.values, self._commands.times, self._commands.values, self.h,
            prior, np.asarray(usable, dtype=np.bool_), lo, hi, self.min_score, ws, wv,
            self._wheel_ratio)
        if best == -2:
            return None
        if self._variance is None:
            self._variance = np.maximum(v, 1e-12)
        self.estimate, self.score = delta, score
        found = None
        if best >= 0:
            w = 1.0 / self._variance
            fit = pe + np.tensordot(pg, delta, axes=([2], [0]))
            if (np.max(np.abs(fit) * np.sqrt(w)) <= self.outlier
                    and self._stuck_score(centred, pe, w) < score[best]):
                # (a valve stuck open that explains the window as well: no failure)
                found = (int(best), float(delta[best]))
        if found is None:  # a window without a fault teaches the noise (an outlier, or a
            # transient the lines cannot take, at most 4 times what it knew)
            self._variance = 0.98 * self._variance + 0.02 * np.clip(
                v, 1e-12, 4.0 * self._variance)
        return found

    def _stuck_score(self, centred: Array, pe: Array, w: Array) -> float:
        """The best likelihood-ratio statistic of a thruster stuck open from some sample of
        the window on (its push at the heading of the last command), its coefficient within
        ``deficit``: ``centred`` the samples' times less their mean [s], shape (N,); ``pe``
        the projected residuals, shape (N, 3); ``w`` the channels' weights, shape (3,)."""
        c, sn = math.cos(self._theta), math.sin(self._theta)
        push = self._push[:, : self.n]
        world = np.array([c * push[0] - sn * push[1], sn * push[0] + c * push[1], push[2]])
        rate = world * self._inv[:, None]  # each thruster's acceleration when open, (3, n)
        ramps = np.clip(centred[:, None] - centred[None, :-3], 0.0, None)  # (N, onsets) [s]
        ramps -= ramps.mean(axis=0)
        ramps -= np.outer(centred, centred @ ramps) / float(centred @ centred)
        # a ramp r times a thruster's acceleration a: ⟨r a, r a⟩ = |r|² Σ_c w_c a_c² and
        # ⟨r a, e⟩ = Σ_c w_c a_c rᵀ e_c
        info = np.sum(ramps**2, axis=0)[:, None] * (w @ rate**2)[None, :]  # (onsets, n)
        cross = (ramps.T @ (pe * w)) @ rate  # (onsets, n)
        ok = info > 1e-12
        coef = np.divide(cross, info, out=np.zeros_like(info), where=ok)
        stat = np.where(ok & (coef > self.deficit_range[0]) & (coef < self.deficit_range[1]),
                        cross * coef, 0.0)
        return float(stat.max()) if stat.size else 0.0


class ThrusterMonitor:
    """Finds a thruster that does not push when it is commanded (a failed valve or nozzle),
    or pushes when it is not (stuck open).

    With measured velocities (:meth:`command` and :meth:`measure` fed), a failed thruster is
    found by the :class:`PulseTest` on them; without, by the regression below. A thruster
    stuck open is found by the regression's common push in both cases.

    Each period it is given the unexplained body wrench r_k [N, N, N m] (the acceleration
    the estimate shows, less what the commands sent explain: the floor's push, and a
    thruster's fault) and the valves that were open over that period. Over a sliding window
    of ``window_s`` the unexplained impulse y = Σ r_k h is regressed on each thruster's
    commanded impulse φ_i = Σ on_i f̄_i w_i h (w_i its body wrench per newton, the torque
    scaled by 1 / ``torque_scale`` so that force and torque weigh alike), one thruster at a
    time and about the means: y ≈ b − δ_i φ_i, b a push common to the windows (the floor's,
    a thruster stuck open), δ_i the fraction of its thrust that thruster i did not give. The
    sums have a forgetting time of ``memory_s``. A thruster whose δ_i exceeds ``threshold``,
    with ``min_pulses`` pulses' worth of evidence and a score (the drop in the residuals'
    squared sum were it missing, over their mean square) above ``min_score``, is reported
    failed; one whose own push is the common push b (within a third), while no thruster
    pushing the other way was open half the time (over the same memory: a thruster missing
    at a duty d leaves a common push of d times its own), is reported
    stuck open. While the window's push is the opposite of a thruster's within a third (that
    thruster missing while commanded most of the window looks like its partner stuck open),
    that thruster is not judged failed. A thruster stuck open against which another is held
    open all the time cannot be told from that other one failing; it is then not named, and
    the disturbance observer holds against its push.

    The thresholds were set on the hardware-like plant (benchmarks/RESULTS.md, "Tracker"):
    no healthy thruster of its runs was reported (with a score threshold of 16 instead of
    24, healthy thrusters were, and isolating them cost centimetres). The floor's push
    changes along the path, about 1 N s of unexplained impulse a second on that plant, so a
    failed thruster is found by this regression once it has been commanded a few times: 2.5 s
    after it failed when the tracker needs it most, later when it is seldom used (the
    :class:`PulseTest`, on measured velocities, finds it within about a second of its first
    pulses).

    Parameters
    ----------
    platform : the controller's model (thruster forces and wrench columns)
    period_s : controller period h [s]

    Attributes
    ----------
    pulses : the test on the measured velocities
    """

    def __init__(
        self,
        platform: Platform,
        period_s: float,
        window_s: float = 1.0,
        memory_s: float = 3.0,
        threshold: float = 0.7,
        min_pulses: float = 2.0,
        min_score: float = 24.0,
        torque_scale: float = 1.0,
    ) -> None:
        self.h = float(period_s)
        n = platform.n_thrusters
        self.pulses = PulseTest(platform, period_s)
        scale = np.array([1.0, 1.0, 1.0 / torque_scale])
        self._columns = (np.asarray(platform.wrench_matrix[:, 1:], dtype=float)
                         * np.asarray(platform.forces, dtype=float) * self.h) * scale[:, None]
        self._scale = scale
        self._window = max(1, round(window_s / self.h))
        self._forget = math.exp(-self.h / memory_s)
        self.threshold = float(threshold)
        pulse = float(np.mean(np.linalg.norm(self._columns, axis=0)))
        self._evidence = min_pulses * self._window * pulse**2
        self._pushes = self._columns / self.h  # each thruster's wrench, (3, n)
        self._size = np.linalg.norm(self._pushes, axis=0)
        self._size_min = float(self._size.min())
        self._opposite = (  # [i, j]: j pushes against i
            np.linalg.norm(self._pushes[:, :, None] + self._pushes[:, None, :], axis=0)
            < self._size[:, None] / 3)
        self._residuals: list[Array] = []
        self._commands: list[Array] = []
        self._y = np.zeros(3)
        self._c = np.zeros(n)

        self._w = 0.0
        self._sy = np.zeros(3)
        self._syy = 0.0
        self._sp = np.zeros((3, n))
        self._duty = np.zeros(n)
        self._s = np.zeros(n)
        self._q = np.zeros(n)
        self.min_score = float(min_score)
        self.deficit = np.zeros(n)
        """Estimated fraction of each thruster's thrust missing [-]."""
        self.score = np.zeros(n)
        """How much better the residuals fit with that thruster missing, in units of their
        own variance [-] (a χ² statistic of one degree of freedom)."""

    def command(self, t: float, on: Array, tau: float, theta: float,
                wheel_speed: float = 0.0) -> None:
        """The command sent at ``t`` (see :meth:`PulseTest.command`)."""
        self.pulses.command(t, on, tau, theta, wheel_speed)

    def warm_up(self) -> None:
        """Load the compiled kernels now (see :meth:`PulseTest.warm_up`)."""
        self.pulses.warm_up()

    def wheel(self, stamp: float, speed: float) -> None:
        """A measured wheel speed (see :meth:`PulseTest.wheel`)."""
        self.pulses.wheel(stamp, speed)

    def measure(self, stamp: float, velocity: Array) -> None:
        """A measured velocity (see :meth:`PulseTest.measure`)."""
        self.pulses.measure(stamp, velocity)

    def update(self, unexplained: Array, on: Array, usable: Array) -> tuple[int, str] | None:
        """Add one period: ``unexplained`` body wrench, shape (3,) [N, N, N m], the
        acceleration the estimate shows less what the commands sent explain; ``on`` the
        valves open over it, shape (n,).

        Returns (index, "failed") for a thruster whose push was missing when it was
        commanded, (index, "stuck open") for one whose push is there throughout (see the
        class), or None."""
        r = np.asarray(unexplained, dtype=float) * self._scale * self.h
        c = np.asarray(on, dtype=float) * usable
        self._residuals.append(r)
        self._commands.append(c)
        self._y = self._y + r
        self._c = self._c + c
        if len(self._residuals) > self._window:
            self._y = self._y - self._residuals.pop(0)
            self._c = self._c - self._commands.pop(0)
        y = self._y
        phi = self._columns * self._c  # (3, n)
        f = self._forget
        self._w = f * self._w + 1.0  # Σ 1 (weights)
        self._sy = f * self._sy + y  # Σ y
        self._syy = f * self._syy + float(y @ y)  # Σ |y|²
        self._sp = f * self._sp + phi  # Σ φ_i, (3, n)
        self._duty = f * self._duty + c  # Σ on_i
        self._s = f * self._s + phi.T @ y  # Σ φ_iᵀ y
        self._q = f * self._q + np.einsum("ij,ij->j", phi, phi)  # Σ |φ_i|²
        w = self._w
        bias = self._sy / (w * self._window * self.h)  # [N, N, N m / torque_scale]
        # the windows' common push: a thruster stuck open? (only a push of at least 2/3 of
        # the smallest thruster's can be within a third of one)
        if w >= self._window and float(bias @ bias) >= (2.0 / 3.0 * self._size_min) ** 2:
            miss = np.linalg.norm(self._pushes - bias[:, None], axis=0)
            # ... unless a thruster pushing the other way was open much of the window: its
            # own push missing would look the same
            duty = self._duty / w  # each valve's open fraction over the same memory
            clear = ~np.any(self._opposite & (duty[None, :] > 0.5), axis=1)
            stuck = np.flatnonzero(usable & clear & (miss < self._size / 3))
            if stuck.size:
                return int(stuck[np.argmin(miss[stuck])]), "stuck open"
        if self.pulses.ready:  # the measured velocities say more than the estimate's
            hit = self.pulses.test(usable)
            self.deficit[:] = self.pulses.estimate
            self.score[:] = self.pulses.score
            return None if hit is None else (hit[0], "failed")
        # about the means: a bias common to all windows (a force the disturbance observer
        # has not caught up with, a thruster stuck open) is not a thruster's deficit
        cov = self._s - (self._sp.T @ self._sy) / w
        var = self._q - np.einsum("ij,ij->j", self._sp, self._sp) / w
        noise = max((self._syy - float(self._sy @ self._sy) / w) / w, 1e-12)
        seen = usable & (var > 1e-12)
        self.deficit[:] = 0.0
        self.deficit[seen] = -cov[seen] / var[seen]
        self.score[:] = 0.0
        self.score[seen] = cov[seen] ** 2 / (var[seen] * noise)
        # a thruster missing while commanded most of the window looks like its opposite
        # stuck open: not judged while the window's push is its opposite's (within 1/3, as
        # for stuck open: commanded more than 2/3 of the window)
        latest = y / (self._window * self.h)
        like_stuck = (np.linalg.norm(self._pushes + latest[:, None], axis=0)
                      < self._size / 3.0)
        found = np.flatnonzero(seen & ~like_stuck & (self.deficit > self.threshold)
                               & (var >= self._evidence) & (self.score > self.min_score))
        if found.size == 0:
            return None
        return int(found[np.argmax(self.score[found])]), "failed"

    def restart(self) -> None:
        """Forget every window seen (after an isolation: the transient that led to it must
        not count against the thrusters left)."""
        n = self._s.size
        self._w, self._syy = 0.0, 0.0
        self._sy = np.zeros(3)
        self._sp = np.zeros((3, n))
        self._duty = np.zeros(n)
        self._s = np.zeros(n)
        self._q = np.zeros(n)
        self._residuals.clear()
        self._commands.clear()
        self._y = np.zeros(3)
        self._c = np.zeros(n)
        self.pulses.restart()

    def forget(self, index: int) -> None:
        """Drop thruster ``index`` from the regression (it has been isolated)."""
        self._s[index] = self._q[index] = 0.0
        self._sp[:, index] = 0.0
        for c in self._commands:
            c[index] = 0.0
        self._c[index] = 0.0


