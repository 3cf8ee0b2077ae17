"""The paper's trajectory planner (eq. 2, DESIGN §4): Hermite–Simpson direct collocation.

Problem, over N knots ``t_k = k Δt`` with ``Δt = duration / (N − 1)``::

    minimise    Σ_{k=0}^{N−1} u_kᵀ R u_k                  (plain sum over the knots, as eq. 2)
    subject to  x_0 = x_init,   x_{N−1} = x_final
                x_{k+1} − x_k − Δt/6 (f_k + 4 f_{k+½} + f_{k+1}) = 0        k = 0 … N−2
                x_{k+½} = (x_k + x_{k+1})/2 + Δt/8 (f_k − f_{k+1}),  u_{k+½} = (u_k + u_{k+1})/2
                0 ≤ f_i ≤ f̄_i,  |τ| ≤ wheel_torque_limit                 (every knot)
                |ẋ|, |ẏ| ≤ max_speed,  |θ̇| ≤ max_angular_rate,  |ω_w| ≤ wheel_speed_limit
                |x| ≤ X/2 − radius,  |y| ≤ Y/2 − radius                    (every knot)

with ``f = ẋ(x, u)`` the one definition of the dynamics
(:func:`flatfloor.model.dynamics.casadi_xdot`). The speed bound is a box on each world axis
(the paper's "box bounds on states"), not a bound on the norm. Bounds hold at the knots; the
inputs between knots are first-order holds of knot inputs and so stay within their bounds, the
states between knots (cubic Hermite) can exceed a state bound by O(Δt²) where it is active.

Solved with IPOPT through CasADi, exact Hessian, SX graph expanded. The NLP of a given knot
count is built once per (platform, R, solver settings) and kept in a module cache; x_init,
x_final and all bounds are solver inputs and Δt is a parameter, so a re-plan never rebuilds.
The initial and final states are fixed variables (IPOPT removes them). IPOPT's bound
relaxation is off: a returned plan never uses a negative thrust, not even −1e-8 N.

Solver strategy (each a separate IPOPT instance on the same NLP):

1. a primal–dual warm start (Mehrotra, warm-start initial point) when the request comes with
   the :class:`PlanResult` of the same NLP — one iteration for consecutive circle segments,
   a few for a nudged target;
2. otherwise, or if that fails within a few iterations, Mehrotra's predictor–corrector from
   the guess (the problem is a QP but for the heading's rotation of the body-fixed thrust, and
   Mehrotra needs ~14 iterations where IPOPT's default needs ~18);
3. if that fails, IPOPT's default globalised algorithm, whose status is then reported.

The heading is planned the shortest way: ``x_final[2]`` is replaced by the angle equal to it
modulo 2π that lies within π of ``x_init[2]``.
"""

from __future__ import annotations

import math
import os
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor.control.trajectory import Trajectory, write_json_atomic
from flatfloor.errors import PlanningError
from flatfloor.io.config import FloorConfig, PlannerConfig
from flatfloor.model.platform import NX, Platform
from flatfloor.model.se2 import wrap

Array = NDArray[np.float64]

MIN_KNOT_SPACING_S = 1e-4
"""Finest knot spacing Δt [s] accepted. Finer knots bring the Δt-scaled terms of the defects
(Δt·F/m ≲ 1e-7 m/s per knot at full thrust) down to the rounding level of the states, where
IPOPT's tolerances can no longer be met reliably (and no controller runs that fast)."""

MAX_KNOTS = 10001
"""Largest knot count accepted (the NLP grows linearly; 10⁴ knots is already ~160 k variables)."""

DEFECT_TOLERANCE = 1e-8
"""Largest collocation defect (max norm, state units) a returned plan may have."""

_FAST_MAX_ITERATIONS = 100
"""Iterations the fast (Mehrotra) solver gets before the robust one takes over."""

_WARM_MAX_ITERATIONS = 30
"""Iterations a primal–dual warm start gets before a cold start from its states takes over."""

# IPOPT return statuses that give a usable plan (checked against DEFECT_TOLERANCE too)
_OK_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

