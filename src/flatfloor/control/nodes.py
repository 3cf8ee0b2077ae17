"""The tracker's nodes: observer, planner, controller and modulator (the paper's Figure 3).

Each wraps one algorithm (:mod:`~flatfloor.control.observer`, :mod:`~flatfloor.control.planner`,
:mod:`~flatfloor.control.tvlqr`, :mod:`~flatfloor.control.modulators`) and talks only through
topics. Nothing here imports the simulator's truth.

Data flow within a controller tick t: the observer fuses the latest measurement with the
commands sent at the previous tick → the controller computes the continuous request of the
relaxed model about the planned trajectory → the modulator allocates it to the thrusters and
turns it into valve commands held until the next tick.

The wrappers take any implementation of their role (the protocols of
:mod:`flatfloor.control.roles`, chosen by ``controller.type``, ``observer.type`` and
``modulator.type``); an implementation whose output has the wrong shape or is not finite
fails its node (a one-line fault naming the node, the time and the implementation; the run
ends keeping what ran).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from flatfloor.control.observer import MeasurementSync
from flatfloor.control.roles import Controller, Modulator, Observer
from flatfloor.control.trajectory import Trajectory
from flatfloor.messages import topics
from flatfloor.messages.types import (
    ControlRequest,
    Message,
    MocapPose,
    PlannedTrajectory,
    ReferenceState,
    StateEstimate,
    ThrusterCommand,
    ThrusterHealth,
    WheelCommand,
    WheelEncoder,
)
from flatfloor.model.platform import Platform
from flatfloor.runtime.node import NS_PER_S, EventSource, Node, Port


def _checked(
    value: object, shape: tuple[int, ...], what: str, dtype: type = float
) -> NDArray[np.float64]:
    """``value`` as a finite array of ``shape``, or a one-line error naming the
    implementation (a fault of that module while running: ValueError)."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{what} returned {type(value).__name__}, not numbers") from None
    if arr.shape != shape:
        raise ValueError(f"{what} returned shape {arr.shape}, expected {shape}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise ValueError(f"{what} returned a non-finite value")
    return arr


def trajectory_message(stamp_ns: int, traj: Trajectory) -> PlannedTrajectory:
    return PlannedTrajectory(stamp_ns, traj.t, traj.x, traj.u, traj.dx)


def message_trajectory(msg: PlannedTrajectory) -> Trajectory:
    return Trajectory(msg.t, msg.x, msg.u, msg.dx)


class PlannerNode(Node):
    """Publishes the planned trajectory on ``/planner/trajectory``.

    A closed plan flown for several laps is published a window of two laps at a time, anew at
    the start of each lap, so the controller (which rebuilds its gains for each trajectory it
    receives) never holds more than two laps however long the run.

    Parameters
    ----------
    trajectory : the plan to follow (made by :class:`~flatfloor.control.planner.Planner`);
        for ``laps`` > 1, one lap of a closed plan
    period_ns : node period [ns]
    laps : how many times the plan is flown
    """

    name = "planner"
    inputs: Mapping[str, Port] = {}
    outputs = {"trajectory": Port(topics.PLANNER_TRAJECTORY, PlannedTrajectory)}

    def __init__(self, trajectory: Trajectory, period_ns: int, laps: int = 1) -> None:
        self.trajectory = trajectory
        self.period_ns = period_ns
        self.laps = laps
        self.lap_ns = int(round(trajectory.duration * NS_PER_S))

    def window(self, lap: int) -> Trajectory:
        """The plan for laps ``lap`` and ``lap + 1`` (the last lap alone)."""
        if self.laps == 1:
            return self.trajectory
        lap_s = self.lap_ns / NS_PER_S
        laps = range(lap, min(lap + 2, self.laps))
        return Trajectory.concatenate(
            [self.trajectory.shifted(k * lap_s) for k in laps]
        )

    def reset(self, t_ns: int) -> dict[str, Message]:
        return {"trajectory": trajectory_message(t_ns, self.window(0))}

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        if self.laps > 1 and t_ns > 0 and t_ns % self.lap_ns == 0:
            lap = t_ns // self.lap_ns
            if lap < self.laps:
                return {"trajectory": trajectory_message(t_ns, self.window(lap))}
        return {}


class ObserverNode(EventSource, Node):
    """State estimation from motion capture, wheel encoder and the commands actually sent.

    Inputs: ``mocap`` (``/mocap/pose``), ``encoder`` (``/wheel/encoder``), ``thrusters`` and
    ``wheel`` (``/cmd/*``, the commands sent at the previous tick and held since), and any
    ``extra_inputs`` (the run's other sensors: each new message on one is handed to the
    observer's ``measure(port, message)`` before the step, if the observer has that method).
    Outputs: ``estimate`` (``/observer/estimate``) and ``events`` (``/observer/events``:
    rejected measurements, re-initialisations). A tick without a new motion-capture sample is
    a prediction-only step.

    Parameters
    ----------
    observer : any :class:`~flatfloor.control.roles.Observer`: ``reset(x0, P0, t0)``,
        ``step(t, y, y_time, u_sent) -> x̂``, the estimate ``x`` and its covariance ``P``
    platform : the controller's model (forces of the thrusters)
    x0 : initial estimate, shape (7,)
    period_ns : node period [ns]
    extra_inputs : port name → port of further measurements (optional inputs)
    """

    name = "observer"
    inputs = {
        "mocap": Port(topics.MOCAP_POSE, MocapPose),
        "encoder": Port(topics.WHEEL_ENCODER, WheelEncoder),
        "thrusters": Port(topics.CMD_THRUSTERS, ThrusterCommand),
        "wheel": Port(topics.CMD_WHEEL, WheelCommand),
    }
    outputs = {"estimate": Port(topics.OBSERVER_ESTIMATE, StateEstimate),
               "events": EventSource.events_port("observer")}

    def __init__(
        self, observer: Observer, platform: Platform, x0: NDArray[np.float64], period_ns: int,
        extra_inputs: Mapping[str, Port] | None = None,
    ) -> None:
        extra = dict(extra_inputs or {})
        clash = set(extra) & set(type(self).inputs)
        if clash:
            raise ValueError(f"observer: extra input {sorted(clash)[0]!r} is a port it has")
        self.inputs = {**type(self).inputs,
                       **{k: Port(p.topic, p.type, optional=True) for k, p in extra.items()}}
        self.extra = tuple(extra)
        self._measure = getattr(observer, "measure", None) if extra else None
        self.observer = observer
        self.platform = platform
        self.x0 = np.asarray(x0, dtype=float)
        self.period_ns = period_ns
        self._sync = MeasurementSync()

    def reset(self, t_ns: int) -> dict[str, Message]:
        self.observer.reset(self.x0, None, t_ns / NS_PER_S)
        self._sync.reset()
        self.missed = 0
        self.reset_events()
        self._counts = (0, 0)
        self._seen: dict[str, Message | None] = dict.fromkeys(self.extra)
        return {"estimate": self._estimate(t_ns)}

    def warm_up(self, inputs: Mapping[str, Message | None]) -> None:
        """Run a copy of the observer through one prediction and a full and a pose-only
        measurement update, so that what it compiles or loads on first use is ready before a
        real-time run's clock starts (this node is untouched; ``inputs`` is not used)."""
        twin = copy.deepcopy(self.observer)
        twin.reset(self.x0, None, 0.0)
        h = self.period_ns / NS_PER_S
        twin.step(h, None, None, np.zeros(self.platform.nu))
        twin.step(2 * h, self.x0.copy(), h, np.zeros(self.platform.nu))
        pose_only = self.x0.copy()  # a motion capture without velocity (the partial update)
        pose_only[3:] = np.nan
        twin.step(3 * h, pose_only, 3 * h, np.zeros(self.platform.nu))

    def _estimate(self, t_ns: int) -> StateEstimate:
        obs = self.observer
        what = f"observer.type: {type(obs).__name__}"
        x = np.array(_checked(obs.x, (7,), f"{what}.x"))
        p = np.array(_checked(obs.P, (7, 7), f"{what}.P"))
        return StateEstimate(t_ns, x, p)

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        u = np.zeros(self.platform.nu)
        cmd = inputs.get("thrusters")
        if isinstance(cmd, ThrusterCommand):
            u[1:] = np.where(cmd.on, self.platform.forces, 0.0)
        wheel = inputs.get("wheel")
        if isinstance(wheel, WheelCommand):
            lim = self.platform.wheel_torque_limit
            u[0] = min(max(wheel.torque, -lim), lim)
        pose = inputs.get("mocap")
        if isinstance(pose, MocapPose) and pose.stamp_ns > t_ns:
            pose = None  # stamped after this tick (another machine's clock): fuse it next tick
        enc = inputs.get("encoder")
        y, y_time = self._sync.pair(
            pose if isinstance(pose, MocapPose) else None,
            enc if isinstance(enc, WheelEncoder) else None,
        )
        if y is None:
            self.missed += 1
        if self._measure is not None:
            for port in self.extra:
                msg = inputs.get(port)
                if msg is not None and msg is not self._seen[port] and msg.stamp_ns <= t_ns:
                    self._seen[port] = msg
                    self._measure(port, msg)
        self.observer.step(t_ns / NS_PER_S, y, y_time, u)
        counts = (
            int(getattr(self.observer, "rejected", 0)),
            int(getattr(self.observer, "reinitialised", 0)),
        )
        if counts != self._counts:
            what = (
                "estimate re-initialised from the measurements after repeated rejections"
                if counts[1] > self._counts[1]
                else "measurement rejected by the innovation gate"
            )
            self.report(t_ns, what)
            self._counts = counts
        return {"estimate": self._estimate(t_ns), **self.take_events(t_ns)}


class ControllerNode(EventSource, Node):
    """Feedback about the planned trajectory: continuous control of the relaxed model.

    Inputs: ``estimate`` (``/observer/estimate``), ``trajectory`` (``/planner/trajectory``),
    and the commands the modulator sent (``thrusters``, ``wheel``: ``/cmd/*``, optional), and
    the motion capture and the wheel encoder (``mocap``, ``/mocap/pose``; ``encoder``,
    ``/wheel/encoder``; optional).
    Outputs: ``request`` (``/controller/request``) and the ``reference`` being tracked
    (``/controller/reference``).

    Optional methods of a controller, used when it has them:

    - ``sent(t, on, tau)``: each new command of the modulator (valves ``on``, bool, shape
      (n,); wheel torque ``tau`` [N m]; sent at ``t`` [s] and held since) is handed to it
      before its next step, so that it can account for what was really commanded (e.g. the
      impulse a modulator still owes, :mod:`flatfloor.control.tracker`);
    - ``measured(stamp, velocity)``: each new motion-capture sample's velocity (ẋ, ẏ, θ̇),
      world frame, taken at ``stamp`` [s] (``mocap``, ``/mocap/pose``, optional; NaN where
      the capture gives only the pose), e.g. for the tracker's fault monitor;
    - ``measured_wheel(stamp, speed)``: each new wheel-encoder reading [rad/s] taken at
      ``stamp`` [s] (``encoder``, ``/wheel/encoder``, optional);
    - ``handover(previous)``: a controller built for a new trajectory is given the one it
      replaces, to carry over what it has learnt (a disturbance estimate, …);
    - ``warm_up()``: called on the controller built in :meth:`warm_up`, before a real-time
      run's clock starts.

    Parameters
    ----------
    make_controller : builds a :class:`~flatfloor.control.roles.Controller`
        (``step(t, x̂) -> u``) for a trajectory; called whenever a new trajectory arrives.
        A controller with a ``reference(t) -> (x_ref, u_ref, …)`` method publishes that as
        the reference; others publish the trajectory at t
    period_ns : node period [ns]
    """

    name = "controller"
    inputs = {
        "estimate": Port(topics.OBSERVER_ESTIMATE, StateEstimate),
        "trajectory": Port(topics.PLANNER_TRAJECTORY, PlannedTrajectory),
        "thrusters": Port(topics.CMD_THRUSTERS, ThrusterCommand, optional=True),
        "wheel": Port(topics.CMD_WHEEL, WheelCommand, optional=True),
        "mocap": Port(topics.MOCAP_POSE, MocapPose, optional=True),
        "encoder": Port(topics.WHEEL_ENCODER, WheelEncoder, optional=True),
    }
    outputs = {
        "request": Port(topics.CONTROLLER_REQUEST, ControlRequest),
        "reference": Port(topics.CONTROLLER_REFERENCE, ReferenceState),
        "health": Port(topics.CONTROLLER_THRUSTER_HEALTH, ThrusterHealth),
        "events": EventSource.events_port("controller"),
    }

    def __init__(
        self, make_controller: Callable[[Trajectory], Controller], period_ns: int
    ) -> None:
        self.make_controller = make_controller
        self.period_ns = period_ns

    def warm_up(self, inputs: Mapping[str, Message | None]) -> None:
        """Build the controller of a trajectory known before the run (``inputs``:
        ``trajectory``), so that the first step does not spend a real-time tick on it. The
        step that first sees that very message uses it, once; the node's behaviour is
        otherwise unchanged."""
        msg = inputs.get("trajectory")
        if isinstance(msg, PlannedTrajectory):
            controller = self.make_controller(message_trajectory(msg))
            warm = getattr(controller, "warm_up", None)
            if callable(warm):  # what the controller builds on first use (a re-planner)
                warm()
            self._prebuilt = (msg, controller)

    def reset(self, t_ns: int) -> dict[str, Message]:
        self._traj_msg: PlannedTrajectory | None = None
        self.controller: Controller | None = None
        self.trajectory: Trajectory | None = None
        self._cmd: ThrusterCommand | None = None
        self._pose: MocapPose | None = None
        self._enc: WheelEncoder | None = None
        self._usable: NDArray[np.bool_] | None = None
        self.reset_events()
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        msg = inputs.get("trajectory")
        if isinstance(msg, PlannedTrajectory) and msg is not self._traj_msg:
            self._traj_msg = msg
            self.trajectory = message_trajectory(msg)
            previous = self.controller
            pre = getattr(self, "_prebuilt", None)
            if pre is not None and pre[0] is msg:
                self.controller, self._prebuilt = pre[1], None
            else:
                self.controller = self.make_controller(self.trajectory)
            handover = getattr(self.controller, "handover", None)
            if previous is not None and callable(handover):
                handover(previous)
        cmd = inputs.get("thrusters")
        if isinstance(cmd, ThrusterCommand) and cmd is not self._cmd and cmd.stamp_ns <= t_ns:
            self._cmd = cmd
            sent = getattr(self.controller, "sent", None)
            if callable(sent):
                wheel = inputs.get("wheel")
                tau = float(wheel.torque) if isinstance(wheel, WheelCommand) else 0.0
                sent(cmd.stamp_ns / NS_PER_S, np.asarray(cmd.on, dtype=bool), tau)
        enc = inputs.get("encoder")
        if isinstance(enc, WheelEncoder) and enc is not self._enc and enc.stamp_ns <= t_ns:
            self._enc = enc
            wheel = getattr(self.controller, "measured_wheel", None)
            if callable(wheel):
                wheel(enc.stamp_ns / NS_PER_S, float(enc.speed))
        pose = inputs.get("mocap")
        if isinstance(pose, MocapPose) and pose is not self._pose and pose.stamp_ns <= t_ns:
            self._pose = pose
            measured = getattr(self.controller, "measured", None)
            if callable(measured):
                measured(pose.stamp_ns / NS_PER_S, np.array(
                    [pose.velocity[0], pose.velocity[1], pose.angular_velocity], dtype=float))
        est = inputs.get("estimate")
        if self.controller is None or self.trajectory is None or not isinstance(
            est, StateEstimate
        ):
            return {}
        t = t_ns / NS_PER_S
        u = _checked(
            self.controller.step(t, est.x),
            (self.trajectory.nu,),
            f"controller.type: {type(self.controller).__name__}.step",
        )
        reference = getattr(self.controller, "reference", None)
        if reference is not None:  # the controller's own (cached) reference
            x_ref, u_ref = reference(t)[:2]
        else:
            tt = min(t, self.trajectory.tf)
            x_ref, u_ref = self.trajectory.state(tt), self.trajectory.input(tt)
        ref = ReferenceState(t_ns, np.asarray(x_ref), np.asarray(u_ref))
        out: dict[str, Message] = {"request": ControlRequest(t_ns, u), "reference": ref}
        faults = getattr(self.controller, "faults", None)
        if isinstance(faults, list):
            for when, what in faults:
                self.report(int(round(float(when) * NS_PER_S)), str(what))
            faults.clear()
        usable = getattr(self.controller, "usable", None)
        if usable is not None:
            mask = np.array(usable, dtype=bool).reshape(-1)
            if self._usable is None or not np.array_equal(mask, self._usable):
                self._usable = mask
                out["health"] = ThrusterHealth(t_ns, mask.copy())
        return {**out, **self.take_events(t_ns)}


class ModulatorNode(Node):
    """Continuous request → thruster valve commands and wheel torque.

    The request's thruster forces are first allocated to non-negative forces that give the
    same wrench (so no authority is lost to clipping), then modulated into on/off commands held
    for one period. The wheel torque passes through, clipped to its limit.

    Input ``request`` (``/controller/request``); outputs ``thrusters`` (``/cmd/thrusters``)
    and ``wheel`` (``/cmd/wheel``). A thruster the controller no longer uses (``health``,
    ``/controller/thruster_health``, optional) is never opened: a modulator with a
    ``disable(i)`` method (the wrench Σ∆) is told, and re-allocates among the others; for
    any other its request is zeroed.

    Parameters
    ----------
    modulator : any :class:`~flatfloor.control.roles.Modulator`: ``reset()`` and
        ``step(t, f_request) -> bool[n]``
    allocate : request u, shape (1 + n,) → an equivalent one with non-negative forces
    platform : the controller's model
    period_ns : node period [ns]
    """

    name = "modulator"
    inputs = {"request": Port(topics.CONTROLLER_REQUEST, ControlRequest),
              "health": Port(topics.CONTROLLER_THRUSTER_HEALTH, ThrusterHealth, optional=True)}
    outputs = {
        "thrusters": Port(topics.CMD_THRUSTERS, ThrusterCommand),
        "wheel": Port(topics.CMD_WHEEL, WheelCommand),
    }

    def __init__(
        self,
        modulator: Modulator,
        allocate: Callable[[NDArray[np.float64]], NDArray[np.float64]],
        platform: Platform,
        period_ns: int,
    ) -> None:
        self.modulator = modulator
        self.allocate = allocate
        self.platform = platform
        self.period_ns = period_ns
        attach = getattr(modulator, "attach", None)
        if callable(attach):  # a modulator that allocates itself is given the geometry
            attach(platform)
        self._modulate = getattr(modulator, "modulate", None)

    def warm_up(self, inputs: Mapping[str, Message | None]) -> None:
        """Step a copy of the node with a request for every thruster and the wheel, so that
        what the modulator compiles or loads on first use (the wrench Σ∆'s kernel) is ready
        before a real-time run's clock starts (this node is untouched)."""
        twin = copy.deepcopy(self)
        twin.reset(0)
        u = np.concatenate([[0.1 * self.platform.wheel_torque_limit],
                            0.5 * np.asarray(self.platform.forces, dtype=float)])
        twin.step(self.period_ns, {"request": ControlRequest(self.period_ns, u)})

    def reset(self, t_ns: int) -> dict[str, Message]:
        self.modulator.reset()
        self._health: ThrusterHealth | None = None
        self._usable = np.ones(self.platform.n_thrusters, dtype=bool)
        n = self.platform.n_thrusters
        return {
            "thrusters": ThrusterCommand(t_ns, np.zeros(n, dtype=bool)),
            "wheel": WheelCommand(t_ns, 0.0),
        }

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        req = inputs.get("request")
        n = self.platform.n_thrusters
        health = inputs.get("health")
        if isinstance(health, ThrusterHealth) and health is not self._health:
            self._health = health
            mask = np.asarray(health.usable, dtype=bool).reshape(-1)
            if mask.shape == (n,):
                disable = getattr(self.modulator, "disable", None)
                for i in np.flatnonzero(self._usable & ~mask):
                    if callable(disable):
                        disable(int(i))
                self._usable = self._usable & mask
        if not isinstance(req, ControlRequest):
            on = np.zeros(n, dtype=bool)
            tau = 0.0
        elif callable(self._modulate):
            what = f"modulator.type: {type(self.modulator).__name__}.modulate"
            on_raw, tau_raw = self._modulate(t_ns / NS_PER_S, np.asarray(req.u, dtype=float))
            on = _checked(on_raw, (n,), what, bool)
            lim = self.platform.wheel_torque_limit
            tau = float(min(max(float(_checked(tau_raw, (), what)), -lim), lim))
        else:
            u = self.allocate(req.u)
            on = _checked(
                self.modulator.step(t_ns / NS_PER_S, np.where(self._usable, u[1:], 0.0)),
                (n,),
                f"modulator.type: {type(self.modulator).__name__}.step",
                bool,
            )
            lim = self.platform.wheel_torque_limit
            tau = float(min(max(u[0], -lim), lim))
        on = on & self._usable
        return {"thrusters": ThrusterCommand(t_ns, on), "wheel": WheelCommand(t_ns, tau)}
