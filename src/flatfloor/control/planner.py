"""The paper's trajectory planner (eq. 2, docs/design.md §4): Hermite–Simpson direct collocation.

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

Solver strategy (each a separate IPOPT instance on the same NLP, tried in turn until one
returns a plan within :data:`DEFECT_TOLERANCE`):

1. a primal–dual start from the *linearised optimum* (:func:`_build_linearised`): the dynamics
   linearised about the interpolation guess (and, for a warm start from a trajectory, about
   it), the thrusters' sign handled exactly for pairs of opposite thrusters, the other bounds
   ignored — an equality-constrained QP solved by condensing in one CasADi function (~0.5 ms
   at 41 knots). On the nearly linear segments (a circle segment, a line, their targets moved
   by centimetres) it is the optimum to ~1e-11 and IPOPT only certifies it: 1 iteration; a
   turning segment takes 3 instead of 14. Not used when it breaks a bound by more than
   :data:`_LINEAR_MAX_VIOLATION` of the bound's range (that bound is active: IPOPT does
   better from the guess);
2. the :class:`PlanResult` of the same NLP as a primal–dual warm start, when given — one
   iteration for a request that is the previous one moved rigidly. Tried first when the
   linearised optimum is not the optimum (KKT error above :data:`_LINEAR_GOOD_ERROR`: a
   turning segment), as the previous optimum of a similar request is then the better start;
3. Mehrotra's predictor–corrector from the guess (the problem is a QP but for the heading's
   rotation of the body-fixed thrust, and Mehrotra needs ~14 iterations where IPOPT's default
   needs ~18);
4. IPOPT's default globalised algorithm, whose status is reported if it fails too.

Where the time goes (41 knots; IPOPT's ``print_timing_statistics``, CasADi's ``stats()``,
``perf`` and ``cProfile``). A cold solve from the interpolation guess was 14 iterations,
~30 ms: ~4.5 ms per call before the first iteration — 2.5 ms of it MUMPS's analysis (the
symbolic factorisation: once per call, not per iteration, because CasADi starts every solve
with a new IPOPT algorithm; mostly MUMPS's MC64 permutation and scaling), the rest IPOPT's
set-up and the least-squares multipliers' factorisation — then ~1.8 ms per iteration:
MUMPS's numeric factorisation of the 936 × 936 KKT matrix (8.4 k nonzeros, dense fronts of
~40: real flops, ~0.8 ms), its solves, IPOPT's own vector work (~0.35 ms) and the function
evaluations (~0.25 ms). The Python side added ~0.7 ms, mostly CasADi's element-by-element
numpy ⇄ DM conversions. Now: the start above (1 iteration), MUMPS without MC64 scaling in
solvers 1–3 (same iterations, ~2 ms less per call; the robust solver keeps it), no NLP
scaling and a first Hessian perturbation of 1e-2 from a (near) optimum, and every CasADi
call through a function buffer on numpy arrays (:class:`_Buffered`, no conversions):
~3.5 ms per nearly linear segment, of which ~2.4 ms are the IPOPT call, 0.5 ms the
linearised optimum and ~0.5 ms checks, guess and results.

The heading is planned the shortest way: ``x_final[2]`` is replaced by the angle equal to it
modulo 2π that lies within π of ``x_init[2]``.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor.config import MAX_KNOTS, FloorConfig, PlannerConfig
from flatfloor.control.trajectory import Trajectory, write_json_atomic
from flatfloor.errors import PlanningError
from flatfloor.model.dynamics import casadi_xdot
from flatfloor.model.platform import NX, Platform
from flatfloor.model.se2 import wrap

Array = NDArray[np.float64]

MIN_KNOT_SPACING_S = 1e-4
"""Finest knot spacing Δt [s] accepted. Finer knots bring the Δt-scaled terms of the defects
(Δt·F/m ≲ 1e-7 m/s per knot at full thrust) down to the rounding level of the states, where
IPOPT's tolerances can no longer be met reliably (and no controller runs that fast)."""


DEFECT_TOLERANCE = 1e-8
"""Largest collocation defect (max norm, state units) a returned plan may have."""

_FAST_MAX_ITERATIONS = 100
"""Iterations the fast (Mehrotra) solver gets before the robust one takes over."""

_WARM_MAX_ITERATIONS = 30
"""Iterations a primal–dual warm start gets before the next strategy takes over."""

