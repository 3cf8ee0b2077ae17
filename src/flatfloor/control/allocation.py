"""Allocation of the relaxed-model control to thrusters that can only push.

The feedback controller designs for the relaxed model, in which every thruster force f_i is a
real number: some come out negative, some above the thrust f̄_i. Clipping them would change
the wrench and lose authority (a "negative" thruster is simply lost). Instead the request is
read as the body wrench it stands for, ``w = W f_request`` (``W`` the thruster columns of
:attr:`Platform.wrench_matrix`: rows F_x, F_y in the body frame [N] and the torque [N m]),
and a new set of forces is found with

    W f = w,   0 ≤ f ≤ f̄,   Σ f minimal (fuel).

If no such f exists, the wrench is scaled down uniformly, ``w ← α w`` with the largest
α ∈ [0, 1] that fits (the direction is kept), and the result reports the saturation. The
wheel torque τ passes through, clipped to the wheel torque limit.

Two solvers:

- **Counter-facing pairs** (the ESA layout; any layout in which every thruster has a partner at
  the same point pushing the opposite way): each pair is one signed force g_j = f_i − f_partner
  with fuel |g_j|. With p pairs whose wrench matrix has rank 3 and p ≤ 4 the solutions form a
  point or a line g = g₀ + s n (g₀ the least-squares solution, n the null vector), and the fuel
  Σ|g₀ + s n| is a convex piecewise-linear function of s: its minimum is a weighted median of
  the kinks, clamped into the interval of s where every g_j is within its bounds. Among
  equally cheap solutions the one nearest g₀ (least squares) is taken, so the allocation is
  continuous in the request. Closed form, a few tens of µs.
- **Any other thruster list**: two small linear programmes (HiGHS through
  :func:`scipy.optimize.linprog`): the largest feasible α, then the least fuel at α w.
  About a millisecond.
"""

from __future__ import annotations

import math
import weakref
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor.model.platform import Platform

Array = NDArray[np.float64]

_GEOMETRY_TOLERANCE = 1e-9
"""Relative tolerance [m, unit direction] for two thrusters to count as a counter-facing pair."""


class Allocation(NamedTuple):
    """One allocation.

    Attributes
    ----------
    u : ndarray, shape (1 + n,) — [τ, f_0 … f_{n-1}] [N m, N …], 0 ≤ f ≤ f̄, |τ| ≤ limit
    scale : α ∈ [0, 1] — fraction of the requested thruster wrench delivered (1: all of it)
    wheel_clipped : the wheel torque was clipped to its limit
    """

    u: Array
    scale: float
    wheel_clipped: bool

    @property
    def saturated(self) -> bool:
        """True when the thrusters could not give the wrench or the wheel was clipped."""
        return self.scale < 1.0 or self.wheel_clipped


def find_pairs(platform: Platform) -> list[tuple[int, int]] | None:
    """Counter-facing pairs (i, partner) covering every thruster, or None.

    Two thrusters form a pair when they act at the same point in opposite directions
    (their wrench columns are opposite).
    """
    n = platform.n_thrusters
    if n == 0 or n % 2:
        return None
    pos, dirs = platform.positions, platform.directions
    scale = max(1.0, float(np.max(np.abs(pos))))
    free = list(range(n))
    pairs = []
    while free:
        i = free.pop(0)
        for j in free:
            if (
                np.max(np.abs(pos[i] - pos[j])) <= _GEOMETRY_TOLERANCE * scale
                and np.max(np.abs(dirs[i] + dirs[j])) <= _GEOMETRY_TOLERANCE
            ):
                pairs.append((i, j))
                free.remove(j)
                break
        else:
            return None
    return pairs