_LIKELY_CAUSE = {
    "Infeasible_Problem_Detected": "the request is infeasible: the target cannot be reached "
    "within the thrust, wheel, speed and floor bounds in the given time (try a longer "
    "duration or a nearer target)",
    "Maximum_Iterations_Exceeded": "no convergence within planner.max_iterations; the "
    "request is probably at the edge of what the platform can do (try a longer duration)",
    "Restoration_Failed": "IPOPT could not find a feasible point; the request is probably "
    "infeasible or nearly so (try a longer duration or a nearer target)",
    "Error_In_Step_Computation": "numerical trouble in the step computation; the request is "
    "probably nearly infeasible or badly scaled (check the units of the states)",
    "Search_Direction_Becomes_Too_Small": "IPOPT stalled; the request is probably nearly "
    "infeasible (try a longer duration)",
    "Maximum_CpuTime_Exceeded": "the solver ran out of time",
    "Diverging_Iterates": "the iterates diverged; check the states' units",
    "Invalid_Number_Detected": "the dynamics produced NaN/inf; check the platform parameters",
}


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class PlanResult:
    """A solved planning request.

    Attributes
    ----------
    trajectory : the plan (knots t (N,), x (N, 7), u (N, nu), dx (N, 7))
    cost : Σ_k u_kᵀ R u_k at the optimum (for waypoints: the sum over segments)
    solve_time_s : wall time of the request [s] (checks, guess and IPOPT; not the one-time
        build of the NLP, see ``build_time_s``)
    iterations : IPOPT iterations (summed over segments)
    status : IPOPT's return status (for waypoints: the worst segment's)
    build_time_s : wall time spent building NLPs for this request [s] (0 when cached)
    segments : per-segment results of :meth:`Planner.plan_waypoints`, else empty
    """

    trajectory: Trajectory
    cost: float
    solve_time_s: float
    iterations: int
    status: str
    build_time_s: float = 0.0
    segments: tuple[PlanResult, ...] = ()
    _duals: tuple[Array, Array] | None = field(default=None, repr=False, compare=False)

    def meta(self) -> dict[str, Any]:
        """The scalar results, as written next to the knots in the JSON file."""
        return {
            "cost": self.cost,
            "solve_time_s": self.solve_time_s,
            "iterations": self.iterations,
            "status": self.status,
        }

    def to_json(self) -> dict[str, Any]:
        """JSON data of DESIGN §7: t, x, u (and dx), cost, solve_time_s, iterations, status."""
        return self.trajectory.to_json(self.meta())

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`to_json` atomically to ``path``."""
        write_json_atomic(path, self.to_json())


# ----------------------------------------------------------------------------- the NLP


@dataclass
class _Nlp:
    """One built NLP and its solvers, sharing one SX graph:

    - ``fast``: Mehrotra predictor–corrector (the problem is a QP but for the heading's
      rotation of the body thrust; about 25 % fewer iterations than the default on it),
    - ``robust``: IPOPT's default globalised (line-search) algorithm, the fall-back when the
      fast one does not converge,
    - ``warm``: Mehrotra from a previous optimum, primal and dual (IPOPT's warm start).
    """

    n: int
    nu: int
    prob: dict[str, Any]
    cfg: PlannerConfig
    build_time_s: float
    last_build_s: float = 0.0
    _solvers: dict[str, Any] = field(default_factory=dict)

    def solver(self, kind: str) -> Any:
        """The solver of this kind, created on first use (creation time is added to
        ``build_time_s``)."""
        s = self._solvers.get(kind)
        if s is None:
            import casadi as ca

            t0 = time.perf_counter()
            opts = {"expand": True, "print_time": False, "ipopt": _ipopt_options(self.cfg, kind)}
            s = ca.nlpsol(f"hermite_simpson_{self.n}_{kind}", "ipopt", self.prob, opts)
            self._solvers[kind] = s
            self.last_build_s = time.perf_counter() - t0
            self.build_time_s += self.last_build_s
        else:
            self.last_build_s = 0.0
        return s

    def pack(self, x: Array, u: Array) -> Array:
        """Decision vector from x (N, 7) and u (N, nu): all states, then all inputs."""
        return np.concatenate((x.reshape(-1), u.reshape(-1)))

    def unpack(self, w: Array) -> tuple[Array, Array]:
        nx = NX * self.n
        return w[:nx].reshape(self.n, NX), w[nx:].reshape(self.n, self.nu)


_CACHE: OrderedDict[tuple[Any, ...], _Nlp] = OrderedDict()
_CACHE_SIZE = 24


def _platform_key(p: Platform) -> tuple[Any, ...]:
    return (p.mass, p.inertia, p.wheel_inertia, p.wrench_matrix.tobytes())


def _ipopt_options(cfg: PlannerConfig, kind: str) -> dict[str, Any]:
    opts: dict[str, Any] = {
        "print_level": 0,
        "sb": "yes",
        "tol": cfg.tolerance,
        "constr_viol_tol": min(cfg.tolerance, 0.1 * DEFECT_TOLERANCE),
        "max_iter": cfg.max_iterations,
        "hessian_approximation": "exact",
        # the thrust bounds are exact: no thruster pulls (IPOPT relaxes bounds by 1e-8 by
        # default, which lets a plan use −1e-8 N and lowers the optimum by ~1e-7 relative)
        "bound_relax_factor": 0.0,
        "honor_original_bounds": "yes",
    }
    if kind in ("fast", "warm"):
        opts["mehrotra_algorithm"] = "yes"
        # Mehrotra's steps are not globalised: give up early and let the robust solver
        # finish; its restoration phase must not inherit Mehrotra's settings (IPOPT 3.14
        # crashes in the restoration phase's search direction when it does)
        opts["resto.mehrotra_algorithm"] = "no"
        opts["max_iter"] = min(cfg.max_iterations, _FAST_MAX_ITERATIONS)
    if kind == "warm":
        opts.update(
            warm_start_init_point="yes",
            warm_start_bound_push=1e-9,
            warm_start_bound_frac=1e-9,
            warm_start_slack_bound_push=1e-9,
            warm_start_slack_bound_frac=1e-9,
            warm_start_mult_bound_push=1e-9,
        )
        opts["max_iter"] = min(cfg.max_iterations, _WARM_MAX_ITERATIONS)
    return opts


def _build(n: int, platform: Platform, r_diag: Array, cfg: PlannerConfig) -> _Nlp:
    import casadi as ca

    from flatfloor.model.dynamics import casadi_xdot

    t0 = time.perf_counter()
    nu = platform.nu
    xs = ca.SX.sym("x", NX)
    us = ca.SX.sym("u", nu)
    f = ca.Function("f", [xs, us], [casadi_xdot(xs, us, platform)])
    x = ca.SX.sym("X", NX, n)
    u = ca.SX.sym("U", nu, n)
    dt = ca.SX.sym("dt")
    fk = f.map(n)(x, u)
    xm = 0.5 * (x[:, :-1] + x[:, 1:]) + dt / 8.0 * (fk[:, :-1] - fk[:, 1:])
    um = 0.5 * (u[:, :-1] + u[:, 1:])
    fm = f.map(n - 1)(xm, um)
    defect = x[:, 1:] - x[:, :-1] - dt / 6.0 * (fk[:, :-1] + 4.0 * fm + fk[:, 1:])
    cost = ca.sum2(ca.sum1(ca.DM(r_diag) * u**2))
    w = ca.vertcat(ca.vec(x), ca.vec(u))  # column-major: knot k's state is contiguous
    prob = {"x": w, "p": dt, "f": cost, "g": ca.vec(defect)}
    nlp = _Nlp(n, nu, prob, cfg, time.perf_counter() - t0)
    nlp.solver("fast")
    return nlp


def _get_nlp(
    n: int, platform: Platform, r_diag: Array, cfg: PlannerConfig
) -> tuple[_Nlp, float]:
    """The cached NLP for n knots (built on first use), and the build time spent now [s]."""
    key = (
        n, _platform_key(platform), r_diag.tobytes(), cfg.tolerance, cfg.max_iterations,
    )
    nlp = _CACHE.get(key)
    if nlp is not None:
        _CACHE.move_to_end(key)
        return nlp, 0.0
    nlp = _build(n, platform, r_diag, cfg)
    _CACHE[key] = nlp
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return nlp, nlp.build_time_s


# ----------------------------------------------------------------------------- helpers


def _max_travel(v0: float, v1: float, accel: float, vmax: float, duration: float) -> float:
    """Upper bound on ∫₀ᵀ v dt for a 1-D motion with v(0) = v0, v(T) = v1, |v̇| ≤ accel and
    v ≤ vmax: the integral of min(vmax, v0 + a t, v1 + a (T − t)), exactly (piecewise linear)."""
    pts = [0.0, duration]
    if accel > 0:
        for tb in ((vmax - v0) / accel, duration - (vmax - v1) / accel,
                   0.5 * (duration + (v1 - v0) / accel)):
            if 0.0 < tb < duration:
                pts.append(tb)
    pts.sort()

    def g(t: float) -> float:
        return min(vmax, v0 + accel * t, v1 + accel * (duration - t))

    return sum(0.5 * (g(a) + g(b)) * (b - a) for a, b in zip(pts[:-1], pts[1:], strict=True))


def _authority(platform: Platform) -> tuple[float, float, float]:
    """Upper bounds on what the actuators can do, whatever the thrust pattern:

    (largest linear acceleration along the best direction [m/s²], largest angular
    acceleration of the body with thrusters plus the wheel's reaction [rad/s²], same in the
    negative sense [rad/s²]).
    """
    w = platform.wrench_matrix[:, 1:] * platform.forces
    best = max(
        float(np.clip(np.array([math.cos(a), math.sin(a)]) @ w[:2], 0.0, None).sum())
        for a in np.linspace(0.0, 2.0 * math.pi, 360, endpoint=False)
    )
    # the sampled maximum is within cos(0.5°) of the true one: widen to stay an upper bound
    best /= math.cos(math.radians(0.5))
    tw = platform.wheel_torque_limit
    pos = (float(np.clip(w[2], 0.0, None).sum()) + tw) / platform.inertia
    neg = (float(np.clip(-w[2], 0.0, None).sum()) + tw) / platform.inertia
    return best / platform.mass, pos, neg


def _as_state(value: ArrayLike, name: str) -> Array:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise PlanningError(f"{name}: expected 7 numbers") from None
    if a.shape != (NX,):
        raise PlanningError(f"{name}: expected 7 numbers [x, y, θ, ẋ, ẏ, θ̇, ω_w], got shape "
                            f"{a.shape}")
    if not np.all(np.isfinite(a)):
        bad = ", ".join(_STATE_NAMES[i] for i in np.flatnonzero(~np.isfinite(a)))
        raise PlanningError(f"{name}: {bad} is not a finite number (NaN or inf)")
    return a


_STATE_NAMES = ("x", "y", "θ", "ẋ", "ẏ", "θ̇", "ω_w")


def _guess(x_init: Array, x_final: Array, n: int, duration: float) -> Array:
    """Interpolation guess: the cubic Hermite from (x_init, ẋ_init) to (x_final, ẋ_final) for
    the pose (so the guess moves with the requested end velocities), its derivative for the
    velocities, a straight line for the wheel speed."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    s2, s3 = s * s, s * s * s
    p0, p1 = x_init[:3], x_final[:3]
    v0, v1 = x_init[3:6] * duration, x_final[3:6] * duration
    pose = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * v0 + (-2 * s3 + 3 * s2) * p1 + (
        s3 - s2
    ) * v1
    vel = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * v0 + (-6 * s2 + 6 * s) * p1 + (
        3 * s2 - 2 * s
    ) * v1) / duration
    wheel = (1 - s) * x_init[6] + s * x_final[6]
    return np.hstack((pose, vel, wheel))


