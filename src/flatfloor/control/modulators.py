"""Modulators: continuous thruster force requests → on/off valve commands (docs/design.md §4).

A modulator runs once per controller period h: it takes the force each thruster should give
over the coming period and returns which valves to open for that period (the command is held
for the whole period). Every modulator honours the valves' minimum on and minimum off times
(``modulator.min_on``, ``modulator.min_off``, in seconds; at 10 Hz the defaults 0.1 s / 0.2 s
are 1 and 2 periods): a valve that opened less than ``min_on`` ago stays open, one that closed
less than ``min_off`` ago stays closed. Requests are clipped to [0, f̄] first (a thruster
cannot pull, and asking for more than f̄ means "always on").

- :class:`WrenchSigmaDelta` (``"wrench_sigma_delta"``, the default): Σ∆ on the body's
  wrench rather than on each thruster. It takes the whole relaxed request (wheel torque and
  thruster forces), keeps the impulse still owed on the body force (x, y), on the body
  torque and on the thrusters' share of the torque, and each period opens the set of valves,
  among all 2ⁿ that the minimum on/off times allow, that leaves the least owed, with the
  wheel taking at once what torque it can (see the class). Zero-mean noise in the request
  cancels in the owed impulse instead of firing two opposite thrusters, one thruster may
  fire alone with the wheel holding the heading, and a price on opening a valve gives
  fewer, longer pulses. It needs the thruster geometry (``attach(platform)``, which the
  modulator node calls).
- :class:`SigmaDelta` (``"sigma_delta"``, the paper's): per thruster, the accumulated impulse
  error e (requested − delivered, [N s]); each period e += f_request h, the valve opens when
  e ≥ f̄ h / 2 (half a pulse), and e −= f̄ h for a period spent open. Without a minimum-off
  constraint the delivered impulse stays within half a pulse of the requested one forever.
- :class:`PWPF` (``"pwpf"``): pulse-width pulse-frequency modulation, a first-order filter
  K_m / (τ_m s + 1) on the normalised error (request / f̄ − valve), sampled each period, and a
  Schmitt trigger (on above ``pwpf_on``, off below ``pwpf_off``). It has a dead zone below
  a request of about ``pwpf_on / pwpf_gain`` · f̄ (3 % by default) and, at 10 Hz with the
  default 0.2 s minimum off time, delivers a few per cent less than asked above ~60 % duty;
  the defaults (K_m 16, τ_m 1 s, 0.5 / 0.1) give a near-linear duty in between.
- :class:`PWM` (``"pwm"``): duty cycle request / f̄ over a fixed window of ``pwm_window``
  seconds, on first then off, naturally sampled (the current request sets the pulse width);
  the on time is rounded to whole periods and to what the minimum on/off times allow.

Each built-in modulator reads its own section model (:class:`~flatfloor.config.SigmaDeltaConfig`,
:class:`~flatfloor.config.PWPFConfig`, :class:`~flatfloor.config.PWMConfig`). A class of one's
own derived from one of them and named by ``modulator.type: package.module:Class`` gets a
plug-in's section: its ``params`` then hold the keys of the built-in it derives from
(:func:`~flatfloor.config.builtin_settings`).

The wheel torque is not modulated (it is continuous).
"""

from __future__ import annotations

import importlib
import itertools
import math
from typing import TYPE_CHECKING, ClassVar

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor.config import (
    ROLE_TYPES,
    ModulatorBase,
    PWMConfig,
    PWPFConfig,
    SigmaDeltaConfig,
    WrenchSigmaDeltaConfig,
    builtin_settings,
)
from flatfloor.errors import ConfigError

if TYPE_CHECKING:
    from flatfloor.model.platform import Platform

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_TIME_TOLERANCE = 1e-6
"""Fraction of a period by which a duration may fall short of a limit and still meet it
(so that 0.3 − 0.2 = 0.09999999999999998 s counts as the 0.1 s minimum on time)."""