class Allocator:
    """Thruster allocation for one platform (see the module docstring).

    Parameters
    ----------
    platform : thruster geometry, thrusts and the wheel torque limit
    method : ``"auto"`` (pairs when the layout allows it, else the LP), ``"pairs"`` or ``"lp"``

    Raises
    ------
    ValueError : ``method="pairs"`` for a layout without the pair structure.
    """

    def __init__(self, platform: Platform, method: str = "auto") -> None:
        if method not in ("auto", "pairs", "lp"):
            raise ValueError(f"method must be 'auto', 'pairs' or 'lp', got {method!r}")
        self.n = platform.n_thrusters
        self.wrench = np.array(platform.wrench_matrix[:, 1:], dtype=float)
        self.forces = np.array(platform.forces, dtype=float)
        self.torque_limit = float(platform.wheel_torque_limit)
        self._pairs = self._setup_pairs(platform) if method != "lp" else None
        if method == "pairs" and self._pairs is None:
            raise ValueError(
                "the thruster layout is not counter-facing pairs with a rank-3 wrench matrix "
                "and at most 4 pairs; use method='lp'"
            )
        self.method = "pairs" if self._pairs is not None else "lp"

    # ------------------------------------------------------------------ set-up

    def _setup_pairs(self, platform: Platform) -> _PairSolver | None:
        pairs = find_pairs(platform)
        if pairs is None or len(pairs) > 4:
            return None
        first = np.array([i for i, _ in pairs])
        partner = np.array([j for _, j in pairs])
        wp = self.wrench[:, first]
        if np.linalg.matrix_rank(wp) < 3:
            return None
        return _PairSolver(first, partner, wp, self.forces[first], self.forces[partner], self.n)

    # ------------------------------------------------------------------ solve

    def wrench_of(self, u: ArrayLike) -> Array:
        """Body wrench [F_x, F_y, T] [N, N, N m] of the thrusters of u = [τ, f …], shape (3,)."""
        return self.wrench @ np.asarray(u, dtype=float)[1:]

    def solve(self, u: ArrayLike) -> Allocation:
        """Allocate a relaxed control.

        Parameters
        ----------
        u : shape (1 + n,) — [τ, f_0 … f_{n-1}] [N m, N …]; any real forces

        Returns
        -------
        Allocation — forces in [0, f̄] whose wrench is α times the requested one.
        """
        ua = np.asarray(u, dtype=float)
        if ua.shape != (self.n + 1,):
            raise ValueError(f"u must have shape ({self.n + 1},), got {ua.shape}")
        tau = float(ua[0])
        clipped = abs(tau) > self.torque_limit
        if clipped:
            tau = math.copysign(self.torque_limit, tau)
        w = self.wrench @ ua[1:]
        if self._pairs is not None:
            f, scale = self._pairs.solve(w)
        else:
            f, scale = self._solve_lp(w)
        out = np.empty(self.n + 1)
        out[0] = tau
        out[1:] = f
        return Allocation(out, scale, clipped)

    def __call__(self, u: ArrayLike) -> Array:
        """``solve(u).u``: [τ, f_0 … f_{n-1}], shape (1 + n,)."""
        return self.solve(u).u

    def _solve_lp(self, w: Array) -> tuple[Array, float]:
        from scipy.optimize import linprog  # here: a run that never solves one never imports it

        n, wm, fmax = self.n, self.wrench, self.forces
        bounds = list(zip(np.zeros(n), fmax, strict=True))
        if not np.any(w):
            return np.zeros(n), 1.0
        res = linprog(np.ones(n), A_eq=wm, b_eq=w, bounds=bounds, method="highs")
        if res.status == 0:
            return np.clip(res.x, 0.0, fmax), 1.0
        # the largest α with α w feasible: variables (f, α), maximise α
        c = np.zeros(n + 1)
        c[-1] = -1.0
        a_eq = np.hstack((wm, -w[:, None]))
        res = linprog(
            c, A_eq=a_eq, b_eq=np.zeros(3), bounds=[*bounds, (0.0, 1.0)], method="highs"
        )
        alpha = float(res.x[-1]) if res.status == 0 else 0.0
        if alpha <= 0.0:
            return np.zeros(n), 0.0
        # least fuel at (a hair below) that α, so the equality is strictly feasible
        alpha_fit = alpha * (1.0 - 1e-9)
        res2 = linprog(
            np.ones(n), A_eq=wm, b_eq=alpha_fit * w, bounds=bounds, method="highs"
        )
        f = res2.x if res2.status == 0 else res.x[:n]
        return np.clip(f, 0.0, fmax), alpha_fit


