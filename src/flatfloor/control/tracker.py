"""The default tracker: a time-varying LQR that spends gas only where it lowers the error
(docs/design.md §4, "The default tracker").

A binary thruster gives its impulse in pulses of f̄ h (1 N s: 4.4 mm/s on the ESA
platform), and cold gas is what limits a run on a floating platform. Three things make a
tracker of the paper's kind spend many times the least impulse that its plan needs
(``impulse_lower_bound_Ns``), and this controller removes each:

- **The heading steered by thruster couples.** With the wheel first (``wheel_first``), the
  LQR is designed on the inputs v = (τ_w, F_x, F_y, τ_T) — wheel torque, body force and the
  thrusters' torque — mapped to the thrusters by u = T v, T = diag(1, W⁺) (W the thruster
  columns of :attr:`~flatfloor.model.platform.Platform.wrench_matrix`, W⁺ its
  pseudo-inverse), with the thrusters' torque priced by ``max_thruster_torque`` [N m]
  (Bryson): the wheel turns the platform, and the thrusters' torque serves only to unload
  the wheel, which the LQR does as the wheel speed drifts from the plan's own wheel profile
  (the plan's momentum need is its reference). The price of the wheel's speed error,
  ``max_wheel_speed_error``, sets how early.
- **A stiff loop against a steady floor.** The floor's slope pushes with a force that
  changes slowly along the path; a stiff position loop holds against it by firing on every
  bit of noise. A disturbance observer estimates the world-frame force d_F [N] and the body
  torque d_τ [N m] that the commands actually sent do not explain, ::

      d ← d + (h / T_d) (m (v̂_k − v̂_{k−1}) / h − F_sent, I (ω̂_k − ω̂_{k−1}) / h − τ_sent − d)

  (a first-order filter of the unexplained acceleration over T_d =
  ``disturbance_time_constant``, ``disturbance_torque_time_constant``), and the controller
  feeds −d forward (the force to the thrusters, the torque to the wheel). That is integral
  action that cannot wind up: it estimates a force, not an integral of the error, and the
  feedback can be soft on the velocity (10 cm/s instead of 5 cm/s).
- **The same pulse corrected twice.** A Σ∆ modulator keeps the impulse it still owes and
  gives it later; the feedback sees the state that impulse has not yet made and asks for it
  again. The controller counts what it asked for against what the modulator sent
  (``sent``, fed by the controller node from ``/cmd/*``) and feeds back the state the owed
  impulse will give, ``v̂ + e_F / m``, ``ω̂ + e_τ / I`` (``owed_impulse``); an owed impulse
  that is never sent fades over ``owed_impulse_time_constant``.

With ``replan_horizon`` H > 0 the tracker re-plans when the platform is more than
``replan_lead`` ahead of the plan along its path (at most once every ``replan_period``;
with ``replan_lead`` 0, at every ``replan_period``): a minimum-energy plan
(:class:`~flatfloor.control.planner.Planner`, ``replan_knots`` knots, warm-started from
the previous re-plan) from the current estimate to the mission plan's state at t + H, and
it tracks that (a TVLQR designed about it) for H. A platform pushed ahead of the plan then
does not go back along its track: it slows down and meets the plan H later. (Re-planning
at every period would forgive the error each time, and the tracking suffers: measured in
benchmarks/RESULTS.md.) The published reference stays the mission plan's (the metrics measure
against it); a re-plan that fails leaves the tracker on the mission plan. Its time per
re-plan is kept in :attr:`Tracker.replan_times` (benchmarks/bench_tracker.py).

A thruster that gives no thrust when commanded is found from the motion capture's
velocities and the wheel encoder (handed over by :meth:`Tracker.measured` and
:meth:`Tracker.measured_wheel`) or, without them, from the same residuals
(:class:`~flatfloor.control.faults.ThrusterMonitor`, ``fault_detection``): it is then
isolated — the tracker moves its gains and its feedforward onto the thrusters left (with
``wheel_first`` by swapping the map from body wrench to thrusters, which leaves every gain as
a re-design would give it; otherwise by a re-design), and
publishes which ones it uses (``usable``, carried by the controller node on
``/controller/thruster_health``, so that the modulator stops opening that valve) — and the
controller node logs an event.

What it gives, against the paper's tracker on the same plants and seeds, is in
benchmarks/RESULTS.md ("Tracker: accuracy against gas"); the default weights come from the
sweeps there.

The controller reads only its estimates, the commands sent and its own ``platform:`` model,
never the plant's truth.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor.config import ControllerBase, PlannerConfig, TrackerConfig, builtin_settings
from flatfloor.control.faults import ThrusterMonitor
from flatfloor.control.planner import Planner, PlanResult
from flatfloor.control.trajectory import Trajectory
from flatfloor.control.tvlqr import TVLQR, LqrWeights, bryson_weights, design
from flatfloor.errors import PlanningError
from flatfloor.model.platform import Platform

Array = NDArray[np.float64]


def wrench_map(platform: Platform, usable: ArrayLike | None = None) -> Array:
    """T = diag(1, W⁺), shape (1 + n, 4): (τ_w, F_x, F_y, τ_T) → [τ_w, f_0 … f_{n-1}], the
    least-norm thruster forces that give a body wrench (W⁺ the pseudo-inverse of the thruster
    columns of the wrench matrix, of the ``usable`` thrusters only: the others get 0).

    Raises
    ------
    ValueError : the thrusters cannot give every body wrench (rank of W below 3).
    """
    w = np.asarray(platform.wrench_matrix[:, 1:], dtype=float)
    if usable is not None:
        w = w * np.asarray(usable, dtype=bool)
    if np.linalg.matrix_rank(w) < 3:
        raise ValueError("wheel_first needs thrusters that can give any body force and torque")
    t = np.zeros((platform.nu, 4))
    t[0, 0] = 1.0
    t[1:, 1:] = np.linalg.pinv(w)
    return t


def tracker_weights(platform: Platform, cfg: TrackerConfig) -> LqrWeights:
    """Q, R and Q_f of the tracker (:func:`~flatfloor.control.tvlqr.bryson_weights`), R over
    (τ_w, F_x, F_y, τ_T) with ``wheel_first``, else over [τ_w, f_0 … f_{n-1}].

    Raises
    ------
    ValueError : a diagonal of the wrong length, or a zero entry of R.
    """
    force = cfg.max_thrust if cfg.max_thrust is not None else float(np.max(platform.forces))
    torque = cfg.max_wheel_torque if cfg.max_wheel_torque is not None else (
        platform.wheel_torque_limit)
    if cfg.wheel_first:
        scales = [torque, force, force, cfg.max_thruster_torque]
    else:
        scales = [torque, *([force] * platform.n_thrusters)]
    return bryson_weights(cfg, scales)


class Tracker:
    """The default tracker (see the module documentation); build it with
    :meth:`from_config`.

    Parameters
    ----------
    lqr : the time-varying LQR about the plan (designed on the wrench with ``wheel_first``)
    cfg : the ``controller:`` settings

    Attributes
    ----------
    disturbance : ndarray, shape (3,) — estimated world-frame force [N, N] and body torque
        [N m] on the platform that the commands do not explain
    owed : ndarray, shape (3,) — impulse asked for and not yet sent: world-frame force
        [N s, N s] and body torque [N m s]
    usable : ndarray, shape (n,), bool — the thrusters the tracker uses (False: found failed
        or stuck open)
    stuck : ndarray, shape (n,), bool — those found stuck open (their push stays in the
        disturbance estimate, fed forward against)
    faults : list of (t [s], what) — thrusters found failed and isolated, for the node to
        log (it empties the list)
    replan_times : list of float — wall time of each re-plan (plan and gains) [s]
    """

    def __init__(self, lqr: TVLQR, cfg: TrackerConfig) -> None:
        self.lqr = lqr
        self._t_map = lqr.input_map
        self.cfg = cfg
        self.platform = lqr.platform
        self.trajectory = lqr.trajectory
        self.period_s = lqr.period_s
        p = self.platform
        self.usable = np.ones(p.n_thrusters, dtype=bool)
        self.stuck = np.zeros(p.n_thrusters, dtype=bool)
        self._ff = wrench_map(p)  # the feedforward of a body wrench, whatever the design
        self._thrust_wrench = np.asarray(p.wrench_matrix[:, 1:] * p.forces, dtype=float)
        self._w = np.asarray(p.wrench_matrix, dtype=float)
        self._inertia = np.array([p.mass, p.mass, p.inertia])
        self.faults: list[tuple[float, str]] = []
        self.replan_times: list[float] = []
        self._planner: Planner | None = None
        self.reset()

    @classmethod
    def from_config(
        cls,
        trajectory: Trajectory,
        platform: Platform,
        cfg: ControllerBase | None = None,
        period_s: float | None = None,
    ) -> Tracker:
        """Design the tracker about a plan.

        Parameters
        ----------
        trajectory : the plan (relaxed model)
        platform : the controller's model of the platform
        cfg : ``controller:`` settings, a :class:`~flatfloor.config.TrackerConfig` (default
            its defaults; a plug-in derived from :class:`Tracker`: its ``params``)
        period_s : controller period h [s]; default 1 / ``cfg.rate``

        Raises
        ------
        ValueError : a weight diagonal of the wrong length, a period that is not positive,
            or a thruster layout that cannot give every wrench (with ``wheel_first``).
        """
        cfg = builtin_settings(TrackerConfig, cfg)
        h = float(period_s) if period_s is not None else 1.0 / cfg.rate
        weights = tracker_weights(platform, cfg)
        t_map = wrench_map(platform) if cfg.wheel_first else None
        return cls(design(trajectory, platform, weights, h, t_map), cfg)

    def isolate(self, index: int, t: float, why: str = "", kind: str = "failed") -> None:
        """Stop using thruster ``index``: move the gains and the feedforward onto the
        thrusters left (``usable``) and record the fault in :attr:`faults`. With
        ``wheel_first`` the gains act on the body wrench and stay as they are (only the map
        from wrench to thrusters changes, a few microseconds); otherwise they are re-designed
        (a Riccati pass over the plan).

        Raises
        ------
        ValueError : the thrusters left cannot give every body wrench.
        """
        usable = self.usable.copy()
        usable[index] = False
        p, lqr = self.platform, self.lqr
        self._ff = wrench_map(p, usable)
        if self.cfg.wheel_first:
            # the gains act on the body wrench, which the thrusters left give exactly as the
            # full set did (W T = I for both maps): B T, and so every gain, is unchanged, and
            # only the map from wrench to thrusters is swapped (no Riccati pass in the step)
            t_map = self._ff
            self.lqr = lqr.with_input_map(t_map)
        else:
            t_map = np.diag(np.concatenate(([1.0], usable.astype(float))))
            self.lqr = design(self.trajectory, p, lqr.weights, self.period_s, t_map)
        self._t_map = t_map
        self.usable = usable
        if kind == "stuck open":  # its push stays: the disturbance observer holds against it
            self.stuck = self.stuck.copy()
            self.stuck[index] = True
        self._segment = None  # the next re-plan uses the new design
        if self.monitor is not None:
            self.monitor.forget(index)
        self.faults.append((t, f"thruster {index} found {kind}{why}: isolated, the "
                               f"gains moved onto the {int(usable.sum())} left"))

    # ------------------------------------------------------------------ the role's methods

    def reset(self) -> None:
        """Forget the disturbance, the owed impulse and what the fault monitor has seen
        (thrusters isolated stay isolated)."""
        self.disturbance = np.zeros(3)
        self.owed = np.zeros(3)
        self._last: tuple[float, Array, Array] | None = None  # (t, x̂, wrench asked, world)
        self._sent: Array | None = None  # wrench sent over the last period, world frame
        self._sent_on = np.zeros(self.platform.n_thrusters, dtype=bool)
        self.monitor = (ThrusterMonitor(self.platform, self.period_s)
                        if self.cfg.fault_detection else None)
        self._segment: TVLQR | None = None  # the LQR about the current re-plan
        self._replanned: PlanResult | None = None
        self._next_replan = -math.inf

    def handover(self, previous: object) -> None:
        """Carry over what the tracker this one replaces (a new trajectory) has learnt: the
        disturbance, the owed impulse, the fault monitor and the thrusters isolated."""
        if isinstance(previous, Tracker):
            self.disturbance = previous.disturbance.copy()
            self.owed = previous.owed.copy()
            self._last, self._sent = previous._last, previous._sent
            self._sent_on = previous._sent_on
            self.monitor = previous.monitor
            self._planner = previous._planner
            for i in np.flatnonzero(~previous.usable):
                kind = "stuck open" if previous.stuck[i] else "failed"
                self.isolate(int(i), previous._last[0] if previous._last else 0.0, "", kind)
            self.faults.clear()  # the previous tracker reported them

    def warm_up(self) -> None:
        """Build the re-planner (its NLP, once per process) now rather than at the first
        re-plan, and load the fault monitor's compiled kernels: the controller node calls
        it before a real-time run's clock starts."""
        if self.monitor is not None:
            self.monitor.warm_up()
        self._build_planner()

    def _build_planner(self) -> None:
        """The re-planner, built once (and its NLP once per process)."""
        if self.cfg.replan_horizon > 0 and self._planner is None:
            # the re-plan runs between the estimate and the mission plan, which kept to the
            # floor: no floor bounds of its own (the controller does not know the floor)
            # a bounded solve: a re-plan that needs more iterations is dropped (the mission
            # plan is tracked until the next)
            settings = PlannerConfig(knots=self.cfg.replan_knots, max_iterations=15)
            self._planner = Planner(self.platform, settings, floor_area=(1e3, 1e3))
            self._planner.prepare()

    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """(x_ref, u_ref, K) at time t (see :meth:`TVLQR.reference`)."""
        return self.lqr.reference(t)

    def sent(self, t: float, on: ArrayLike, tau: float) -> None:
        """The command the modulator sent at ``t`` [s]: valves ``on`` (bool, shape (n,)) and
        wheel torque ``tau`` [N m]. It is what the tracker's last request became."""
        if self._last is None:
            return
        lim = self.platform.wheel_torque_limit
        self._sent_on = np.asarray(on, dtype=bool) & self.usable
        tau = min(max(float(tau), -lim), lim)  # what the wheel takes
        body = self._thrust_wrench @ self._sent_on.astype(float)
        body[2] += self._w[2, 0] * tau
        theta = float(self._last[1][2])
        self._sent = _to_world(theta, body)
        if self.monitor is not None:
            self.monitor.command(t, self._sent_on, tau, theta, float(self._last[1][6]))
        if self.cfg.owed_impulse:
            self.owed += (self._last[2] - self._sent) * self.period_s
            self.owed *= math.exp(-self.period_s / self.cfg.owed_impulse_time_constant)

    def measured(self, stamp: float, velocity: ArrayLike) -> None:
        """A measured velocity (ẋ, ẏ, θ̇), shape (3,) [m/s, m/s, rad/s], world frame, taken
        at ``stamp`` [s] (the motion capture's, fed by the controller node): the fault
        monitor tests the thrusters' pulses on it. Non-finite components (a capture that
        gives only the pose) are left out."""
        if self.monitor is not None:
            self.monitor.measure(stamp, velocity)

    def measured_wheel(self, stamp: float, speed: float) -> None:
        """A measured wheel speed [rad/s] taken at ``stamp`` [s] (the encoder's, fed by the
        controller node), for the fault monitor."""
        if self.monitor is not None:
            self.monitor.wheel(stamp, speed)

    def step(self, t: float, x_hat: ArrayLike) -> Array:
        """The relaxed-model control to hold over [t, t + h).

        Parameters
        ----------
        t : time [s]
        x_hat : shape (7,) — state estimate [m, m, rad, m/s, m/s, rad/s, rad/s]

        Returns
        -------
        ndarray, shape (1 + n,) — [τ, f_0 … f_{n-1}] in N m and N, signed: the modulator
        turns it into valves.
        """
        x = np.array(x_hat, dtype=float)
        self._observe(t, x)
        x_fb = x.copy()
        if self.cfg.owed_impulse:
            x_fb[3:6] += self.owed / self._inertia
        if self.cfg.replan_horizon > 0 and t >= self._next_replan - 1e-9 and (
                self.cfg.replan_lead <= 0 or self._lead(t, x) > self.cfg.replan_lead):
            self._replan(t, x_fb)
        law = self.lqr
        if self._segment is not None and t < self._segment.trajectory.tf - 1e-9:
            law = self._segment
        u = law.step(t, x_fb)
        if not self.usable.all():  # the plan's own thrust too, moved off isolated thrusters
            u[1:] = self._ff[1:, 1:] @ (self._w[:, 1:] @ u[1:])
        d = self.disturbance
        body = _to_body(float(x[2]), d)
        # the wheel takes the disturbance's torque up to half its torque limit, the thrusters
        # the rest (a torque the wheel cannot hold, e.g. a thruster stuck open)
        share = 0.5 * self.platform.wheel_torque_limit
        wheel = min(max(d[2], -share), share)
        u = u - self._ff @ np.array([-wheel, body[0], body[1], d[2] - wheel])
        lim = self.platform.wheel_torque_limit
        asked = self._w @ u
        asked[2] = asked[2] + self._w[2, 0] * (min(max(u[0], -lim), lim) - u[0])
        self._last = (t, x, _to_world(float(x[2]), asked))
        return u

    # ------------------------------------------------------------------ internals

    def _lead(self, t: float, x: Array) -> float:
        """How far the estimate is ahead of the mission plan along its path [m] (0 where the
        plan stands still)."""
        ref = self.lqr.reference(t)[0]  # the plan's state at t (cached at the ticks)
        speed = math.hypot(ref[3], ref[4])
        if speed < 1e-6:
            return 0.0
        return float((x[0] - ref[0]) * ref[3] + (x[1] - ref[1]) * ref[4]) / speed

    def _replan(self, t: float, x: Array) -> None:
        """Plan from ``x`` to the mission plan's state ``replan_horizon`` ahead and design
        the LQR about it (nothing within two periods of the mission plan's end)."""
        self._build_planner()
        assert self._planner is not None
        cfg, h = self.cfg, self.period_s
        self._next_replan = t + cfg.replan_period
        end = min(t + cfg.replan_horizon, self.trajectory.tf)
        if end - t < 2 * h:
            self._segment = None
            return
        start = time.perf_counter()
        target = self.trajectory.state(end)
        try:
            result = self._planner.plan(x, target, end - t, warm_start=self._replanned, t0=t)
        except PlanningError:
            self._segment = None  # the mission plan, until the next re-plan
            return
        self._replanned = result
        # handed back to the mission plan's LQR at its end: its hold cost as the terminal
        # weight (no Riccati equation of its own to solve)
        self._segment = design(result.trajectory, self.platform, self.lqr.weights, h,
                               self._t_map, terminal_cost=self.lqr.hold_cost)
        self.replan_times.append(time.perf_counter() - start)

    def _observe(self, t: float, x: Array) -> None:
        """Update the disturbance estimate from the estimate's change over the last period
        and the wrench sent over it."""
        if self._last is None or self._sent is None:
            return
        t0, x0, _ = self._last
        dt = t - t0
        if not dt > 0:
            return
        unexplained = self._inertia * (x[3:6] - x0[3:6]) / dt - self._sent
        if self.monitor is not None:
            found = self.monitor.update(_to_body(float(x0[2]), unexplained), self._sent_on,
                                        self.usable)
            if found is not None and self.usable.sum() > 1:
                index, kind = found
                why = (f" (it gave {100.0 * max(0.0, 1.0 - float(self.monitor.deficit[index])):.0f}"
                       " % of its thrust)" if kind == "failed" else
                       " (its push is there while it is closed)")
                try:
                    self.isolate(index, t, why, kind)
                except ValueError:  # the others cannot replace it: keep it, say so
                    self.monitor.forget(index)
                    self.faults.append((t, f"thruster {index} found {kind}, but the others "
                                           "cannot give every wrench: it is kept"))
                self.monitor.restart()
        for axes, tc in ((slice(0, 2), self.cfg.disturbance_time_constant),
                         (slice(2, 3), self.cfg.disturbance_torque_time_constant)):
            if tc > 0:
                gain = min(1.0, dt / tc)
                self.disturbance[axes] += gain * (unexplained[axes] - self.disturbance[axes])


def _to_world(theta: float, body: Array) -> Array:
    """A body wrench (F_x, F_y, τ) with the force turned into the world frame."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c * body[0] - s * body[1], s * body[0] + c * body[1], body[2]])


def _to_body(theta: float, world: Array) -> Array:
    """A wrench (F_x, F_y, τ) with the force turned from the world into the body frame."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c * world[0] + s * world[1], -s * world[0] + c * world[1], world[2]])
