"""The truth plant's thrusters: valves (opening/closing delay, failed and stuck-open valves)
and their cold-gas supply (tank, regulator with droop, blow-down)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from flatfloor.config import GasConfig
from flatfloor.model.platform import STANDARD_GRAVITY


class ValveBank:
    """The n solenoid valves.

    A valve commanded open opens ``delay_open_ns`` later; commanded closed, it closes
    ``delay_close_ns`` later. A failed valve never opens; a stuck-open valve never closes.

    Parameters
    ----------
    n : number of valves
    delay_open_ns, delay_close_ns : valve delays [ns]
    failed, stuck_open : indices of failed and stuck-open valves
    """

    def __init__(
        self,
        n: int,
        delay_open_ns: int = 0,
        delay_close_ns: int = 0,
        failed: Iterable[int] = (),
        stuck_open: Iterable[int] = (),
    ) -> None:
        self.n = n
        self.delay_open_ns = int(delay_open_ns)
        self.delay_close_ns = int(delay_close_ns)
        self._failed0 = np.zeros(n, dtype=bool)
        self._failed0[list(failed)] = True
        self._stuck0 = np.zeros(n, dtype=bool)
        self._stuck0[list(stuck_open)] = True
        self.reset()

    def reset(self) -> None:
        """All valves closed, nothing pending, only the faults given at construction."""
        self.failed = self._failed0.copy()
        self.stuck_open = self._stuck0.copy()
        self._commanded = np.zeros(self.n, dtype=bool)
        self._open = np.zeros(self.n, dtype=bool)
        self._events: list[tuple[int, int, bool]] = []  # (time_ns, valve, open)
        self._commanded_bytes = self._commanded.tobytes()
        # the profile while nothing changes: (its key, the profile); _steady_now is it while
        # no valve has changed state nor a fault been set since it was made
        self._steady: tuple[tuple[int, bytes], NDArray[np.bool_]] | None = None
        self._steady_now: tuple[int, NDArray[np.bool_]] | None = None

    def set_fault(self, valve: int, fault: str) -> None:
        """From now on valve ``valve`` is "failed" (never opens), "stuck_open" (never closes)
        or "recovered" (works again)."""
        self.failed[valve] = fault == "failed"
        self.stuck_open[valve] = fault == "stuck_open"
        self._steady_now = None

    def open_profile(
        self, t_ns: int, command: NDArray[np.bool_], steps: int, dt_ns: int
    ) -> NDArray[np.bool_]:
        """Apply ``command`` at ``t_ns``; return which valves are open in each of the next
        ``steps`` physics steps of ``dt_ns``, shape (steps, n).

        A valve that changes state at time τ is in its new state for every step starting at or
        after τ.
        """
        command = np.asarray(command, dtype=bool)
        if not self._events and command.tobytes() == self._commanded_bytes:
            # nothing changes during the period: the same (cached, read-only) profile
            now = self._steady_now
            if now is not None and now[0] == steps:
                return now[1]
            steady = self._open & ~self.failed | self.stuck_open
            key = (steps, steady.tobytes())
            if self._steady is None or self._steady[0] != key:
                self._steady = (key, np.broadcast_to(steady, (steps, self.n)))
            self._steady_now = (steps, self._steady[1])
            return self._steady[1]
        self._steady_now = None
        changed = np.flatnonzero(command != self._commanded)
        for i in changed:
            on = bool(command[i])
            delay = self.delay_open_ns if on else self.delay_close_ns
            self._events.append((t_ns + delay, int(i), on))
        self._commanded = command.copy()
        self._commanded_bytes = self._commanded.tobytes()
        if changed.size:
            self._events.sort()
        profile = np.empty((steps, self.n), dtype=bool)
        profile[:] = self._open
        end = t_ns + steps * dt_ns
        while self._events and self._events[0][0] < end:
            te, i, on = self._events.pop(0)
            k = max(0, -((t_ns - te) // dt_ns))  # first step starting at or after te
            profile[k:, i] = on
            self._open[i] = on
        profile[:, self.failed] = False
        profile[:, self.stuck_open] = True
        return profile




class GasSupply:
    """The thrusters' cold-gas supply: an ideal-gas tank, a pressure regulator with droop,
    and blow-down once the tank falls below the regulated pressure.

    The tank holds ``m_fill = p_fill V / (R T_fill)`` when filled. Its pressure follows the
    tank law ``p(m) = p_fill (m / m_fill)^k`` with k = 1 (isothermal: the walls keep the gas at
    T_fill) or k = γ (adiabatic: the gas cools as it expands). With n valves open the
    regulator delivers

        p_out(n) = min(p_reg (1 − droop (n − 1)), p(m))

    (its droop curve: a linear fall per valve open beyond the first, and no more than the tank
    holds), and every open thruster gives its nominal thrust times ``p_out / p_reg``; the gas
    flows at ``ṁ = F_total / (Isp g0)``. The tank is empty at ``p_empty``: no gas flows below
    it, and the thrusters give nothing.

    Within a physics step of dt, with the valves held, the tank's mass is advanced exactly:
    linearly while the regulator holds p_out, then along the solution of ṁ = −a m^k (an
    exponential for k = 1, ``m^(1−γ)`` linear in time for k = γ). The step's thrust is the
    step's mean, so the impulse delivered is exactly ``Isp g0`` times the gas used.

    Parameters
    ----------
    isp : specific impulse [s]
    volume : tank volume [m³]
    fill_pressure, fill_temperature : the tank when filled [Pa], [K]
    gas_constant : specific gas constant R [J/(kg K)]
    law : "isothermal" or "adiabatic"
    gamma : ratio of specific heats (adiabatic) [-]
    regulator_pressure : p_reg [Pa]
    droop : fall of p_out per valve open beyond the first, a fraction of p_reg [-]
    empty_pressure : p_empty [Pa]
    enabled : False: an ideal supply (nominal thrust, no droop, no limit); :attr:`usable_kg`
        and :meth:`mass_of_impulse` still describe the tank
    """

    def __init__(
        self,
        isp: float = 60.0,
        volume: float = 0.018,
        fill_pressure: float = 2.0e7,
        fill_temperature: float = 293.15,
        gas_constant: float = 296.8,
        law: str = "isothermal",
        gamma: float = 1.4,
        regulator_pressure: float = 8.0e5,
        droop: float = 0.02,
        empty_pressure: float = 1.0e5,
        enabled: bool = True,
    ) -> None:
        if law not in ("isothermal", "adiabatic"):
            raise ValueError(f"unknown tank law {law!r}")
        self.enabled = enabled
        self.exhaust_velocity = isp * STANDARD_GRAVITY  # c = Isp g0 [m/s]
        self.fill_pressure = fill_pressure
        self.k = 1.0 if law == "isothermal" else gamma
        self.regulator_pressure = regulator_pressure
        self.droop = droop
        self.empty_pressure = empty_pressure
        self.fill_mass = fill_pressure * volume / (gas_constant * fill_temperature)
        self.empty_mass = self.mass_at(empty_pressure)
        self.reset()

    @classmethod
    def from_config(cls, cfg: GasConfig) -> GasSupply:
        """The supply of a ``plant.gas:`` section."""
        return cls(cfg.isp, cfg.volume, cfg.fill_pressure, cfg.fill_temperature,
                   cfg.gas_constant, cfg.law, cfg.gamma, cfg.regulator_pressure, cfg.droop,
                   cfg.empty_pressure, cfg.enabled)

    def reset(self) -> None:
        """The tank as filled."""
        self.mass = self.fill_mass
        self.regulated = self.fill_pressure >= self.regulator_pressure
        self.empty = False

    @property
    def usable_kg(self) -> float:
        """The gas a filled tank delivers before it is empty [kg]."""
        return self.fill_mass - self.empty_mass

    @property
    def used_kg(self) -> float:
        """The gas used since the tank was filled [kg]."""
        return self.fill_mass - self.mass

    def mass_of_impulse(self, impulse_Ns: float) -> float:
        """The gas [kg] that delivers ``impulse_Ns`` [N s]: impulse / (Isp g0)."""
        return impulse_Ns / self.exhaust_velocity

    def pressure_at(self, mass: float) -> float:
        """The tank's pressure [Pa] holding ``mass`` [kg] (the tank law)."""
        return self.fill_pressure * (mass / self.fill_mass) ** self.k

    def mass_at(self, pressure: float) -> float:
        """The gas [kg] in the tank at ``pressure`` [Pa] (the inverse of the tank law)."""
        return self.fill_mass * (pressure / self.fill_pressure) ** (1.0 / self.k)

    @property
    def pressure(self) -> float:
        """The tank's pressure now [Pa]."""
        return self.pressure_at(self.mass)

    def regulated_fraction(self, n_open: int) -> float:
        """The regulator's droop curve: p_out / p_reg with ``n_open`` ≥ 1 valves open while
        the tank is above it, ``1 − droop (n − 1)`` (not below 0)."""
        return max(0.0, 1.0 - self.droop * (n_open - 1))

    def _unregulated(self, m: float, a: float, t: float) -> float:
        """The tank's mass after ``t`` [s] of ṁ = −a m^k from ``m`` [kg]."""
        if self.k == 1.0:
            return m * math.exp(-a * t)
        q = 1.0 - self.k
        return (m**q - q * a * t) ** (1.0 / q)

    def _time_to(self, m: float, m_end: float, a: float) -> float:
        """The time [s] ṁ = −a m^k takes from ``m`` down to ``m_end`` [kg]."""
        if self.k == 1.0:
            return math.log(m / m_end) / a
        q = 1.0 - self.k
        return (m**q - m_end**q) / (q * a)

    def step(self, nominal: float, n_open: int, dt: float) -> float:
        """Draw the gas of one physics step of ``dt`` [s] in which ``n_open`` valves are open
        with nominal thrusts summing to ``nominal`` [N]; return the step's mean thrust as a
        fraction of nominal (1 for an ideal supply)."""
        if not self.enabled:
            return 1.0
        if nominal <= 0.0 or n_open == 0 or self.empty:
            return 0.0
        c = self.exhaust_velocity
        m0 = m = self.mass
        left = dt
        target = self.regulator_pressure * self.regulated_fraction(n_open)
        if target <= 0.0:
            return 0.0
        m_reg = max(self.mass_at(target), self.empty_mass)  # regulated down to this mass
        if m > m_reg:
            rate = nominal * (target / self.regulator_pressure) / c
            t_reg = (m - m_reg) / rate
            if t_reg >= left:
                self.mass = m - rate * left
                return target / self.regulator_pressure
            m = m_reg
            left -= t_reg
        self.regulated = False
        a = nominal * self.fill_pressure / (self.regulator_pressure * c * self.fill_mass**self.k)
        if m <= self.empty_mass or self._time_to(m, self.empty_mass, a) <= left:
            m = self.empty_mass
            self.empty = True
        else:
            m = self._unregulated(m, a, left)
        self.mass = m
        return (m0 - m) * c / (nominal * dt)

    def draw(self, nominal: float, n_open: int, dt: float, steps: int) -> NDArray[np.float64]:
        """:meth:`step` over ``steps`` physics steps of ``dt`` [s] with the same valves open:
        each step's mean thrust as a fraction of nominal, shape (steps,). While the regulator
        holds its pressure over all of them, the tank's mass falls by their total at once."""
        if not self.enabled:
            return np.ones(steps)
        if nominal > 0.0 and n_open > 0 and not self.empty:
            fraction = self.regulated_fraction(n_open)
            target = self.regulator_pressure * fraction
            if target > 0.0:
                m_reg = max(self.mass_at(target), self.empty_mass)
                used = nominal * fraction / self.exhaust_velocity * (steps * dt)
                if self.mass - used > m_reg:
                    self.mass -= used
                    return np.full(steps, fraction)
        return np.array([self.step(nominal, n_open, dt) for _ in range(steps)])
