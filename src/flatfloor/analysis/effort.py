"""The least thrust a run needed: ``impulse_lower_bound_Ns`` (docs/design.md §6).

At every sample j of a tracking run the platform had to follow the plan's acceleration
``a_j`` against the floor and the air bearings. The least total thrust that gives it, with the
reaction wheel taking whatever torque is needed (so only the force counts), is the linear
programme over the truth plant's thruster forces

    minimise Σ_i f_i   subject to   D f = R(θ_j)ᵀ (m a_j − F_ext(x_j)),   0 ≤ f_i ≤ f̄_i

with D (2, n) the plant's thrust directions (body frame), f̄ its thrusts (0 for a failed
thruster), m its mass, θ_j and x_j the truth's heading and state, and F_ext the world-frame
force of the floor (:meth:`EffortModel.floor_wrench`, the floor model at the truth's pose) and
of the bearings (their constant body-frame force and viscous drag). The lower bound is
``Σ_j (t_{j+1} − t_j) · Σ_i f_ij`` over the run (the last sample, which has no interval, adds
nothing); ``impulse_ratio`` is the delivered impulse over it.

The planned acceleration is the central difference of the reference's velocity at the
neighbouring samples (one-sided at the ends of the run): the reference is what the log holds
(``/controller/reference``), so ``flatfloor report LOG.mcap`` rebuilds the same value from the
log. Samples without a finite truth or reference add nothing.

Most samples' LPs are solved exactly without a solver (:func:`certified_pairs`): with two
equality rows and a unit cost per newton, an optimum uses two thrusters whose directions
bound the demand's direction, and a pair is optimal for every demand in its cone (within the
thrusters' bounds) when the dual vector y of the pair (y·d_i = 1 on both) has y·d_k ≤ 1 for
every thruster k — a certificate that depends on the geometry only. The rest (a demand
beyond a pair's bounds, or out of reach) go to HiGHS (:func:`scipy.optimize.linprog`), all
the samples of a fixed chunk of :data:`~flatfloor.analysis.metrics.CHUNK_ROWS` at once: the
chunk's LP is block-diagonal, one block per sample, so its optimum is every sample's optimum
(the blocks share nothing), at a twelfth of the time of one ``linprog`` call per sample. A
demand the thrusters cannot meet is met as closely as they can: each block has slack
variables on its two equality rows at a cost of :data:`SLACK_COST` per newton, and only the
thrust is counted, so the value stays a lower bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flatfloor.config import Config
from flatfloor.sim.floor import FloorMap, load_floor
from flatfloor.sim.kernel import contact_loads, contact_points

Array = NDArray[np.float64]

SLACK_COST = 1.0e3
"""Cost of one newton of unmet demand in the LP, against 1 per newton of thrust (so the
thrusters meet every demand they can: an optimal dual of the thrust LP is far below it)."""


@dataclass(frozen=True)
class EffortModel:
    """What the least thrust depends on: the truth plant's thrusters and mass, the floor
    under its pads, and the air bearings' residual force.

    Attributes
    ----------
    mass : the plant's mass m [kg]
    directions : shape (n, 2) — unit thrust directions, body frame
    forces : shape (n,) — each thruster's thrust f̄_i [N] (0: failed)
    floor : the floor map
    pads : shape (p, 2) — floor contacts, body frame, from the point whose state the truth
        holds [m]
    loads : shape (p,) — the contacts' normal loads [N]
    lever : shape (2,) — the centre of mass from that point, body frame [m] (the floor's
        torque is taken about the centre of mass)
    bearing_force : shape (2,) — the air bearings' constant force, body frame [N]
    bearing_damping : their viscous coefficient c [N s/m] (force −c v)
    wheel_inertia : the plant's wheel inertia I_w [kg m²]
    wheel_speed_limit : its speed limit ω_max [rad/s]
    """

    mass: float
    directions: Array
    forces: Array
    floor: FloorMap
    pads: Array
    loads: Array
    lever: Array
    bearing_force: Array
    bearing_damping: float
    wheel_inertia: float
    wheel_speed_limit: float

    @classmethod
    def from_config(cls, cfg: Config, floor: FloorMap | None = None) -> EffortModel:
        """The truth plant of ``cfg`` (its ``plant:`` section and ``floor.contact``) on
        ``floor`` (default: the floor ``cfg.floor`` describes, loaded)."""
        if floor is None:
            floor = load_floor(cfg.floor)
        plant = cfg.plant.to_platform()
        forces = np.array(plant.forces, dtype=float)
        failed = [i for i in cfg.plant.failed_thrusters if 0 <= i < len(forces)]
        forces[failed] = 0.0
        com = np.array(getattr(plant, "com_offset", np.zeros(2)), dtype=float)
        bearing = getattr(cfg.plant, "air_bearing", None)
        return cls(
            mass=float(plant.mass),
            directions=np.array(plant.directions, dtype=float),
            forces=forces,
            floor=floor,
            pads=np.array(contact_points(plant, cfg.floor.contact), dtype=float) + com,
            loads=np.array(contact_loads(plant, cfg.floor.contact, plant.mass), dtype=float),
            lever=com,
            bearing_force=np.array(getattr(bearing, "force", (0.0, 0.0)), dtype=float),
            bearing_damping=float(getattr(bearing, "damping", 0.0)),
            wheel_inertia=float(plant.wheel_inertia),
            wheel_speed_limit=float(plant.wheel_speed_limit),
        )

    def floor_wrench(self, x: Array) -> Array:
        """The floor's force and torque on the platform at the states ``x``.

        ``x`` shape (k, ≥ 3): position [m] and heading [rad] of the truth's point. Each
        contact is pushed down the slope, ``−N_c ∇h(p_c)``. Returns shape (k, 3): the world
        force F_x, F_y [N] and the torque about the centre of mass [N m].
        """
        x = np.asarray(x, dtype=float).reshape(-1, x.shape[-1])
        out = np.zeros((len(x), 3))
        if self.floor.flat or len(x) == 0:
            return out
        c, s = np.cos(x[:, 2])[:, None], np.sin(x[:, 2])[:, None]
        px, py = self.pads[:, 0][None, :], self.pads[:, 1][None, :]
        wx = x[:, 0:1] + c * px - s * py  # (k, p) world positions of the contacts
        wy = x[:, 1:2] + s * px + c * py
        gx, gy = self.floor.gradient(wx, wy)
        fx = -self.loads[None, :] * np.asarray(gx)
        fy = -self.loads[None, :] * np.asarray(gy)
        lx, ly = px - self.lever[0], py - self.lever[1]  # contacts from the centre of mass
        rx, ry = c * lx - s * ly, s * lx + c * ly
        out[:, 0] = fx.sum(axis=1)
        out[:, 1] = fy.sum(axis=1)
        out[:, 2] = (rx * fy - ry * fx).sum(axis=1)
        return out

    def external_force(self, x: Array) -> Array:
        """The floor's and the bearings' world-frame force [N] at the states ``x``, shape
        (k, 7) → (k, 2)."""
        f = self.floor_wrench(x)[:, :2]
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        bx, by = self.bearing_force
        if bx or by:
            f[:, 0] += c * bx - s * by
            f[:, 1] += s * bx + c * by
        if self.bearing_damping:
            f -= self.bearing_damping * x[:, 3:5]
        return f


@dataclass(frozen=True)
class FloorLoad:
    """The floor's wrench and the wheel's momentum at each sample of a run (M samples), for
    the floor-and-wheel figure and the report's section.

    Attributes
    ----------
    t : shape (M,) — time [s]
    force : shape (M, 2) — the floor's world-frame force on the platform [N]
    torque : shape (M,) — the floor's torque about the centre of mass [N m]
    momentum : shape (M,) — the wheel's angular momentum I_w ω_w [N m s]
    momentum_limit : I_w ω_max [N m s]
    """

    t: Array
    force: Array
    torque: Array
    momentum: Array
    momentum_limit: float

    @classmethod
    def of_run(cls, model: EffortModel, t: Array, x: Array) -> FloorLoad:
        """The load along the samples: times ``t`` (M,) [s], truth states ``x`` (M, 7) (the
        floor at the truth's pose; a non-finite pose gives NaN)."""
        x = np.asarray(x, dtype=float).reshape(-1, 7)
        ok = np.all(np.isfinite(x[:, :3]), axis=1)
        wrench = np.full((len(x), 3), np.nan)
        if ok.any():
            wrench[ok] = model.floor_wrench(x[ok])
        return cls(np.asarray(t, dtype=float), wrench[:, :2], wrench[:, 2],
                   model.wheel_inertia * x[:, 6],
                   model.wheel_inertia * model.wheel_speed_limit)

    def every(self, k: int) -> FloorLoad:
        """Every k-th sample (as :func:`~flatfloor.analysis.figures.decimated` keeps them)."""
        if k <= 1:
            return self
        return FloorLoad(self.t[::k], self.force[::k], self.torque[::k], self.momentum[::k],
                         self.momentum_limit)


def certified_pairs(directions: Array) -> tuple[NDArray[np.intp], NDArray[np.intp], Array]:
    """The thruster pairs (i, j) that are optimal for every demand in their cone (see the
    module): their indices (P,), (P,) and the inverse of [d_i d_j] per pair, shape (P, 2, 2)."""
    d = np.asarray(directions, dtype=float)
    ii, jj, inv = [], [], []
    for i in range(len(d)):
        for j in range(i + 1, len(d)):
            m = np.column_stack((d[i], d[j]))  # [d_i d_j] (2, 2)
            det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
            if abs(det) < 1e-9:
                continue  # parallel: a pair of one direction is never a vertex
            y = np.linalg.solve(m.T, np.ones(2))  # y·d_i = y·d_j = 1
            if np.all(d @ y <= 1.0 + 1e-12):
                ii.append(i)
                jj.append(j)
                inv.append(np.linalg.inv(m))
    return (np.array(ii, dtype=np.intp), np.array(jj, dtype=np.intp),
            np.array(inv).reshape(-1, 2, 2))


def _least_thrust_by_pairs(directions: Array, forces: Array, demand: Array
                           ) -> tuple[Array, NDArray[np.bool_]]:
    """:func:`least_thrust` where a certified pair meets the demand within its bounds:
    the values (k,) and which rows were solved (k,). Thrusters of one direction are one
    (their thrusts added): at a cost of one per newton they are interchangeable."""
    merged: list[Array] = []
    capacity: list[float] = []
    for d, f in zip(np.asarray(directions, dtype=float), np.asarray(forces, dtype=float),
                    strict=True):
        for m, dm in enumerate(merged):
            if abs(d[0] * dm[1] - d[1] * dm[0]) < 1e-12 and d @ dm > 0:
                capacity[m] += f
                break
        else:
            merged.append(d)
            capacity.append(float(f))
    directions, forces = np.array(merged), np.array(capacity)
    ii, jj, inv = certified_pairs(directions)
    k = len(demand)
    if len(ii) == 0:
        return np.zeros(k), np.zeros(k, dtype=bool)
    coef = np.einsum("pab,kb->kpa", inv, demand)  # (k, P, 2): f_i, f_j of each pair
    fmax = np.stack((np.asarray(forces, dtype=float)[ii], np.asarray(forces, dtype=float)[jj]),
                    axis=1)  # (P, 2)
    tol = 1e-9 * (1.0 + np.abs(demand).max(axis=1))[:, None, None]
    ok = np.all((coef >= -tol) & (coef <= fmax[None] + tol), axis=2)  # (k, P)
    total = np.where(ok, np.clip(coef, 0.0, None).sum(axis=2), np.inf)
    best = total.min(axis=1) if total.shape[1] else np.full(k, np.inf)
    solved = np.isfinite(best)
    return np.where(solved, best, 0.0), solved


def least_thrust(directions: Array, forces: Array, demand: Array) -> Array:
    """The least total thrust [N] that gives each body-frame force of ``demand``.

    Parameters
    ----------
    directions : shape (n, 2) — unit thrust directions, body frame
    forces : shape (n,) — the thrusts f̄_i [N], bounds 0 ≤ f_i ≤ f̄_i
    demand : shape (k, 2) — body-frame forces [N]

    Returns
    -------
    ndarray, shape (k,) — ``min Σ_i f_i`` subject to ``D f = demand_j`` per row: by a
    certified pair of thrusters where one meets the demand, else by HiGHS on one
    block-diagonal LP (see the module); a demand out of reach gets the thrust of the closest
    force in reach (L1).
    """
    demand = np.asarray(demand, dtype=float).reshape(-1, 2)
    n = len(forces)
    out, solved = _least_thrust_by_pairs(directions, forces, demand)
    solved |= ~np.any(demand != 0.0, axis=1)  # a zero demand needs no thrust
    nz = np.flatnonzero(~solved)
    if len(nz) == 0:
        return out
    import scipy.sparse  # here: a run without a plan never pays for the import
    from scipy.optimize import linprog

    m = len(nz)
    nv = n + 4  # per block: f_0 … f_{n−1}, then slacks +x, −x, +y, −y
    block = np.zeros((2, nv))
    block[:, :n] = np.asarray(directions, dtype=float).T
    block[0, n:n + 2] = (1.0, -1.0)
    block[1, n + 2:n + 4] = (1.0, -1.0)
    rows, cols = np.nonzero(block)
    vals = block[rows, cols]
    b = np.arange(m)[:, None]
    a_eq = scipy.sparse.csr_matrix(
        (np.tile(vals, m), ((2 * b + rows).ravel(), (nv * b + cols).ravel())),
        shape=(2 * m, nv * m))
    cost = np.tile(np.concatenate((np.ones(n), np.full(4, SLACK_COST))), m)
    upper = np.tile(np.concatenate((np.asarray(forces, dtype=float), np.full(4, np.inf))), m)
    # dual simplex, no presolve (the blocks share nothing for it to find: it only costs time)
    res = linprog(cost, A_eq=a_eq, b_eq=demand[nz].ravel(),
                  bounds=np.column_stack((np.zeros(nv * m), upper)), method="highs-ds",
                  options={"presolve": False})
    if res.x is None:  # pragma: no cover - the elastic LP is always feasible and bounded
        raise RuntimeError(f"the least-thrust LP failed: {res.message}")
    out[nz] = np.clip(res.x.reshape(m, nv)[:, :n], 0.0, None).sum(axis=1)
    return out


class ImpulseBound:
    """``impulse_lower_bound_Ns`` accumulated block by block (see the module).

    The samples are taken in fixed chunks of ``chunk`` counted from the start of the run,
    whatever the blocks they arrive in, so the value is the same for a run fed block by block
    and for the same run rebuilt from its log.
    """

    def __init__(self, model: EffortModel, chunk: int) -> None:
        self.model = model
        self.chunk = chunk
        self._pending: list[Array] = []  # rows [t, x (7), x_ref (7)] not yet solved
        self._n_pending = 0
        self._prev: Array | None = None  # the row before the pending ones
        self._total = 0.0
        self._tail: float | None = None

    def add(self, t: Array, x: Array, x_ref: Array) -> None:
        """The next samples: times [s] (k,), truth states (k, 7), reference states (k, 7)."""
        if len(t) == 0:
            return
        self._pending.append(np.column_stack((t, x, x_ref)))
        self._n_pending += len(t)
        self._tail = None
        if self._n_pending > self.chunk:  # a chunk and the row after it
            rows = np.concatenate(self._pending)
            start = 0
            while len(rows) - start > self.chunk:
                part = rows[start:start + self.chunk + 1]
                self._total += self._impulse(part[:-1], self._prev, part[-1])
                self._prev = part[-2]
                start += self.chunk
            rows = rows[start:]
            self._pending = [rows]
            self._n_pending = len(rows)

    def value(self) -> float:
        """The lower bound so far [N s] (the samples not yet in a full chunk included)."""
        if self._tail is None:
            rows = np.concatenate(self._pending) if self._pending else np.zeros((0, 15))
            self._tail = self._impulse(rows, self._prev, None) if len(rows) else 0.0
        return self._total + self._tail

    def _impulse(self, rows: Array, prev: Array | None, nxt: Array | None) -> float:
        """Σ (t_{j+1} − t_j) · least thrust_j over ``rows`` (with their neighbours)."""
        ext = np.concatenate([r for r in (prev[None] if prev is not None else None, rows,
                                          nxt[None] if nxt is not None else None)
                              if r is not None])
        first = 1 if prev is not None else 0
        sel = slice(first, first + len(rows))
        t, x, ref = ext[:, 0], ext[:, 1:8], ext[:, 8:15]
        v = ref[:, 3:5]
        acc = np.full((len(ext), 2), np.nan)
        if len(ext) > 1:
            acc[1:-1] = (v[2:] - v[:-2]) / (t[2:] - t[:-2])[:, None]
            acc[0] = (v[1] - v[0]) / (t[1] - t[0])
            acc[-1] = (v[-1] - v[-2]) / (t[-1] - t[-2])
        dt = np.zeros(len(ext))
        dt[:-1] = np.diff(t)
        acc, x, dt = acc[sel], x[sel], dt[sel]
        ok = np.all(np.isfinite(acc), axis=1) & np.all(np.isfinite(x[:, :6]), axis=1) & (
            dt > 0.0)
        if not ok.any():
            return 0.0
        x, acc, dt = x[ok], acc[ok], dt[ok]
        world = self.model.mass * acc - self.model.external_force(x)
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        body = np.column_stack((c * world[:, 0] + s * world[:, 1],
                                -s * world[:, 0] + c * world[:, 1]))
        thrust = least_thrust(self.model.directions, self.model.forces, body)
        return float(np.sum(thrust * dt))


def impulse_ratio(impulse_Ns: float, lower_bound_Ns: float | None) -> float | None:
    """Delivered impulse over its lower bound (None without a positive bound)."""
    if lower_bound_Ns is None or not math.isfinite(lower_bound_Ns) or lower_bound_Ns <= 0.0:
        return None
    return float(impulse_Ns) / float(lower_bound_Ns)