class Modulator:
    """Base of every modulator: clipping, minimum on/off times, the shared signature.

    Parameters
    ----------
    forces : array_like, shape (n,) — thrust f̄ of each thruster when open [N]
    period_s : controller period h [s]: each command is held this long
    cfg : ``modulator:`` settings: the section of the modulator's type (of a built-in, its
        :attr:`settings` model, default its defaults; of a plug-in derived from a built-in,
        its ``params`` are the built-in's keys)

    Attributes
    ----------
    on : ndarray, shape (n,), bool — the valve commands of the current period
    settings : the section model a built-in modulator reads (None: any modulator section,
        of which only ``min_on`` and ``min_off`` are read; default :class:`SigmaDeltaConfig()`)

    Raises
    ------
    ValueError : non-positive forces or period, or ``params`` that are not the keys of the
        built-in a plug-in derives from.
    """

    settings: ClassVar[type[ModulatorBase] | None] = None

    def __init__(
        self, forces: ArrayLike, period_s: float, cfg: ModulatorBase | None = None
    ) -> None:
        self.forces = np.array(forces, dtype=float).reshape(-1)
        if np.any(self.forces <= 0) or not np.all(np.isfinite(self.forces)):
            raise ValueError("every thruster force must be positive and finite")
        if not period_s > 0 or not math.isfinite(period_s):
            raise ValueError(f"the period must be positive, got {period_s!r}")
        self.forces.setflags(write=False)
        self.n = self.forces.size
        self.period_s = float(period_s)
        model = type(self).settings
        if model is not None:
            self.cfg: ModulatorBase = builtin_settings(model, cfg)
        else:
            self.cfg = cfg if cfg is not None else SigmaDeltaConfig()
        self.min_on = float(self.cfg.min_on)
        self.min_off = float(self.cfg.min_off)
        self._eps = _TIME_TOLERANCE * self.period_s
        self.on = np.zeros(self.n, dtype=bool)
        self._since = np.full(self.n, -math.inf)  # time of each valve's last switch [s]
        self.reset()

    def reset(self) -> None:
        """All valves closed, long enough ago that any may open at once; state cleared."""
        self.on[:] = False
        self._since[:] = -math.inf

    def step(self, t: float, f_request: ArrayLike) -> BoolArray:
        """Valve commands for the period [t, t + h).

        Parameters
        ----------
        t : time of the controller tick [s] (non-decreasing between calls)
        f_request : shape (n,) — force each thruster should give over the period [N]

        Returns
        -------
        ndarray, shape (n,), bool — True: valve open for the period.

        Raises
        ------
        ValueError : a request of the wrong shape, or not finite.
        """
        f = np.asarray(f_request, dtype=float)
        if f.shape != (self.n,):
            raise ValueError(f"f_request must have shape ({self.n},), got {f.shape}")
        if not np.isfinite(f).all():
            raise ValueError(f"f_request must be finite, got {f}")
        f = np.minimum(np.maximum(f, 0.0), self.forces)
        want = self._want(t, f)
        cmd = self._constrain(t, want)
        self._delivered(t, f, cmd)
        return cmd.copy()

    # ------------------------------------------------------------------ hooks

    def _want(self, t: float, f: Array) -> BoolArray:
        """The modulator's wish for the period, before the minimum on/off times.

        ``f`` is the request clipped to [0, f̄]."""
        raise NotImplementedError

    def _delivered(self, t: float, f: Array, cmd: BoolArray) -> None:
        """Update the modulator's state with the command actually sent."""

    # ------------------------------------------------------------------ valve limits

    def _constrain(self, t: float, want: BoolArray) -> BoolArray:
        held = t - self._since
        must_stay_on = self.on & (held < self.min_on - self._eps)
        must_stay_off = ~self.on & (held < self.min_off - self._eps)
        cmd = (want | must_stay_on) & ~must_stay_off
        switched = cmd != self.on
        self._since[switched] = t
        self.on[:] = cmd
        return cmd


