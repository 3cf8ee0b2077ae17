"""The truth plant node: the platform on the floor, integrated at 1 kHz or finer."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flatfloor.config import Config, ThrusterFault
from flatfloor.messages import topics
from flatfloor.messages.types import Message, PlatformState, ThrusterCommand, WheelCommand
from flatfloor.messages.types import PlantStats as PlantStatsMessage
from flatfloor.model.platform import NX, Platform
from flatfloor.runtime.node import EventSource, Node, Port, seconds_to_ns
from flatfloor.sim.actuators import ValveBank
from flatfloor.sim.floor import FloorMap
from flatfloor.sim.kernel import advance, contact_points


@dataclass
class ActuatorTotals:
    """What the actuators delivered so far (the truth, for metrics): running sums the plant
    adds to every step, published as the message :class:`flatfloor.messages.types.PlantStats`
    by :meth:`message`.

    impulse_Ns : thrust impulse, all thrusters [N s]; valve_open_s : valve-open time summed
    over the thrusters [s]; wheel_saturated_s : time the wheel spent at its speed limit [s].
    """

    impulse_Ns: float = 0.0
    valve_open_s: float = 0.0
    wheel_saturated_s: float = 0.0

    def message(self, stamp_ns: int) -> PlantStatsMessage:
        """The sums so far as the ``/plant/stats`` message, valid at ``stamp_ns`` [ns]."""
        return PlantStatsMessage(stamp_ns, float(self.impulse_Ns), float(self.valve_open_s),
                                 float(self.wheel_saturated_s))



class Plant(EventSource, Node):
    """Truth plant: RK4 at ``dt`` with the last commands held between ticks.

    Inputs ``thrusters`` (:class:`ThrusterCommand`, ``/cmd/thrusters``) and ``wheel``
    (:class:`WheelCommand`, ``/cmd/wheel``); a missing command means valves closed and no
    torque. Output ``state`` (:class:`PlatformState`, ``/truth/state``): ``step(t)``
    integrates over [t, t + period) and publishes the state at t + period.

    Parameters
    ----------
    platform : the truth platform (``plant:`` config; model errors already applied)
    floor : the height map
    x0 : ndarray, shape (7,) — initial state
    period_ns : node period [ns]; a whole number of physics steps
    dt : physics step [s] (1 kHz or finer)
    contact : "pads" (three pads) or "single" (one contact at the centre, as the paper)
    valves : the valve model
    wheel_friction : (viscous [N m s/rad], Coulomb [N m])
    fault_schedule : thruster faults applied at their time (at the start of the plant period
        that contains it)
    area : usable floor (X, Y) [m]; when the platform's edge leaves it, ``left_floor`` is set
        and the event logged (the executor then stops the run)

    Outputs: ``state`` (the truth at the end of each period) and ``stats`` (the actuators'
    running totals, :class:`~flatfloor.messages.types.PlantStats`, on ``/plant/stats``).
    What happened (faults, wheel saturation, leaving the floor) is reported on ``events``.
    """

    name = "plant"
    inputs = {
        "thrusters": Port(topics.CMD_THRUSTERS, ThrusterCommand, optional=True),
        "wheel": Port(topics.CMD_WHEEL, WheelCommand, optional=True),
    }
    outputs = {
        "state": Port(topics.TRUTH_STATE, PlatformState),
        "stats": Port(topics.PLANT_STATS, PlantStatsMessage),
        "events": EventSource.events_port("plant"),
    }

    def __init__(
        self,
        platform: Platform,
        floor: FloorMap,
        x0: NDArray[np.float64],
        period_ns: int,
        dt: float = 0.001,
        contact: str = "pads",
        valves: ValveBank | None = None,
        wheel_friction: tuple[float, float] = (0.0, 0.0),
        fault_schedule: Sequence[ThrusterFault] = (),
        area: tuple[float, float] | None = None,
    ) -> None:
        self.platform = platform
        self.floor = floor
        self.x0 = np.array(x0, dtype=float).reshape(NX)
        self.dt = dt
        self.dt_ns = seconds_to_ns(dt)
        if period_ns % self.dt_ns:
            raise ValueError(f"plant period {period_ns} ns is not a multiple of dt {dt} s")
        self.period_ns = period_ns
        self.steps = period_ns // self.dt_ns
        self.valves = valves or ValveBank(platform.n_thrusters)
        p = platform
        self._kernel_args = (
            dt, p.mass, p.inertia, p.wheel_inertia, p.wrench_matrix, p.wheel_torque_limit,
            p.wheel_speed_limit, wheel_friction[0], wheel_friction[1],
            contact_points(platform, contact), *floor.kernel_args(),
        )
        self._u = np.zeros((self.steps, platform.nu))
        self._no_command = np.zeros(platform.n_thrusters, dtype=bool)
        self._no_command.setflags(write=False)
        self.fault_schedule = sorted(fault_schedule, key=lambda f: f.at)
        self.area = area
        self.reset(0)

    @classmethod
    def from_config(cls, cfg: Config, floor: FloorMap, period_ns: int) -> Plant:
        """The plant of a run's configuration, starting at ``scenario.initial_state``."""
        p = cfg.plant
        delay = p.valve_delay if isinstance(p.valve_delay, tuple) else (p.valve_delay,) * 2
        platform = p.to_platform()
        valves = ValveBank(
            platform.n_thrusters,
            seconds_to_ns(delay[0]),
            seconds_to_ns(delay[1]),
            p.failed_thrusters,
            p.stuck_open_thrusters,
        )
        return cls(
            platform,
            floor,
            np.array(cfg.scenario.initial_state),
            period_ns,
            cfg.sim.dt,
            cfg.floor.contact,
            valves,
            (p.wheel_friction_viscous, p.wheel_friction_coulomb),
            p.fault_schedule,
            cfg.floor.area,
        )

    def reset(self, t_ns: int) -> dict[str, Message]:
        self.x = self.x0.copy()
        self.valves.reset()
        self.stats = ActuatorTotals()
        self._profile: object = None
        self._torque = 0.0
        self._open_s = self._impulse = 0.0
        self.reset_events()
        self.left_floor = False
        self._next_fault = 0
        self._wheel_saturated = False
        for i in np.flatnonzero(self.valves.failed):
            self._log(t_ns, f"thruster {i} failed (from the start)")
        for i in np.flatnonzero(self.valves.stuck_open):
            self._log(t_ns, f"thruster {i} stuck open (from the start)")
        return {"state": PlatformState(t_ns, self.x.copy()), "stats": self.stats.message(t_ns),
                **self.take_events(t_ns)}

    def _log(self, t_ns: int, what: str) -> None:
        self.report(t_ns, what)

    def _apply_faults(self, t_ns: int) -> None:
        end = t_ns + self.period_ns
        while self._next_fault < len(self.fault_schedule):
            f = self.fault_schedule[self._next_fault]
            if seconds_to_ns(f.at) >= end:
                break
            self.valves.set_fault(f.thruster, f.fault)
            self._log(t_ns, f"thruster {f.thruster} {f.fault.replace('_', ' ')}")
            self._next_fault += 1

    def _check_floor(self, t_ns: int) -> None:
        if self.area is None or self.left_floor:
            return
        r = self.platform.radius
        x0, x1 = self.x[:2].tolist()
        if abs(x0) + r > self.area[0] / 2 or abs(x1) + r > self.area[1] / 2:
            self.left_floor = True
            self._log(
                t_ns, f"platform left the floor at ({x0:.3f}, {x1:.3f}) m; the run stops"
            )

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        if self._next_fault < len(self.fault_schedule):
            self._apply_faults(t_ns)
        cmd = inputs.get("thrusters")
        wheel = inputs.get("wheel")
        on = (
            np.asarray(cmd.on, dtype=bool)
            if isinstance(cmd, ThrusterCommand)
            else self._no_command
        )
        profile = self.valves.open_profile(t_ns, on, self.steps, self.dt_ns)
        torque = wheel.torque if isinstance(wheel, WheelCommand) else 0.0
        u = self._u
        if profile is not self._profile or torque != self._torque:  # else: u is unchanged
            u[:, 0] = torque
            np.multiply(profile, self.platform.forces, out=u[:, 1:])
            open_steps = profile.sum(axis=0)
            self._open_s = float(open_steps.sum()) * self.dt
            self._impulse = float(open_steps @ self.platform.forces) * self.dt
            self._profile, self._torque = profile, torque
        self.x, saturated = advance(self.x, u, *self._kernel_args)
        stats = self.stats
        stats.valve_open_s += self._open_s
        stats.impulse_Ns += self._impulse
        stats.wheel_saturated_s += saturated * self.dt
        if (saturated > 0) != self._wheel_saturated:
            self._wheel_saturated = saturated > 0
            self._log(t_ns, "wheel speed limit reached: torque withheld" if saturated else
                      "wheel back within its speed limit")
        t_end = t_ns + self.period_ns
        if self.area is not None and not self.left_floor:
            self._check_floor(t_end)
        out = {"state": PlatformState(t_end, self.x.copy()), "stats": stats.message(t_end)}
        return out | self.take_events(t_ns) if self._pending else out