class _PairSolver:
    """Closed-form least-fuel allocation for p ≤ 4 counter-facing pairs (rank-3 wrench).

    Written with Python floats on purpose: for four pairs that is several times faster than
    numpy's per-call overhead on arrays of four.
    """

    def __init__(
        self,
        first: NDArray[np.intp],
        partner: NDArray[np.intp],
        wp: Array,
        upper: Array,
        partner_force: Array,
        n: int,
    ) -> None:
        self.first: list[int] = first.tolist()
        self.partner: list[int] = partner.tolist()
        self.n = n
        self.hi: list[float] = upper.tolist()  # g_j ≤ f̄ of the first thruster
        self.lo: list[float] = (-partner_force).tolist()  # g_j ≥ −f̄ of its partner
        self.pinv = np.linalg.pinv(wp)  # g0 = pinv w: least squares (min norm) solution
        self.p = wp.shape[1]
        if self.p == 4:
            null = np.linalg.svd(wp)[2][-1]
            null = null / np.max(np.abs(null))
            null[np.abs(null) < 1e-12] = 0.0
        else:
            null = np.zeros(self.p)
        self.null: list[float] = null.tolist()
        self.moving = [j for j in range(self.p) if self.null[j] != 0.0]
        self.fixed = [j for j in range(self.p) if self.null[j] == 0.0]
        self.half_weight = 0.5 * sum(abs(self.null[j]) for j in self.moving)

    def _interval(self, g0: list[float]) -> tuple[float, float, bool]:
        """(s_lo, s_hi, fixed pairs within bounds): s-range keeping every g_j in bounds."""
        lo, hi, nl = self.lo, self.hi, self.null
        ok = all(lo[j] <= g0[j] <= hi[j] for j in self.fixed)
        s_lo, s_hi = -math.inf, math.inf
        for j in self.moving:
            a = (lo[j] - g0[j]) / nl[j]
            b = (hi[j] - g0[j]) / nl[j]
            if nl[j] < 0.0:
                a, b = b, a
            s_lo = max(s_lo, a)
            s_hi = min(s_hi, b)
        return s_lo, s_hi, ok

    def _max_scale(self, g0: list[float]) -> float:
        """Largest α ∈ [0, 1] with some s such that lo ≤ α g0 + s n ≤ hi."""
        lo, hi, nl = self.lo, self.hi, self.null
        alpha = 1.0
        for j in self.fixed:
            if g0[j] > 0.0:
                alpha = min(alpha, hi[j] / g0[j])
            elif g0[j] < 0.0:
                alpha = min(alpha, lo[j] / g0[j])
        # the s-bounds of pair j are l_j(α) = l0_j + c_j α and u_j(α) = u0_j + c_j α with
        # c_j = −g0_j / n_j; α is feasible when l_j(α) ≤ u_k(α) for every j, k
        lows, ups, kinks = [], [], []
        for j in self.moving:
            a, b = lo[j] / nl[j], hi[j] / nl[j]
            if nl[j] < 0.0:
                a, b = b, a
            lows.append(a)
            ups.append(b)
            kinks.append(-g0[j] / nl[j])
        for j in range(len(lows)):
            for k in range(len(ups)):
                coef = kinks[j] - kinks[k]
                if coef > 0.0:
                    alpha = min(alpha, (ups[k] - lows[j]) / coef)
        return max(alpha, 0.0)

    def _cheapest_s(self, g0: list[float], s_lo: float, s_hi: float) -> float:
        """Minimiser of Σ |g0_j + s n_j| over [s_lo, s_hi], nearest 0 among ties."""
        nl = self.null
        pts = sorted((-g0[j] / nl[j], abs(nl[j])) for j in self.moving)
        cum = 0.0
        m_lo = m_hi = pts[-1][0]
        for i, (c, wgt) in enumerate(pts):
            cum += wgt
            if cum >= self.half_weight - 1e-12:
                m_lo = c
                tie = abs(cum - self.half_weight) <= 1e-12 and i + 1 < len(pts)
                m_hi = pts[i + 1][0] if tie else c
                break
        s = min(max(0.0, m_lo), m_hi)  # cheapest; among equals nearest least squares
        return min(max(s, s_lo), s_hi)  # within the thrust bounds

    def solve(self, w: Array) -> tuple[Array, float]:
        g0: list[float] = (self.pinv @ w).tolist()
        scale = 1.0
        s_lo, s_hi, ok = self._interval(g0)
        if not ok or s_lo > s_hi:
            scale = self._max_scale(g0)
            g0 = [scale * g for g in g0]
            s_lo, s_hi, _ = self._interval(g0)
            if s_lo > s_hi:  # rounding at the vertex of the feasible set
                s_lo = s_hi = 0.5 * (s_lo + s_hi)
        s = self._cheapest_s(g0, s_lo, s_hi) if self.moving else 0.0
        f = [0.0] * self.n
        lo, hi, nl = self.lo, self.hi, self.null
        for j in range(self.p):
            g = min(max(g0[j] + s * nl[j], lo[j]), hi[j])
            if g > 0.0:
                f[self.first[j]] = g
            elif g < 0.0:
                f[self.partner[j]] = -g
        return np.array(f), scale


_CACHE: dict[int, tuple[weakref.ref[Platform], Allocator]] = {}
_CACHE_SIZE = 16


def allocator_for(platform: Platform) -> Allocator:
    """The (cached) :class:`Allocator` of a platform.

    The cache holds the last few platforms by identity (weakly: it keeps none alive).
    """
    key = id(platform)
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is platform:
        return hit[1]
    alloc = Allocator(platform)
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (weakref.ref(platform), alloc)
    return alloc


def allocate(u: ArrayLike, platform: Platform) -> Array:
    """Allocate a relaxed control to thrusters that only push.

    Parameters
    ----------
    u : shape (1 + n,) — [τ, f_0 … f_{n-1}] [N m, N …] from the feedback controller; forces
        may be negative or above their thrust
    platform : the thruster geometry and limits

    Returns
    -------
    ndarray, shape (1 + n,) — [τ, f …] with |τ| ≤ the wheel torque limit, 0 ≤ f ≤ f̄ and the
    body wrench W f equal to the requested one (scaled down uniformly when it exceeds what the
    thrusters can give; :meth:`Allocator.solve` reports the scale).
    """
    return allocator_for(platform).solve(u).u