@numba.njit(cache=True)
def _best_set(  # pragma: no cover - compiled
    sets: NDArray[np.bool_], set_wrench: Array, set_gas: Array, on: NDArray[np.bool_],
    must_on: NDArray[np.bool_], must_off: NDArray[np.bool_], owed_x: float, owed_y: float,
    owed_b: float, owed_t: float, h: float, lim: float, pulse: float, body_scale: float,
    thruster_scale: float, firing_cost: float, fuel_cost: float,
) -> tuple[int, float, float, float, float, float]:
    """The valve set of least J (:class:`WrenchSigmaDelta`) among those the minimum times
    allow, and what it leaves owed: (index, rest F_x, rest F_y, rest body torque, rest
    thrusters' torque, wheel torque). The first of equal costs; set 0 if none is allowed."""
    best, k = np.inf, 0
    out = (0.0, 0.0, 0.0, 0.0, 0.0)
    n = sets.shape[1]
    for j in range(sets.shape[0]):
        allowed = True
        opened = 0
        for i in range(n):
            if (must_on[i] and not sets[j, i]) or (must_off[i] and sets[j, i]):
                allowed = False
                break
            if sets[j, i] and not on[i]:
                opened += 1
        if not allowed:
            continue
        rx = owed_x - set_wrench[j, 0] * h
        ry = owed_y - set_wrench[j, 1] * h
        tau = min(max(set_wrench[j, 2] - owed_b / h, -lim), lim)
        rb = owed_b - (set_wrench[j, 2] - tau) * h
        rt = owed_t - set_wrench[j, 2] * h
        cost = ((rx * rx + ry * ry) / pulse**2 + (rb / body_scale) ** 2
                + (rt / thruster_scale) ** 2 + firing_cost * opened
                + fuel_cost * set_gas[j] / pulse)
        if cost < best:
            best, k = cost, j
            out = (rx, ry, rb, rt, tau)
    if not np.isfinite(best):  # nothing allowed: the minimum times admit no set
        rx = owed_x - set_wrench[0, 0] * h
        ry = owed_y - set_wrench[0, 1] * h
        tau = min(max(set_wrench[0, 2] - owed_b / h, -lim), lim)
        out = (rx, ry, owed_b - (set_wrench[0, 2] - tau) * h, owed_t - set_wrench[0, 2] * h,
               tau)
    return k, out[0], out[1], out[2], out[3], out[4]


