"""The truth plant node: the platform on the floor, integrated at 1 kHz or finer.

The state the plant publishes (``/truth/state``) is that of the platform's geometric centre,
the point the planner plans, the controller tracks and the metrics measure. With a centre of
mass off that centre (``plant.com_offset``) the kernel integrates the centre of mass's state
and the plant converts it (:meth:`Platform.centre_state`)."""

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
from flatfloor.sim.actuators import GasSupply, ValveBank
from flatfloor.sim.floor import FloorMap
from flatfloor.sim.kernel import advance, contact_loads, contact_points


@dataclass
class ActuatorTotals:
    """What the actuators delivered so far (the truth, for metrics): running sums the plant
    adds to every step, published as the message :class:`flatfloor.messages.types.PlantStats`
    by :meth:`message`.

    impulse_Ns : thrust impulse, all thrusters [N s]; valve_open_s : valve-open time summed
    over the thrusters [s]; wheel_saturated_s : time the wheel spent at its speed limit [s];
    gas_used_kg : gas drawn from the tank [kg] (impulse / (Isp g0) with an ideal supply);
    gas_usable_kg : the gas a filled tank delivers [kg] (for the endurance).
    """

    impulse_Ns: float = 0.0
    valve_open_s: float = 0.0
    wheel_saturated_s: float = 0.0
    gas_used_kg: float = 0.0
    gas_usable_kg: float = 0.0

    def message(self, stamp_ns: int) -> PlantStatsMessage:
        """The sums so far as the ``/plant/stats`` message, valid at ``stamp_ns`` [ns]."""
        return PlantStatsMessage(stamp_ns, float(self.impulse_Ns), float(self.valve_open_s),
                                 float(self.wheel_saturated_s), float(self.gas_used_kg),
                                 float(self.gas_usable_kg))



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
    motor_time_constant : the wheel motor's first-order lag [s] (0: none)
    air_bearing : the bearings' residual (F_x, F_y) body frame [N], torque [N m], viscous
        force [N s/m] and torque [N m s/rad] coefficients
    gas : the thrusters' gas supply (default: an ideal one with the default tank, which
        only accounts for the gas used)
    gyration_radius : radius of gyration of the gas about the centre of mass [m]: with an
        enabled supply the mass falls by the gas used and the inertia by that times its
        square (both updated at the start of each plant period)

    Outputs: ``state`` (the truth at the end of each period, of the geometric centre) and
    ``stats`` (the actuators' running totals, :class:`~flatfloor.messages.types.PlantStats`,
    on ``/plant/stats``). What happened (faults, wheel saturation, leaving the floor, the gas
    running down and out) is reported on ``events``.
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
        motor_time_constant: float = 0.0,
        air_bearing: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0),
        gas: GasSupply | None = None,
        gyration_radius: float = 0.0,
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
        self.gas = gas if gas is not None else GasSupply(enabled=False)
        self.gyration_radius = gyration_radius
        self.contact = contact
        p = platform
        self._wheel_friction = wheel_friction
        self._pads = contact_points(platform, contact)
        self._floor_args = floor.kernel_args()
        self._kernel_args = self._args(p.mass, p.inertia)
        # the optional effects: off, the kernel's fast path runs exactly as without them
        self._extra = np.array([motor_time_constant, *air_bearing], dtype=float)
        self._fidelity = bool(
            p.com_offset.any() or self._extra.any() or self.gas.enabled)
        self._loads = contact_loads(platform, contact, p.mass)
        self._motor = np.zeros(1)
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
        b = p.air_bearing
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
            motor_time_constant=p.wheel_motor_time_constant,
            air_bearing=(b.force[0], b.force[1], b.torque, b.damping, b.angular_damping),
            gas=GasSupply.from_config(p.gas),
            gyration_radius=p.gas.gyration_radius,
        )

    def _args(self, mass: float, inertia: float) -> tuple[object, ...]:
        """The kernel's arguments after the state and the inputs, for ``mass`` [kg] and
        ``inertia`` [kg m²]."""
        p = self.platform
        return (self.dt, mass, inertia, p.wheel_inertia, p.wrench_matrix, p.wheel_torque_limit,
                p.wheel_speed_limit, self._wheel_friction[0], self._wheel_friction[1],
                self._pads, *self._floor_args)

    def reset(self, t_ns: int) -> dict[str, Message]:
        self.x = self.x0.copy()
        self._xc = self.platform.com_state(self.x).copy()  # the state the kernel integrates
        self._motor[0] = 0.0
        self.valves.reset()
        self.gas.reset()
        self.stats = ActuatorTotals(gas_usable_kg=self.gas.usable_kg)
        self._gas_low = self._gas_out = False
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
        if self._fidelity:
            saturated = self._advance_fidelity(t_ns, profile, torque)
        else:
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
        stats.gas_used_kg = (self.gas.used_kg if self.gas.enabled
                             else self.gas.mass_of_impulse(stats.impulse_Ns))
        if (saturated > 0) != self._wheel_saturated:
            self._wheel_saturated = saturated > 0
            self._log(t_ns, "wheel speed limit reached: torque withheld" if saturated else
                      "wheel back within its speed limit")
        t_end = t_ns + self.period_ns
        if self.area is not None and not self.left_floor:
            self._check_floor(t_end)
        out = {"state": PlatformState(t_end, self.x.copy()), "stats": stats.message(t_end)}
        return out | self.take_events(t_ns) if self._pending else out

    def _advance_fidelity(self, t_ns: int, profile: NDArray[np.bool_], torque: float) -> int:
        """One period with the optional effects (centre of mass, air bearings, motor lag, gas
        supply): the kernel's full path on the centre of mass's state. Returns the steps in
        which the wheel's speed limit withheld torque."""
        p = self.platform
        u = self._u
        gas = self.gas
        if gas.enabled:  # mass, inertia and the pads' loads of the gas left at the start
            used = gas.used_kg
            mass = p.mass - used
            self._kernel_args = self._args(mass, p.inertia - used * self.gyration_radius**2)
            self._loads = contact_loads(p, self.contact, mass)
            nominal = profile @ p.forces  # (steps,) [N]
            n_open = profile.sum(axis=1)
            scale = np.empty(self.steps)
            edges = np.flatnonzero((nominal[1:] != nominal[:-1]) | (n_open[1:] != n_open[:-1]))
            starts = [0, *(edges + 1).tolist(), self.steps]
            for a, b in zip(starts[:-1], starts[1:], strict=True):
                scale[a:b] = gas.draw(float(nominal[a]), int(n_open[a]), self.dt, b - a)
            np.multiply(profile, p.forces, out=u[:, 1:])
            u[:, 1:] *= scale[:, None]
            self._impulse = float(nominal @ scale) * self.dt
            self._report_gas(t_ns)
        else:
            np.multiply(profile, p.forces, out=u[:, 1:])
            self._impulse = float(profile.sum(axis=0) @ p.forces) * self.dt
        u[:, 0] = torque
        self._open_s = float(profile.sum()) * self.dt
        self._profile = None  # the fast path's cache no longer describes u
        self._xc, saturated = advance(self._xc, u, *self._kernel_args, self._loads,
                                      self._extra, self._motor)
        self.x = p.centre_state(self._xc).copy()
        return int(saturated)

    def _report_gas(self, t_ns: int) -> None:
        gas = self.gas
        if not gas.regulated and not self._gas_low:
            self._gas_low = True
            self._log(t_ns, f"gas tank below the regulator's pressure ({gas.pressure / 1e5:.3g} "
                            "bar): the thrust falls as the tank blows down")
        if gas.empty and not self._gas_out:
            self._gas_out = True
            self._log(t_ns, f"out of gas: the tank is at {gas.pressure / 1e5:.3g} bar; "
                            "the thrusters give no thrust")