_LINEAR_MAX_VIOLATION = 0.05
"""Largest bound violation of the linearised optimum, as a fraction of the bound's range,
for which IPOPT starts from it; beyond, a bound it ignores is active and IPOPT does better
from the interpolation guess (e.g. a rest-to-rest move near the thrust limit: 14 iterations
from the guess, 18 from the clipped linearised optimum)."""

_LINEAR_GOOD_ERROR = 1e-6
"""KKT error of a linearised optimum below which no other is tried (on the nearly linear
segments it is ~1e-13 and IPOPT needs 1 iteration from it)."""

_EXPAND_MAX_KNOTS = 100
"""Knot counts up to this get the linearised optimum as one expanded SX function (~0.5 ms at
41 knots, ~0.2 s to build); larger ones keep the MX graph of per-interval functions (~0.9 ms
at 41 knots, but its build time and size grow only linearly with small constants)."""

_LINEAR_PUSH = 1e-6
"""IPOPT's primal (and slack) warm-start push from the linearised optimum. Smaller pushes
start with a smaller complementarity but leave the Newton step no room for the start's
rounding: 1e-7 costs 3 iterations on the circle segment instead of 1, 1e-8 five."""

_LINEAR_OFF_FACTOR = 2.5
"""κ: the bound multiplier of a thruster that the linearised optimum has off starts at no less
than 2 r κ δ (δ = :data:`_LINEAR_PUSH`), i.e. IPOPT's barrier curvature z/s there at
2.5 × the cost's 2 r. One iteration on all the nearly linear segments for κ in 1.5 … 5; 2 on
the line for κ = 0.5, 2 on them all for κ = 15."""

_LINEAR_MULT_PUSH = 1e-8
"""IPOPT's multiplier warm-start push from the linearised optimum: the multipliers of the
inactive bounds start this small (1e-6: 2 iterations on the circle segment instead of 1;
1e-9 and below: one more on some turning segments)."""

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
        """The plan JSON of docs/design.md §7 (t, x, u, dx, cost, solve_time_s, …)."""
        return self.trajectory.to_json(self.meta())

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`to_json` atomically to ``path``."""
        write_json_atomic(path, self.to_json())


# ----------------------------------------------------------------------------- the NLP


class _Buffered:
    """A CasADi function evaluated through its buffer, on numpy arrays owned here.

    CasADi's conversions between numpy and DM go element by element through SWIG: ~70 µs
    per 656-vector into a call and ~40 µs out of it, ~0.7 ms of a 4.5 ms IPOPT call with its
    eight inputs and six outputs. The buffer reads and writes these arrays in place instead.
    Not reentrant: the caller holds the owning :class:`_Nlp`'s lock from the call until it
    has copied what it keeps of the results.
    """

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        self._buf, self._eval = fn.buffer()
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args: ArrayLike) -> list[Array]:
        """Evaluate at ``args`` (one per input, broadcast to its size); the outputs are this
        object's arrays, overwritten by the next call."""
        for dst, src in zip(self.args, args, strict=True):
            dst[:] = src
        self._eval()
        return self.res

    def stats(self) -> dict[str, Any]:
        """The statistics of the last evaluation (for a solver: IPOPT's status, iterations)."""
        return dict(self._buf.stats())


@dataclass
class _Nlp:
    """One built NLP and its solvers, sharing one SX graph:

    - ``fast``: Mehrotra predictor–corrector (the problem is a QP but for the heading's
      rotation of the body thrust; about 25 % fewer iterations than the default on it),
    - ``robust``: IPOPT's default globalised (line-search) algorithm, the fall-back when the
      fast one does not converge,
    - ``warm``: Mehrotra from a previous optimum, primal and dual (IPOPT's warm start),
    - ``linear``: Mehrotra from the linearised optimum, primal and dual.

    Solvers and :attr:`linearised` are :class:`_Buffered`: hold :attr:`lock` while using them.
    """

    n: int
    nu: int
    prob: dict[str, Any]
    cfg: PlannerConfig
    build_time_s: float
    linearised: _Buffered
    """(w̄, Δt) → (w, λ_g, λ_x, e): the linearised optimum about w̄ (:func:`_build_linearised`)"""
    last_build_s: float = 0.0
    lock: threading.Lock = field(default_factory=threading.Lock)
    _solvers: dict[str, _Buffered] = field(default_factory=dict)

    def solver(self, kind: str) -> _Buffered:
        """The solver of this kind, created on first use (creation time is added to
        ``build_time_s``). Inputs x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0; outputs x, f, g,
        lam_x, lam_g, lam_p."""
        s = self._solvers.get(kind)
        if s is None:
            import casadi as ca  # only when an NLP is solved: see _build

            t0 = time.perf_counter()
            opts = {
                "expand": True, "print_time": False, "calc_lam_p": False,
                "ipopt": _ipopt_options(self.cfg, kind),
            }
            s = _Buffered(ca.nlpsol(f"hermite_simpson_{self.n}_{kind}", "ipopt", self.prob, opts))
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