def _se2_align(traj_x: Array, x_init: Array) -> Array:
    """Move a state trajectory rigidly in the plane so that its first pose is x_init's pose.

    The dynamics, the cost and the thrust bounds are invariant under planar rigid motions
    (thrust is body-fixed), so a previous plan moved this way is a near-solution of a request
    that differs from it by such a motion (consecutive segments of a circle, of a line)."""
    x = np.array(traj_x)
    dth = x_init[2] - x[0, 2]
    c, s = math.cos(dth), math.sin(dth)
    rot = np.array([[c, -s], [s, c]])
    x[:, 0:2] = (x[:, 0:2] - x[0, 0:2]) @ rot.T + x_init[0:2]
    x[:, 3:5] = x[:, 3:5] @ rot.T
    x[:, 2] += dth
    return x


# ----------------------------------------------------------------------------- planner


class Planner:
    """Minimum-energy trajectories of one platform by Hermite–Simpson collocation (eq. 2).

    Parameters
    ----------
    platform : the model to plan for (dynamics, thrust and wheel limits, radius)
    cfg : ``planner:`` settings (knots, R diagonal, speed bounds, IPOPT tolerance and
        iteration limit); default :class:`PlannerConfig()`
    floor_area : usable floor (X, Y) [m], centred on the origin; the platform's centre stays
        within |x| ≤ X/2 − radius, |y| ≤ Y/2 − radius. Default ``FloorConfig().area``.

    Raises
    ------
    PlanningError : R has the wrong length, or the floor is smaller than the platform.
    """

    def __init__(
        self,
        platform: Platform,
        cfg: PlannerConfig | None = None,
        floor_area: tuple[float, float] | None = None,
    ) -> None:
        self.platform = platform
        self.cfg = cfg if cfg is not None else PlannerConfig()
        area = floor_area if floor_area is not None else FloorConfig().area
        self.floor_area = (float(area[0]), float(area[1]))
        nu = platform.nu
        if self.cfg.r is None:
            self.r_diag = np.ones(nu)
        else:
            if len(self.cfg.r) != nu:
                raise PlanningError(
                    f"planner.r: expected {nu} values (τ and one per thruster), "
                    f"got {len(self.cfg.r)}"
                )
            self.r_diag = np.array(self.cfg.r, dtype=float)
        self.position_limit = (
            0.5 * self.floor_area[0] - platform.radius,
            0.5 * self.floor_area[1] - platform.radius,
        )
        if min(self.position_limit) <= 0:
            raise PlanningError(
                f"floor area {self.floor_area[0]:g} m × {self.floor_area[1]:g} m leaves no room "
                f"for a platform of radius {platform.radius:g} m"
            )
        self.max_speed = float(self.cfg.max_speed)
        self.max_angular_rate = math.radians(self.cfg.max_angular_rate_deg)
        self._authority = _authority(platform)
        # state and input bounds at one knot
        lim = self.position_limit
        self.x_upper = np.array([
            lim[0], lim[1], np.inf, self.max_speed, self.max_speed, self.max_angular_rate,
            platform.wheel_speed_limit,
        ])
        self.x_lower = -self.x_upper
        self.u_upper = np.concatenate(([platform.wheel_torque_limit], platform.forces))
        self.u_lower = np.concatenate(([-platform.wheel_torque_limit], np.zeros(nu - 1)))

    # ------------------------------------------------------------------ checks

    def check_request(
        self, x_init: ArrayLike, x_final: ArrayLike, duration: float, knots: int | None = None
    ) -> tuple[Array, Array, float, int]:
        """Validate a request before any solver runs.

        Returns (x_init, x_final with its heading unwrapped to within π of x_init's, duration,
        knots).

        Raises
        ------
        PlanningError : one line naming what is wrong — NaN/inf, duration ≤ 0, fewer than 3
            knots, a knot spacing below :data:`MIN_KNOT_SPACING_S`, a start or target outside
            the floor area, a velocity beyond its bound, a Δv or Δθ̇ the actuators cannot
            deliver in the time, or a distance or turn that cannot be covered in the time.
        """
        xi = _as_state(x_init, "start state")
        xf = _as_state(x_final, "target state")
        try:
            t = float(duration)
        except (TypeError, ValueError):
            raise PlanningError(f"duration: expected a number of seconds, got {duration!r}") \
                from None
        if not math.isfinite(t) or t <= 0:
            raise PlanningError(f"duration must be a positive number of seconds, got {t!r}")
        n = self.cfg.knots if knots is None else knots
        if isinstance(n, bool) or not isinstance(n, int | np.integer):
            raise PlanningError(f"knots must be an integer, got {n!r}")
        n = int(n)
        if n < 3:
            raise PlanningError(f"knots must be at least 3, got {n}")
        if n > MAX_KNOTS:
            raise PlanningError(f"knots must be at most {MAX_KNOTS}, got {n}")
        dt = t / (n - 1)
        if dt < MIN_KNOT_SPACING_S:
            raise PlanningError(
                f"knot spacing {dt:.3g} s (duration {t:g} s over {n} knots) is finer than the "
                f"solver can resolve (at least {MIN_KNOT_SPACING_S:g} s): use fewer knots"
            )
        xf = xf.copy()
        xf[2] = xi[2] + float(wrap(xf[2] - xi[2]))

        lim = self.position_limit
        for name, s in (("start", xi), ("target", xf)):
            if abs(s[0]) > lim[0] or abs(s[1]) > lim[1]:
                raise PlanningError(
                    f"{name} position ({s[0]:g}, {s[1]:g}) m is outside the floor area: "
                    f"a platform of radius {self.platform.radius:g} m on the "
                    f"{self.floor_area[0]:g} m × {self.floor_area[1]:g} m floor must keep "
                    f"|x| ≤ {lim[0]:g} m and |y| ≤ {lim[1]:g} m"
                )
            for i, bound, key, unit in (
                (3, self.max_speed, "planner.max_speed", "m/s"),
                (4, self.max_speed, "planner.max_speed", "m/s"),
                (5, self.max_angular_rate, "planner.max_angular_rate_deg", "rad/s"),
                (6, self.platform.wheel_speed_limit, "platform.wheel_speed_limit", "rad/s"),
            ):
                if abs(s[i]) > bound:
                    raise PlanningError(
                        f"{name} velocity {_STATE_NAMES[i]} = {s[i]:g} {unit} exceeds its bound "
                        f"{bound:g} {unit} ({key})"
                    )

        a_lin, a_pos, a_neg = self._authority
        dv = float(np.hypot(xf[3] - xi[3], xf[4] - xi[4]))
        if dv > a_lin * t * (1 + 1e-9):
            raise PlanningError(
                f"the velocity change {dv:.4g} m/s needs at least {dv / a_lin:.4g} s with the "
                f"thrusters' {a_lin:.4g} m/s² at most, but the duration is {t:g} s"
            )
        dw = float(xf[5] - xi[5])
        a_rot = a_pos if dw > 0 else a_neg
        if abs(dw) > a_rot * t * (1 + 1e-9):
            raise PlanningError(
                f"the turn-rate change {dw:.4g} rad/s needs at least {abs(dw) / a_rot:.4g} s "
                f"with {a_rot:.4g} rad/s² at most (thrusters and wheel), but the duration is "
                f"{t:g} s"
            )
        a_wheel = self.platform.wheel_torque_limit / self.platform.wheel_inertia
        dww = abs(float(xf[6] - xi[6]))
        if dww > a_wheel * t * (1 + 1e-9):
            raise PlanningError(
                f"the wheel-speed change {dww:.4g} rad/s needs at least {dww / a_wheel:.4g} s "
                f"at the wheel torque limit, but the duration is {t:g} s"
            )
        # distance and turn within the time, with the speed bounds and the accelerations
        margin = 1.02  # the bound is for the continuous problem; leave room for the discrete one
        for i, bound, acc, what, unit in (
            (0, self.max_speed, a_lin, "x", "m"),
            (1, self.max_speed, a_lin, "y", "m"),
            (2, self.max_angular_rate, max(a_pos, a_neg), "heading", "rad"),
        ):
            d = float(xf[i] - xi[i])
            v0, v1 = float(xi[i + 3]), float(xf[i + 3])
            reach = _max_travel(v0, v1, acc, bound, t) if d >= 0 else _max_travel(
                -v0, -v1, acc, bound, t
            )
            if abs(d) > margin * reach + 1e-9:
                raise PlanningError(
                    f"the {what} change {d:.4g} {unit} cannot be covered in {t:g} s: at most "
                    f"{max(reach, 0.0):.4g} {unit} with the speed bound and the actuators' "
                    f"acceleration (try a longer duration)"
                )
        return xi, xf, t, n

    # ------------------------------------------------------------------ planning

    def plan(
        self,
        x_init: ArrayLike,
        x_final: ArrayLike,
        duration: float,
        knots: int | None = None,
        warm_start: Trajectory | PlanResult | None = None,
        t0: float = 0.0,
    ) -> PlanResult:
        """Plan a minimum-energy trajectory from ``x_init`` to ``x_final`` in ``duration``.

        Parameters
        ----------
        x_init, x_final : shape (7,) — start and target states
        duration : [s], > 0
        knots : N, default ``planner.knots``
        warm_start : a previous plan to start from. Its states, resampled on the new knots,
            moved rigidly so that they start at x_init and corrected linearly to end at
            x_final, and its inputs are the primal guess; a :class:`PlanResult` with the same
            N and duration also gives its multipliers (primal–dual warm start). Default: an
            interpolation between the end states (:func:`_guess`).
        t0 : time of the first knot in the returned trajectory [s]

        Returns
        -------
        PlanResult — the trajectory has N knots from t0 to t0 + duration.

        Raises
        ------
        PlanningError : a bad request (see :meth:`check_request`) or a solver failure, with
            IPOPT's status and the likely cause.
        """
        start = time.perf_counter()
        xi, xf, t, n = self.check_request(x_init, x_final, duration, knots)
        nlp, build_time = _get_nlp(n, self.platform, self.r_diag, self.cfg)
        dt = t / (n - 1)

        lbx_x = np.tile(self.x_lower, (n, 1))
        ubx_x = np.tile(self.x_upper, (n, 1))
        lbx_x[0] = ubx_x[0] = xi
        lbx_x[-1] = ubx_x[-1] = xf
        lbx = nlp.pack(lbx_x, np.tile(self.u_lower, (n, 1)))
        ubx = nlp.pack(ubx_x, np.tile(self.u_upper, (n, 1)))
        args: dict[str, Any] = {"p": dt, "lbx": lbx, "ubx": ubx, "lbg": 0.0, "ubg": 0.0}

        kinds = ["fast", "robust"]
        prev = warm_start.trajectory if isinstance(warm_start, PlanResult) else warm_start
        if prev is None:
            x0 = _guess(xi, xf, n, t)
            u0 = np.tile(0.005 * (self.u_lower + self.u_upper), (n, 1))
        else:
            if prev.nu != self.platform.nu:
                raise PlanningError(
                    f"warm start has {prev.nu} inputs, the platform has {self.platform.nu}"
                )
            tp = prev.t0 + prev.duration * np.linspace(0.0, 1.0, n)
            x0 = _se2_align(prev.state(tp), xi)
            u0 = prev.input(tp)
            # spread what is left of the end mismatch linearly over the knots
            s = np.linspace(0.0, 1.0, n)[:, None]
            x0 = x0 + (1.0 - s) * (xi - x0[0]) + s * (xf - x0[-1])
            if (
                isinstance(warm_start, PlanResult)
                and warm_start._duals is not None
                and warm_start.trajectory.n_knots == n
                and abs(prev.duration - t) <= 1e-9 * t
            ):
                # same NLP: start from the previous optimum, multipliers included (the
                # defect multipliers rotated with the states). One iteration when the request
                # is the previous one moved rigidly (consecutive circle segments), a few for
                # a small change of the target; if it struggles, a cold start from the same
                # states takes over.
                lam_x, lam_g = warm_start._duals
                args["lam_x0"] = lam_x
                args["lam_g0"] = _rotate_lam_g(lam_g, n, xi[2] - prev.x[0, 2])
                kinds.insert(0, "warm")
        x0 = np.clip(x0, lbx_x, ubx_x)
        u0 = np.clip(u0, self.u_lower, self.u_upper)
        args["x0"] = nlp.pack(x0, u0)

        iterations = 0
        for kind in kinds:
            solver = nlp.solver(kind)
            build_time += nlp.last_build_s
            sol = solver(**args)
            stats = solver.stats()
            status = str(stats.get("return_status", "unknown"))
            iterations += int(stats.get("iter_count", 0))
            w = np.asarray(sol["x"]).reshape(-1)
            g = np.asarray(sol["g"]).reshape(-1)
            defect = float(np.max(np.abs(g))) if g.size else 0.0
            ok = status in _OK_STATUSES and bool(np.all(np.isfinite(w)))
            if ok and defect <= DEFECT_TOLERANCE:
                break
            args.pop("lam_x0", None)
            args.pop("lam_g0", None)
        else:
            cause = _LIKELY_CAUSE.get(status, "see IPOPT's documentation of this status")
            if ok:
                cause = f"the collocation defect {defect:.2g} exceeds {DEFECT_TOLERANCE:g}"
            raise PlanningError(
                f"planning failed after {iterations} IPOPT iterations ({status}): {cause}"
            )
        x, u = nlp.unpack(w)
        # the end states are fixed variables: write them exactly as requested
        x[0], x[-1] = xi, xf
        traj = Trajectory.from_knots(t0 + dt * np.arange(n), x, u, self.platform)
        duals = (
            np.asarray(sol["lam_x"]).reshape(-1).copy(),
            np.asarray(sol["lam_g"]).reshape(-1).copy(),
        )
        return PlanResult(
            trajectory=traj,
            cost=float(sol["f"]),
            solve_time_s=time.perf_counter() - start - build_time,
            iterations=iterations,
            status=status,
            build_time_s=build_time,
            _duals=duals,
        )

    def plan_waypoints(
        self,
        states: ArrayLike,
        segment_duration: float | Sequence[float],
        knots_per_segment: int | None = None,
        closed: bool = False,
    ) -> PlanResult:
        """Plan through a list of states, segment by segment, and stitch the segments.

        Segment i goes from the end of segment i−1 (its exact final state, heading unwrapped,
        so the result is continuous) to ``states[i+1]`` and is warm-started from segment i−1
        (moved rigidly onto its start, with its multipliers).

        Parameters
        ----------
        states : shape (M, 7), M ≥ 2 (M ≥ 1 if closed)
        segment_duration : [s], one for all segments or one per segment
        knots_per_segment : N of each segment, default ``planner.knots``
        closed : also plan from the last state back to the first (a loop: M segments)

        Returns
        -------
        PlanResult — trajectory from t = 0 over all segments (shared knots merged, see
        :meth:`Trajectory.concatenate`), summed cost, time and iterations, per-segment results
        in ``segments``.

        Raises
        ------
        PlanningError : a bad segment request or a solver failure, naming the segment.
        """
        start = time.perf_counter()
        pts = np.asarray(states, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != NX:
            raise PlanningError(f"waypoints: expected shape (M, 7), got {pts.shape}")
        n_given = len(pts)
        if closed:
            pts = np.vstack((pts, pts[:1]))
        m = len(pts) - 1
        if m < 1:
            raise PlanningError("waypoints: need at least 2 states (or 1 with closed=True)")
        durations = np.asarray(segment_duration, dtype=float).reshape(-1)
        if durations.size == 1:
            durations = np.full(m, durations[0])
        if durations.shape != (m,):
            raise PlanningError(
                f"waypoints: {durations.size} segment durations for {m} segments"
            )
        results: list[PlanResult] = []
        prev: PlanResult | None = None
        x_start = _as_state(pts[0], "waypoint 0")
        t0 = 0.0
        for i in range(m):
            try:
                res = self.plan(
                    x_start, pts[i + 1], float(durations[i]), knots_per_segment,
                    warm_start=prev, t0=t0,
                )
            except PlanningError as e:
                to = (i + 1) % n_given
                raise PlanningError(f"segment {i + 1} of {m} (to waypoint {to}): {e}") from None
            results.append(res)
            prev = res
            x_start = res.trajectory.x[-1]
            t0 = res.trajectory.tf
        traj = Trajectory.concatenate([r.trajectory for r in results])
        build = sum(r.build_time_s for r in results)
        worst = next((r.status for r in results if r.status != _OK_STATUSES[0]), _OK_STATUSES[0])
        return PlanResult(
            trajectory=traj,
            cost=float(sum(r.cost for r in results)),
            solve_time_s=time.perf_counter() - start - build,
            iterations=sum(r.iterations for r in results),
            status=worst,
            build_time_s=build,
            segments=tuple(results),
        )


def _rotate_lam_g(lam_g: Array, n: int, dth: float) -> Array:
    """Defect multipliers of a plan moved rigidly by a rotation dth: the (x, y) and (ẋ, ẏ)
    rows of every defect rotate with the states."""
    lam = lam_g.reshape(n - 1, NX).copy()
    c, s = math.cos(dth), math.sin(dth)
    rot = np.array([[c, -s], [s, c]])
    lam[:, 0:2] = lam[:, 0:2] @ rot.T
    lam[:, 3:5] = lam[:, 3:5] @ rot.T
    return lam.reshape(-1)