class WrenchSigmaDelta(Modulator):
    """Σ∆ modulation of the body wrench, the valves chosen together with the wheel.

    State: the impulse owed (requested − given) on the body force e_F [N s] (body frame,
    shape (2,)), on the body torque e_B [N m s] and on the thrusters' share of the torque
    e_T [N m s] (what the controller asked of the thrusters to unload the wheel). Each
    period, with the request's body wrench (F, τ_T from the thrusters, τ_B = τ_T − τ_w
    on the body) added to what is owed, every set S of valves the minimum on/off times allow
    is scored, with the wheel's torque τ_w(S) = clip(τ_S − (e_B + τ_B h) / h) taking the
    rest of the body torque at once::

        J(S) = |e_F + F h − F_S h|² / p² + (e_B + τ_B h − (τ_S − τ_w(S)) h)² / b²
               + (e_T + τ_T h − τ_S h)² / m² + firing_cost · (valves S opens)
               + fuel_cost · (gas of S) / p

    with p = f̄ h (one pulse), b = ``body_torque_scale``, m = ``thruster_torque_scale``;
    the least J is sent and its remainders are what is owed next. With the costs at zero
    and one thruster per direction this is per-axis Σ∆ (a valve opens when half a pulse is
    owed); ``firing_cost`` c makes a pulse start only when about (1 + c) / 2 pulses are owed.
    What is owed is kept within ±5 pulses (±5 b, ±5 m) so that a request the thrusters
    cannot give does not wind up.

    The force is owed in the body frame: the platform turns by θ̇ h between periods, which
    is below a degree at the rates it flies. Use :meth:`modulate` (the modulator node does);
    :meth:`step` is the thruster-only form (no wheel request, the wheel torque discarded).

    Parameters
    ----------
    forces, period_s, cfg : as :class:`Modulator`; :meth:`attach` must then be called with
        the platform before a step

    Raises
    ------
    ValueError : :meth:`attach` with more than 12 thrusters (2ⁿ sets) or a platform whose
        thrusters are not the ones the modulator was built for.
    """

    settings = WrenchSigmaDeltaConfig
    cfg: WrenchSigmaDeltaConfig
    MAX_THRUSTERS: ClassVar[int] = 12
    """The most thrusters a platform may have (every one of the 2ⁿ sets is scored)."""
    _CLAMP: ClassVar[float] = 5.0

    def __init__(
        self, forces: ArrayLike, period_s: float, cfg: ModulatorBase | None = None
    ) -> None:
        self._sets: NDArray[np.bool_] | None = None
        self.disabled = np.zeros(np.size(forces), dtype=bool)
        super().__init__(forces, period_s, cfg)

    def attach(self, platform: Platform) -> None:
        """Take the thruster geometry (wrench matrix, shape (3, 1 + n)) and the wheel's
        torque limit of the controller's platform model."""
        if platform.n_thrusters != self.n or not np.allclose(platform.forces, self.forces):
            raise ValueError("modulator: the platform's thrusters are not the modulator's")
        if self.n > self.MAX_THRUSTERS:
            raise ValueError(
                f"modulator: wrench_sigma_delta scores all 2^n valve sets and takes at most "
                f"{self.MAX_THRUSTERS} thrusters, the platform has {self.n}; use sigma_delta"
            )
        w = np.array(platform.wrench_matrix, dtype=float)
        self._w = w
        self._torque_limit = float(platform.wheel_torque_limit)
        sets = np.array(list(itertools.product((False, True), repeat=self.n)), dtype=bool)
        self._sets = sets
        self._set_wrench = (sets * self.forces) @ w[:, 1:].T  # (2ⁿ, 3)
        self._set_gas = (sets * self.forces).sum(axis=1) * self.period_s
        self._pulse = float(np.mean(self.forces)) * self.period_s

    def disable(self, index: int) -> None:
        """Never open valve ``index`` again (a thruster found failed); all others take its
        share."""
        self.disabled[index] = True

    def reset(self) -> None:
        super().reset()
        self.owed_force = np.zeros(2)
        self.owed_body_torque = 0.0
        self.owed_thruster_torque = 0.0

    def step(self, t: float, f_request: ArrayLike) -> BoolArray:
        f = np.asarray(f_request, dtype=float)
        if f.shape != (self.n,):
            raise ValueError(f"f_request must have shape ({self.n},), got {f.shape}")
        on, _ = self.modulate(t, np.concatenate(([0.0], f)))
        return on

    def modulate(self, t: float, u: ArrayLike) -> tuple[BoolArray, float]:
        """Valve commands and wheel torque for [t, t + h).

        Parameters
        ----------
        t : time of the controller tick [s]
        u : shape (1 + n,) — the relaxed request [τ_w, f_0 … f_{n-1}] in N m and N (signed,
            any size: only the wrench it stands for counts)

        Returns
        -------
        (on, tau) : valves, bool shape (n,); wheel torque [N m] within its limit.
        """
        if self._sets is None:
            raise ValueError("modulator: wrench_sigma_delta needs attach(platform) first")
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n + 1,) or not np.isfinite(u).all():
            raise ValueError(f"u must be finite with shape ({self.n + 1},), got {u.shape}")
        h, lim = self.period_s, self._torque_limit
        wrench = self._w[:, 1:] @ u[1:]  # what the thrusters should give: F_x, F_y, τ_T
        tau_body = wrench[2] - min(max(float(u[0]), -lim), lim)
        owed_f = self.owed_force + wrench[:2] * h
        owed_b = self.owed_body_torque + tau_body * h
        owed_t = self.owed_thruster_torque + wrench[2] * h
        held = t - self._since
        must_on = self.on & (held < self.min_on - self._eps) & ~self.disabled
        must_off = (~self.on & (held < self.min_off - self._eps)) | self.disabled
        c = self.cfg
        p = self._pulse
        k, rest_x, rest_y, rest_b, rest_t, tau_w = _best_set(
            self._sets, self._set_wrench, self._set_gas, self.on, must_on, must_off,
            float(owed_f[0]), float(owed_f[1]), float(owed_b), float(owed_t), h, lim, p,
            float(c.body_torque_scale), float(c.thruster_torque_scale), float(c.firing_cost),
            float(c.fuel_cost))
        cmd = self._sets[k].copy()
        self._since[cmd != self.on] = t
        self.on[:] = cmd
        k_f, k_b = self._CLAMP * p, self._CLAMP * c.body_torque_scale
        k_t = self._CLAMP * c.thruster_torque_scale
        self.owed_force = np.clip(np.array([rest_x, rest_y]), -k_f, k_f)
        self.owed_body_torque = float(np.clip(rest_b, -k_b, k_b))
        self.owed_thruster_torque = float(np.clip(rest_t, -k_t, k_t))
        return cmd.copy(), float(tau_w)