SOLVER_KINDS = ("linear", "warm", "fast", "robust")
"""The solvers a request may try (:func:`_ipopt_options`), each created on its first use."""


def _ipopt_options(cfg: PlannerConfig, kind: str) -> dict[str, Any]:
    """IPOPT's options for a solver kind: ``fast`` (Mehrotra from the guess), ``robust``
    (IPOPT's default algorithm), ``warm`` (Mehrotra from a previous plan's optimum, primal and
    dual) or ``linear`` (Mehrotra from the linearised optimum, primal and dual)."""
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
    if kind in ("fast", "warm", "linear"):
        opts["mehrotra_algorithm"] = "yes"
        # Mehrotra's steps are not globalised: give up early and let the robust solver
        # finish; its restoration phase must not inherit Mehrotra's settings (IPOPT 3.14
        # crashes in the restoration phase's search direction when it does)
        opts["resto.mehrotra_algorithm"] = "no"
        opts["max_iter"] = min(cfg.max_iterations, _FAST_MAX_ITERATIONS)
        # MUMPS's MC64 permutation and scaling are ~2 ms of every call's analysis and
        # factorisations and change nothing on these problems (states and inputs of order
        # one); the robust solver keeps them for the badly scaled requests
        opts["mumps_permuting_scaling"] = 0
        opts["mumps_scaling"] = 0
    if kind in ("warm", "linear"):
        # from a (near) optimum: IPOPT's scaling would change nothing here (it scales only
        # gradients above 100) but costs a Jacobian evaluation; where the KKT matrix is not
        # quite convex there (a turning segment), the first perturbation tried is 1e-2
        # rather than 1e-4 (one factorisation less)
        opts["nlp_scaling_method"] = "none"
        opts["first_hessian_perturbation"] = 1e-2
        # iterative refinement of the KKT solves only where their residual asks for it
        # (IPOPT's test stays on; one back-solve and residual less per solve, ~0.15 ms)
        opts["min_refinement_steps"] = 0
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
    if kind == "linear":
        opts.update(
            warm_start_init_point="yes",
            warm_start_bound_push=_LINEAR_PUSH,
            warm_start_bound_frac=_LINEAR_PUSH,
            warm_start_slack_bound_push=_LINEAR_PUSH,
            warm_start_slack_bound_frac=_LINEAR_PUSH,
            warm_start_mult_bound_push=_LINEAR_MULT_PUSH,
        )
        opts["max_iter"] = min(cfg.max_iterations, _WARM_MAX_ITERATIONS)
    return opts


def _build(n: int, platform: Platform, r_diag: Array, cfg: PlannerConfig) -> _Nlp:
    # casadi only when an NLP is built: importing this module (every run's processes do,
    # planning or not) stays light
    import casadi as ca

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
    linearised = _Buffered(_build_linearised(n, platform, r_diag))
    nlp = _Nlp(n, nu, prob, cfg, time.perf_counter() - t0, linearised)
    nlp.solver("linear")
    return nlp


def _thruster_pairs(platform: Platform, r_diag: Array) -> tuple[list[int], list[tuple[int, int]]]:
    """Inputs of the linearised problem: (free inputs, pairs of opposite thrusters).

    A pair is two thrusters (inputs ≥ 1, both bounded below by 0) whose wrench columns are
    exact opposites and whose weights are equal: only their net n = f_a − f_b enters the
    dynamics, and the cheapest split is (max(n, 0), max(−n, 0)) at cost r n², so the pair is
    one free input of the linearised problem, with its sign bound handled exactly. The wheel
    torque and unpaired thrusters are free inputs (their bounds ignored)."""
    w = platform.wrench_matrix
    tol = 1e-12 * float(np.max(np.abs(w)))
    used: set[int] = set()
    pairs: list[tuple[int, int]] = []
    for a in range(1, platform.nu):
        for b in range(a + 1, platform.nu):
            if (
                a not in used and b not in used and r_diag[a] == r_diag[b]
                and np.allclose(w[:, a], -w[:, b], rtol=0.0, atol=tol)
            ):
                pairs.append((a, b))
                used |= {a, b}
    return [j for j in range(platform.nu) if j not in used], pairs


def _build_linearised(
    n: int, platform: Platform, r_diag: Array, expand: bool | None = None
) -> Any:
    """The linearised optimum about a point w̄ = (x̄, ū), as a CasADi function
    (w̄, Δt) → (w, λ_g, λ_x, e) with w the new point, λ_g, λ_x its multipliers in IPOPT's
    (CasADi's) convention, ready for a primal–dual warm start, and e its KKT error in the
    NLP (the larger of its largest defect and the largest entry of the Lagrangian's gradient
    over the free variables; bounds other than the thrusters' sign not counted).

    The defects are linearised about w̄,
    ``d_k + A_k δx_k + B_k δx_{k+1} + C_k δv_k + D_k δv_{k+1} = 0``, in the inputs v of
    :func:`_thruster_pairs` (u = T v): the problem ``min Σ_k v_kᵀ R_v v_k`` subject to them
    and to δx_0 = δx_{N−1} = 0 — all other bounds ignored — is an equality-constrained QP
    with one solution, found by condensing:

    - backward, Φ_{N−1} = I, G_k = Φ_{k+1} B_k⁻¹, Φ_k = −G_k A_k: the end state is
      δx_{N−1} = c + M δv with M's blocks −G_k C_k (at v_k) and −G_k D_k (at v_{k+1}) and
      c = −Σ G_k d_k;
    - the minimum-norm step: μ = (M H⁻¹ Mᵀ)⁻¹ (c − M v̄) (7 × 7, Jacobi-scaled),
      v = −H⁻¹ Mᵀ μ with H = 2 R_v;
    - forward, δx_{k+1} = −B_k⁻¹ (d_k + A_k δx_k + C_k δv_k + D_k δv_{k+1});
    - the defects' multipliers λ_k = −G_kᵀ μ, the thrusters' bound multipliers from the
      pair split (−2 r |n| on the thruster of a pair that is off, 0 elsewhere; in λ_x at
      least 2 r κ δ in magnitude, κ = :data:`_LINEAR_OFF_FACTOR`, δ = :data:`_LINEAR_PUSH`).

    ``expand``: one SX function (default for N ≤ :data:`_EXPAND_MAX_KNOTS`) or the MX graph
    of per-interval functions (default above).

    Where the dynamics are linear along w̄ (a heading that w̄ already has right) the result
    is feasible, and optimal in the NLP when no other bound is active and w̄'s inputs give
    the heading's influence right too (the linearisation takes ∂ẋ/∂θ at ū); a second step
    from the result fixes that (see :func:`_linearised_start`).
    """
    import casadi as ca  # only when an NLP is built: see _build

    nu = platform.nu
    free, pairs = _thruster_pairs(platform, r_diag)
    nv = len(free) + len(pairs)
    t_map = np.zeros((nu, nv))  # u (signed) = T v, with W T v the pair's net wrench
    t_inv = np.zeros((nv, nu))  # v̄ = T⁺ ū
    r_v = np.zeros(nv)
    for c, j in enumerate(free):
        t_map[j, c] = t_inv[c, j] = 1.0
        r_v[c] = r_diag[j]
    for c, (a, b) in enumerate(pairs, len(free)):
        t_map[a, c], t_map[b, c] = 0.5, -0.5
        t_inv[c, a], t_inv[c, b] = 1.0, -1.0
        r_v[c] = r_diag[a]
    # a zero weight leaves the QP without a unique solution: weigh it a little for the guess
    r_max = float(r_v.max()) if r_v.size and r_v.max() > 0 else 1.0
    r_v = np.maximum(r_v, 1e-9 * r_max)
    h_inv = np.tile(0.5 / r_v, n)

    # one interval: B⁻¹ [d, A, C, D] and B
    x0, x1 = ca.SX.sym("x0", NX), ca.SX.sym("x1", NX)
    u0, u1 = ca.SX.sym("u0", nu), ca.SX.sym("u1", nu)
    h = ca.SX.sym("h")
    f0, f1 = casadi_xdot(x0, u0, platform), casadi_xdot(x1, u1, platform)
    xm = 0.5 * (x0 + x1) + h / 8.0 * (f0 - f1)
    d = x1 - x0 - h / 6.0 * (f0 + 4.0 * casadi_xdot(xm, 0.5 * (u0 + u1), platform) + f1)
    tm = ca.DM(t_map)
    b = ca.jacobian(d, x1)
    rhs = ca.horzcat(
        d, ca.jacobian(d, x0), ca.mtimes(ca.jacobian(d, u0), tm), ca.mtimes(ca.jacobian(d, u1), tm)
    )
    nq = 1 + NX + 2 * nv
    interval = ca.Function("interval", [x0, u0, x1, u1, h], [ca.solve(b, rhs), b])
    # the new point's defect and the gradient of λᵀd (for its KKT error)
    lam_k = ca.SX.sym("lam", NX)
    ld = ca.dot(lam_k, d)
    check = ca.Function("check", [x0, u0, x1, u1, h, lam_k], [
        ca.mmax(ca.fabs(d)), ca.gradient(ld, x0), ca.gradient(ld, u0), ca.gradient(ld, x1),
        ca.gradient(ld, u1),
    ])

    # backward step: (Φ_{k+1}, B⁻¹[d A C D], B) → (Φ_k, [−G C, −G D, −G d], G)
    phi = ca.SX.sym("phi", NX, NX)
    q = ca.SX.sym("q", NX, nq)
    bk = ca.SX.sym("b", NX, NX)
    qd, qa, qc, qdd = q[:, 0], q[:, 1:1 + NX], q[:, 1 + NX:1 + NX + nv], q[:, 1 + NX + nv:]
    back = ca.Function("back", [phi, q, bk], [
        -ca.mtimes(phi, qa),
        ca.horzcat(-ca.mtimes(phi, qc), -ca.mtimes(phi, qdd), -ca.mtimes(phi, qd)),
        ca.solve(bk.T, phi.T).T,
    ])
    # forward step: (δx_k, B⁻¹[d A C D], δv_k, δv_{k+1}) → δx_{k+1}
    dx = ca.SX.sym("dx", NX)
    dv0, dv1 = ca.SX.sym("dv0", nv), ca.SX.sym("dv1", nv)
    fwd = ca.Function("fwd", [dx, q, dv0, dv1], [
        -(qd + ca.mtimes(qa, dx) + ca.mtimes(qc, dv0) + ca.mtimes(qdd, dv1))
    ])
    # the minimum-norm step on the end-state condition
    ms = ca.SX.sym("M", NX, nv * n)
    cs = ca.SX.sym("c", NX)
    vb = ca.SX.sym("vbar", nv * n)
    hi = ca.DM(h_inv)
    s_mat = ca.mtimes(ms, ca.mtimes(ca.diag(hi), ms.T))
    sc = 1.0 / ca.sqrt(ca.diag(s_mat))
    dsc = ca.diag(sc)
    mu_s = sc * ca.solve(ca.mtimes(dsc, ca.mtimes(s_mat, dsc)), sc * (cs - ca.mtimes(ms, vb)))
    step = ca.Function("step", [ms, cs, vb], [mu_s, -hi * ca.mtimes(ms.T, mu_s)])
    # v → u and the thrusters' bound multipliers (λ_x < 0 at a lower bound), as the optimum
    # of the linearised problem has them (for its KKT error) and as IPOPT starts from them:
    # on the thruster of a pair that is off, 2 r |n| — and for the start at least 2 r κ δ,
    # so that IPOPT's barrier term z/s at the pushed start (s = δ) prices a step below zero
    # at least like the cost does. A pair that is off altogether (n = 0, both multipliers 0
    # at the optimum) otherwise looks to IPOPT like a free net force at half the cost, the
    # KKT matrix loses its inertia (a line: δ_w = 1 needed) and it takes 2 iterations, not 1.
    vs = ca.SX.sym("v", nv)
    us: list[Any] = [None] * nu
    lams: list[Any] = [ca.SX(0.0)] * nu
    starts: list[Any] = [ca.SX(0.0)] * nu
    least = _LINEAR_OFF_FACTOR * _LINEAR_PUSH
    for c, j in enumerate(free):
        us[j] = vs[c]
    for c, (a, b_) in enumerate(pairs, len(free)):
        us[a], us[b_] = ca.fmax(vs[c], 0.0), ca.fmax(-vs[c], 0.0)
        lams[a], lams[b_] = -2.0 * r_v[c] * us[b_], -2.0 * r_v[c] * us[a]
        starts[a] = -2.0 * r_v[c] * ca.fmax(us[b_], least) * (vs[c] <= 0.0)
        starts[b_] = -2.0 * r_v[c] * ca.fmax(us[a], least) * (vs[c] >= 0.0)
    split = ca.Function(
        "split", [vs], [ca.vertcat(*us), ca.vertcat(*lams), ca.vertcat(*starts)]
    )

    m = n - 1
    xs = ca.MX.sym("X", NX, n)
    uu = ca.MX.sym("U", nu, n)
    dt = ca.MX.sym("dt")
    qs, bs = interval.map(m)(xs[:, :-1], uu[:, :-1], xs[:, 1:], uu[:, 1:], dt)

    def blocks(width: int, order: Sequence[int]) -> list[int]:
        return [k * width + i for k in order for i in range(width)]

    rev = list(range(m - 1, -1, -1))
    _, contrib, g_all = back.mapaccum("backward", m)(
        ca.MX.eye(NX), qs[:, blocks(nq, rev)], bs[:, blocks(NX, rev)]
    )
    wc = 2 * nv + 1
    contrib = contrib[:, blocks(wc, rev)]  # back in interval order
    g_all = g_all[:, blocks(NX, rev)]
    m_c = contrib[:, [k * wc + i for k in range(m) for i in range(nv)]]
    m_d = contrib[:, [k * wc + nv + i for k in range(m) for i in range(nv)]]
    m_full = ca.horzcat(m_c, ca.MX.zeros(NX, nv)) + ca.horzcat(ca.MX.zeros(NX, nv), m_d)
    c_end = ca.sum2(contrib[:, [k * wc + 2 * nv for k in range(m)]])
    v_bar = ca.mtimes(ca.DM(t_inv), uu)
    mu, v = step(m_full, c_end, ca.vec(v_bar))
    v = ca.reshape(v, nv, n)
    dv = v - v_bar
    dxs = fwd.mapaccum("forward", m)(ca.MX.zeros(NX), qs, dv[:, :-1], dv[:, 1:])
    x_new = xs + ca.horzcat(ca.MX.zeros(NX), dxs)
    lam_g = -ca.mtimes(mu.T, g_all).T  # λ_k = −G_kᵀ μ, stacked
    u_new, lam_u, lam_start = split.map(n)(v)
    # KKT error of the new point in the NLP: its largest defect and the largest entry of the
    # Lagrangian's gradient over the free variables (interior states, inputs)
    dmax, gx0, gu0, gx1, gu1 = check.map(m)(
        x_new[:, :-1], u_new[:, :-1], x_new[:, 1:], u_new[:, 1:], dt, ca.reshape(lam_g, NX, m)
    )
    zx, zu = ca.MX.zeros(NX, 1), ca.MX.zeros(nu, 1)
    grad_x = ca.horzcat(gx0, zx) + ca.horzcat(zx, gx1)
    grad_u = ca.horzcat(gu0, zu) + ca.horzcat(zu, gu1) + 2.0 * ca.DM(r_diag) * u_new + lam_u
    error = ca.fmax(ca.mmax(dmax), ca.fmax(ca.mmax(ca.fabs(grad_x[:, 1:-1])),
                                           ca.mmax(ca.fabs(grad_u))))
    fn = ca.Function(
        f"linearised_{n}",
        [ca.vertcat(ca.vec(xs), ca.vec(uu)), dt],
        [ca.vertcat(ca.vec(x_new), ca.vec(u_new)), lam_g,
         ca.vertcat(ca.MX.zeros(NX * n), ca.vec(lam_start)), error],
    )
    if expand is None:
        expand = n <= _EXPAND_MAX_KNOTS
    return fn.expand() if expand else fn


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