class SigmaDelta(Modulator):
    """Σ∆ modulation: fire when the accumulated impulse error reaches half a pulse.

    Attributes
    ----------
    error : ndarray, shape (n,) — requested − delivered impulse so far [N s]
    """

    settings = SigmaDeltaConfig

    def reset(self) -> None:
        super().reset()
        self.error = np.zeros(self.n)
        self._pending = np.zeros(self.n)

    def _want(self, t: float, f: Array) -> BoolArray:
        self._pending = self.error + f * self.period_s
        return self._pending >= 0.5 * self.forces * self.period_s

    def _delivered(self, t: float, f: Array, cmd: BoolArray) -> None:
        self.error = self._pending - np.where(cmd, self.forces * self.period_s, 0.0)


class PWPF(Modulator):
    """Pulse-width pulse-frequency modulation: first-order filter and Schmitt trigger.

    The filter state v obeys τ_m v̇ = K_m (d − c) − v with d = request / f̄ and c the valve;
    over one period (d and c held) it is advanced exactly. The valve opens when v ≥ U_on and
    closes when v ≤ U_off; a request of f̄ or more keeps it open.

    Raises
    ------
    ConfigError : ``pwpf_off`` is not below ``pwpf_on``.
    """

    settings = PWPFConfig
    cfg: PWPFConfig

    def __init__(
        self, forces: ArrayLike, period_s: float, cfg: ModulatorBase | None = None
    ) -> None:
        super().__init__(forces, period_s, cfg)
        c = self.cfg
        if not c.pwpf_off < c.pwpf_on:
            raise ConfigError(
                f"modulator.pwpf_off ({c.pwpf_off:g}) must be below modulator.pwpf_on "
                f"({c.pwpf_on:g})"
            )
        self.gain = float(c.pwpf_gain)
        self.decay = math.exp(-self.period_s / float(c.pwpf_time_constant))
        self.u_on = float(c.pwpf_on)
        self.u_off = float(c.pwpf_off)

    def reset(self) -> None:
        super().reset()
        self.filter = np.zeros(self.n)

    def _want(self, t: float, f: Array) -> BoolArray:
        d = f / self.forces
        target = self.gain * (d - self.on)  # error against the valve of the last period
        self.filter = target + (self.filter - target) * self.decay
        want = np.where(self.on, self.filter > self.u_off, self.filter >= self.u_on)
        return want | (d >= 1.0)