@dataclass(frozen=True)
class _Attempt:
    """One IPOPT attempt of a request: the solver kind and its start (primal, and the
    multipliers for the warm-start kinds)."""

    kind: str
    x0: Array
    lam_g0: Array | None = None
    lam_x0: Array | None = None


def _linearised_start(
    nlp: _Nlp, bases: Sequence[Array], dt: float, lbx: Array, ubx: Array
) -> tuple[Array, Array, Array, float] | None:
    """(x0, λ_g, λ_x, KKT error) of the linearised optimum with the smallest KKT error, moved
    into the bounds; None when none qualifies.

    A step about each point of ``bases`` in turn (the guess; the previous plan, for a warm
    start), and when its KKT error is above :data:`_LINEAR_GOOD_ERROR` a second step from the
    result (the first step's ∂ẋ/∂θ is taken at the guess's inputs: a circle segment whose
    target moved 2 cm has KKT error 3e-4 after the first step, 4e-8 after the second; moved
    20 cm, IPOPT needs 11 iterations from the first and 2 from the second), until one is good
    enough. A candidate qualifies when it is finite and violates no bound by more than
    :data:`_LINEAR_MAX_VIOLATION` of the bound's range (fixed variables excepted: they are
    set exactly).
    """
    span = ubx - lbx
    ranged = np.isfinite(span) & (span > 0)

    def step(w0: Array) -> tuple[float, Array, Array, Array] | None:
        w, lam_g, lam_x, err = (a.copy() for a in nlp.linearised(w0, dt))
        e = float(err[0])
        if not (math.isfinite(e) and np.all(np.isfinite(w)) and np.all(np.isfinite(lam_g))):
            return None
        over = np.maximum(lbx - w, w - ubx)[ranged] / span[ranged]
        if over.size and float(over.max()) > _LINEAR_MAX_VIOLATION:
            return None
        return e, w, lam_g, lam_x

    best: tuple[float, Array, Array, Array] | None = None
    for w0 in bases:
        cand = step(w0)
        if cand is not None and cand[0] > _LINEAR_GOOD_ERROR:
            again = step(np.clip(cand[1], lbx, ubx))
            if again is not None and again[0] < cand[0]:
                cand = again
        if cand is not None and (best is None or cand[0] < best[0]):
            best = cand
        if best is not None and best[0] <= _LINEAR_GOOD_ERROR:
            break
    if best is None:
        return None
    return np.clip(best[1], lbx, ubx), best[2], best[3], best[0]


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

    def initial_guess(
        self,
        x_init: ArrayLike,
        x_final: ArrayLike,
        duration: float,
        knots: int | None = None,
        warm_start: Trajectory | PlanResult | None = None,
    ) -> tuple[Array, Array]:
        """The point IPOPT's first attempt of :meth:`plan` starts from, as (x (N, 7),
        u (N, nu)): the linearised optimum if it is used, else the guess (both within the
        bounds). For comparisons that give another solver the same start.

        Raises
        ------
        PlanningError : a bad request (see :meth:`check_request`).
        """
        xi, xf, t, n = self.check_request(x_init, x_final, duration, knots)
        nlp, _ = _get_nlp(n, self.platform, self.r_diag, self.cfg)
        with nlp.lock:
            attempts = self._attempts(nlp, xi, xf, t, n, warm_start)[0]
        return nlp.unpack(attempts[0].x0.copy())

    def _bounds(self, n: int, xi: Array, xf: Array) -> tuple[Array, Array, Array, Array]:
        """(lbx, ubx) of the NLP and the state bounds (lower, upper), shape (N, 7)."""
        lbx_x = np.tile(self.x_lower, (n, 1))
        ubx_x = np.tile(self.x_upper, (n, 1))
        lbx_x[0] = ubx_x[0] = xi
        lbx_x[-1] = ubx_x[-1] = xf
        u_lo = np.tile(self.u_lower, (n, 1))
        u_up = np.tile(self.u_upper, (n, 1))
        return (np.concatenate((lbx_x.reshape(-1), u_lo.reshape(-1))),
                np.concatenate((ubx_x.reshape(-1), u_up.reshape(-1))), lbx_x, ubx_x)

    def _attempts(
        self,
        nlp: _Nlp,
        xi: Array,
        xf: Array,
        t: float,
        n: int,
        warm_start: Trajectory | PlanResult | None,
    ) -> tuple[list[_Attempt], Array, Array]:
        """The solver attempts of a request in order (see the module's solver strategy), and
        the NLP's (lbx, ubx)."""
        lbx, ubx, lbx_x, ubx_x = self._bounds(n, xi, xf)
        prev = warm_start.trajectory if isinstance(warm_start, PlanResult) else warm_start
        duals: tuple[Array, Array] | None = None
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
                # same NLP: its optimum, multipliers included (the defect multipliers
                # rotated with the states) — one iteration when the request is the previous
                # one moved rigidly
                lam_x, lam_g = warm_start._duals
                duals = (lam_x, _rotate_lam_g(lam_g, n, xi[2] - prev.x[0, 2]))
        w0 = nlp.pack(np.clip(x0, lbx_x, ubx_x), np.clip(u0, self.u_lower, self.u_upper))
        attempts: list[_Attempt] = []
        bases = [w0]
        if prev is not None:
            # the interpolation first: the previous plan's inputs make the linearisation of
            # the heading's influence worse for a moved target (a line's target moved 2 cm
            # sideways: KKT error 7e-3 about the previous plan, 1e-13 about the guess); the
            # previous plan itself only without its optimum's multipliers (with them, the
            # "warm" attempt does better where the interpolation is not good enough)
            interp = nlp.pack(np.clip(_guess(xi, xf, n, t), lbx_x, ubx_x),
                              np.tile(0.005 * (self.u_lower + self.u_upper), (n, 1)))
            bases = [interp] if duals is not None else [interp, w0]
        lin = _linearised_start(nlp, bases, t / (n - 1), lbx, ubx)
        if lin is not None:
            attempts.append(_Attempt("linear", lin[0], lam_g0=lin[1], lam_x0=lin[2]))
        if duals is not None:
            warm = _Attempt("warm", w0, lam_g0=duals[1], lam_x0=duals[0])
            # a linearised optimum that is not the optimum (a turning segment) is a worse
            # start than the previous optimum of a similar request: re-planning a turning
            # segment whose target moved 2 cm takes 3 iterations (median) from the latter,
            # 7 from the former
            if lin is not None and lin[3] > _LINEAR_GOOD_ERROR:
                attempts.insert(0, warm)
            else:
                attempts.append(warm)
        attempts += [_Attempt("fast", w0), _Attempt("robust", w0)]
        return attempts, lbx, ubx

    def prepare(self, knots: int | None = None) -> float:
        """Build the NLP of ``knots`` (default ``planner.knots``) and every solver a request
        may try (:data:`SOLVER_KINDS`) now, not on first use: a real-time re-planner calls
        it before the clock starts (the first warm-started re-plan otherwise creates its
        solver, some 50 ms). Returns the build time spent [s]."""
        n = self.cfg.knots if knots is None else int(knots)
        nlp, spent = _get_nlp(n, self.platform, self.r_diag, self.cfg)
        with nlp.lock:
            for kind in SOLVER_KINDS:
                nlp.solver(kind)
                spent += nlp.last_build_s
        return spent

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
            x_final, and its inputs are the guess (and a second point, after the
            interpolation, to linearise the dynamics about); a :class:`PlanResult` with the
            same N and duration also gives its multipliers (primal–dual warm start).
            Default: an interpolation between the end states (:func:`_guess`).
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
        with nlp.lock:
            attempts, lbx, ubx = self._attempts(nlp, xi, xf, t, n, warm_start)
            iterations = 0
            for attempt in attempts:
                solver = nlp.solver(attempt.kind)
                build_time += nlp.last_build_s
                lam_x0 = 0.0 if attempt.lam_x0 is None else attempt.lam_x0
                lam_g0 = 0.0 if attempt.lam_g0 is None else attempt.lam_g0
                res = solver(attempt.x0, dt, lbx, ubx, 0.0, 0.0, lam_x0, lam_g0)
                stats = solver.stats()
                status = str(stats.get("return_status", "unknown"))
                iterations += int(stats.get("iter_count", 0))
                w, g = res[0], res[2]
                defect = float(np.max(np.abs(g))) if g.size else 0.0
                ok = status in _OK_STATUSES and bool(np.all(np.isfinite(w)))
                if ok and defect <= DEFECT_TOLERANCE:
                    break
            else:
                cause = _LIKELY_CAUSE.get(status, "see IPOPT's documentation of this status")
                if ok:
                    cause = f"the collocation defect {defect:.2g} exceeds {DEFECT_TOLERANCE:g}"
                raise PlanningError(
                    f"planning failed after {iterations} IPOPT iterations ({status}): {cause}"
                )
            w = w.copy()
            cost = float(res[1][0])
            duals = (res[3].copy(), res[4].copy())
        x, u = nlp.unpack(w)
        # the end states are fixed variables: write them exactly as requested
        x[0], x[-1] = xi, xf
        traj = Trajectory.from_knots(t0 + dt * np.arange(n), x, u, self.platform)
        return PlanResult(
            trajectory=traj,
            cost=cost,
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