class PWM(Modulator):
    """Pulse-width modulation over a fixed window of N = round(``pwm_window`` / h) periods.

    Naturally sampled, like an analog PWM against a sawtooth carrier: in the period at phase
    k ∈ [0, N) of its window the valve is open when k < round(d N), with d = request / f̄ the
    *current* duty, rounded further so that a pulse is at least ``min_on`` long and a gap
    within the window at least ``min_off`` long. A constant request gives one pulse of
    round(d N) periods at the start of each window. (Sampling d only at the window's start
    instead adds up to a window of delay, which destabilises the default tracker with a 1 s
    window.)
    """

    settings = PWMConfig
    cfg: PWMConfig

    def __init__(
        self, forces: ArrayLike, period_s: float, cfg: ModulatorBase | None = None
    ) -> None:
        super().__init__(forces, period_s, cfg)
        self.window_periods = max(1, round(float(self.cfg.pwm_window) / self.period_s))
        self.min_on_periods = math.ceil(self.min_on / self.period_s - _TIME_TOLERANCE)
        self.min_off_periods = math.ceil(self.min_off / self.period_s - _TIME_TOLERANCE)

    def reset(self) -> None:
        super().reset()
        self._window_start = -math.inf

    def _periods_on(self, d: Array) -> NDArray[np.int_]:
        n = self.window_periods
        exact = d * n
        k = np.rint(exact).astype(int)
        lo_on, lo_off = self.min_on_periods, self.min_off_periods
        # a pulse shorter than min_on: none, or min_on, whichever is nearer
        short = (k > 0) & (k < lo_on)
        k = np.where(short, np.where(exact >= 0.5 * lo_on, lo_on, 0), k)
        # a gap shorter than min_off: none (always on), or min_off, whichever is nearer
        gap = n - k
        narrow = (gap > 0) & (gap < lo_off)
        k = np.where(narrow, np.where(n - exact <= 0.5 * lo_off, n, n - lo_off), k)
        return np.clip(k, 0, n)

    def _want(self, t: float, f: Array) -> BoolArray:
        window = self.window_periods * self.period_s
        if t >= self._window_start + window - self._eps:
            self._window_start = t
        elapsed = round((t - self._window_start) / self.period_s)
        return elapsed < self._periods_on(f / self.forces)


MODULATORS: dict[str, type[Modulator]] = {
    "wrench_sigma_delta": WrenchSigmaDelta,
    "sigma_delta": SigmaDelta,
    "pwpf": PWPF,
    "pwm": PWM,
}
"""The built-in modulators by their ``modulator.type`` name (the names of
:data:`flatfloor.config.ROLE_TYPES`; each modulator's class path names it too)."""


def builtin_modulator(type_name: str) -> type[Modulator] | None:
    """The built-in modulator a ``modulator.type`` names (by name or class path), or None."""
    tag = ROLE_TYPES["modulator"].tag(type_name)
    return MODULATORS.get(tag)


def make_modulator(cfg: ModulatorBase, forces: ArrayLike, period_s: float) -> Modulator:
    """The modulator named by ``cfg.type``.

    Parameters
    ----------
    cfg : ``modulator:`` settings; ``type`` is ``"wrench_sigma_delta"``, ``"sigma_delta"``,
        ``"pwpf"``, ``"pwm"`` (or
        their class paths) or ``"package.module:Class"`` for a :class:`Modulator` subclass of
        your own
    forces : shape (n,) — thrust of each thruster [N]
    period_s : controller period [s]

    Raises
    ------
    ConfigError : an unknown type (the message names ``modulator.type``).
    """
    kind = cfg.type
    cls: type[Modulator] | None = builtin_modulator(kind)
    if cls is None and ":" in kind:
        module, _, name = kind.partition(":")
        try:
            found = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError, ValueError):
            found = None
        if isinstance(found, type) and issubclass(found, Modulator):
            cls = found
    if cls is None:
        raise ConfigError(
            f"modulator.type: unknown modulator {kind!r} (expected one of "
            f"{', '.join(MODULATORS)}, or 'package.module:Class' naming a Modulator)"
        )
    return cls(forces, period_s, cfg)
