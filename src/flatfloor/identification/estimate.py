"""The platform and the floor, estimated from logs: least squares on the equations of motion.

The model is the plant's (:mod:`flatfloor.model.dynamics`, :mod:`flatfloor.sim.kernel`), in
the form a log can test:

- the centre of mass moves as ``p̈ = R(θ) Σ_i s_i(t) g(t) b_i + a_floor(p)``, with
  ``b_i = f_i d_i / m`` (each thruster's body-frame acceleration), ``s_i(t)`` its valve open
  (the commands delayed by ``δ_open`` on opening, ``δ_close`` on closing), ``g(t) = 1 −
  droop (n_open − 1)`` the regulator's droop, and ``a_floor`` the slope of a height map ``h``
  (a tensor B-spline) felt at each of the three air-bearing pads with its share of the
  weight, ``a_floor = −g Σ_k w_k ∇h(p_k)``;
- the motion capture sees the point ``p − R(θ) c`` (``c``: the centre of mass from the
  tracked point, body frame);
- the body turns as ``θ̈ = Σ_i s_i g a_i − k τ_m + k_v ω_w + k_c sgn(ω_w) + α_floor``
  (``a_i = f_i ℓ_i / I``, ``k = 1/I``; the wheel's friction reacts on the body), and the
  wheel as ``ω̇_w = (τ_m − c_v ω_w − c_c sgn ω_w) / I_w``, with ``τ_m`` the motor torque: its
  command, clipped, through a first-order lag ``T_m``; ``α_floor = −(m g / I) Σ_k w_k
  ℓ_k × ∇h(p_k)`` is the pads' torque (``ℓ_k`` a pad from the centre of mass, world frame;
  ``m / I`` the nominal's: the map's coefficients stay linear);

Integrated twice (once for the wheel) on a 1 ms grid, every term is a regressor of the
measured pose and wheel speed, linear in its coefficient; the unknown start of each window
(position and velocity, angle and rate, wheel speed) is projected out window by window, so
only the model's own error and the sensors' noise remain (no numerical differentiation).
The four nonlinear parameters (the two delays, the droop, the motor lag) are fitted around
that linear solve (variable projection, ``scipy.optimize.least_squares``); each channel is
weighted by its own residual RMS; the covariance of all parameters is that of the whitened
least-squares problem, and of the physical parameters (mass, inertia, forces, directions…)
by the delta method. Mass needs a known force: the wheel's torque gives the inertia, and the
thrusters' torques with their nominal positions (``platform.thrusters``, measured on the
platform) give their forces; a position is not identified beyond its lever arm.

A parameter the logs do not excite (its regressor vanishes once the windows' starts are
projected out, or its σ is more than half its value) is flagged and left out, not guessed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal
from numpy.typing import NDArray

from flatfloor.config import PlatformConfig
from flatfloor.identification.data import Recording
from flatfloor.identification.floor import FloorBasis, pad_accelerations
from flatfloor.model.platform import STANDARD_GRAVITY, Platform
from flatfloor.sim.floor import FloorMap

DT = 0.001
"""The integration grid [s] (the plant's physics step)."""
WINDOW_S = 12.0
"""Length of the windows whose start is unknown [s]."""
FLOOR_SUBSTEP = 10
"""The floor's regressors are integrated every this many grid steps (10 ms)."""
COULOMB_SMOOTHING = 0.01
"""Wheel speed over which the Coulomb friction ramps up (the plant's tanh) [rad/s]."""
NONLINEAR = ("valve_delay_open", "valve_delay_close", "droop", "wheel_motor_time_constant")
BOUNDS = ((0.0, 0.0, 0.0, 0.0), (0.2, 0.2, 0.2, 0.5))


@dataclass
class Setup:
    """The nominal platform the estimate starts from (``platform:`` of the configuration)."""

    n: int
    positions: NDArray[np.float64]  # (n, 2) nominal thruster positions, geometric centre [m]
    directions: NDArray[np.float64]  # (n, 2) nominal unit directions
    forces: NDArray[np.float64]  # (n,) nominal thrust [N]
    mass: float
    inertia: float
    wheel_inertia: float
    wheel_torque_limit: float
    wheel_speed_limit: float
    com_offset: NDArray[np.float64]  # (2,) nominal centre of mass, geometric centre [m]
    pads: NDArray[np.float64]  # (p, 2) floor contacts, body frame, geometric centre [m]
    pad_shares: NDArray[np.float64]  # (p,) each contact's share of the weight
    platform: Platform  # the nominal, whole

    def pad_shares_for(self, com_offset: NDArray[np.float64]) -> NDArray[np.float64]:
        """Each contact's share of the weight with the centre of mass at ``com_offset`` (2,)
        [m] from the geometric centre (the pads' statics; one contact carries it all)."""
        if len(self.pads) == 1:
            return self.pad_shares
        moved = dataclasses.replace(self.platform, com_offset=np.asarray(com_offset, float))
        return moved.pad_loads(1.0)

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> Setup:
        """The nominal platform of a configuration (as a dict); the floor is felt at the
        three air-bearing pads unless ``floor.contact`` says ``single`` (a simulation's
        point contact)."""
        platform = PlatformConfig(**(cfg.get("platform") or {}))
        p = platform.to_platform()
        if (cfg.get("floor") or {}).get("contact", "pads") == "single":
            pads, shares = np.zeros((1, 2)), np.ones(1)
        else:
            pads, shares = p.pad_positions(), p.pad_loads(1.0)
        return cls(p.n_thrusters, np.array(p.positions), np.array(p.directions),
                   np.array(p.forces), p.mass, p.inertia, p.wheel_inertia,
                   p.wheel_torque_limit, p.wheel_speed_limit, np.array(p.com_offset),
                   pads, shares, p)


def _grid_index(t: NDArray[np.float64], t_grid0: float) -> NDArray[np.int64]:
    return np.clip(np.round((t - t_grid0) / DT).astype(np.int64), 0, None)


def _held(t_grid: NDArray[np.float64], t_cmd: NDArray[np.float64], values: NDArray[Any],
          delay: float = 0.0, default: Any = 0.0) -> NDArray[Any]:
    """A command held from its stamp (plus ``delay``) to the next, sampled on the grid."""
    idx = np.searchsorted(t_cmd + delay, t_grid, side="right") - 1
    out = values[np.clip(idx, 0, None)]
    if np.ndim(values) > 1:
        out = out.copy()
        out[idx < 0] = default
    else:
        out = np.where(idx < 0, default, out)
    return out


def valve_open(t_grid: NDArray[np.float64], rec: Recording, d_open: float,
               d_close: float) -> NDArray[np.float64]:
    """(g, n) fraction of each grid step each valve is open: a valve commanded open at t
    opens at t + δ_open, commanded closed closes at t + δ_close."""
    n = rec.cmd_on.shape[1]
    out = np.zeros((len(t_grid), n))
    on = rec.cmd_on
    edges = np.vstack([np.zeros((1, n), bool), on]).astype(np.int8)
    change = np.diff(edges, axis=0)  # +1 opened, −1 closed at cmd_t
    for i in range(n):
        t_up = rec.cmd_t[change[:, i] > 0] + d_open
        t_dn = rec.cmd_t[change[:, i] < 0] + d_close
        if len(t_up) > len(t_dn):  # open at the end: open to the end of the grid
            t_dn = np.append(t_dn, t_grid[-1] + DT)
        for a, b in zip(t_up, t_dn, strict=True):
            if b <= a:
                continue
            # exact overlap of [a, b) with each step [t, t + DT)
            i0 = max(int(math.floor((a - t_grid[0]) / DT)), 0)
            i1 = min(int(math.ceil((b - t_grid[0]) / DT)), len(t_grid))
            if i1 <= i0:
                continue
            lo = t_grid[i0:i1]
            out[i0:i1, i] += np.clip(np.minimum(lo + DT, b) - np.maximum(lo, a), 0, DT) / DT
    return out


def motor_torque(t_grid: NDArray[np.float64], rec: Recording, setup: Setup,
                 w_grid: NDArray[np.float64], t_m: float) -> NDArray[np.float64]:
    """The wheel motor's torque on the grid: the command clipped to its limit (none that
    drives the wheel past its speed limit), through a first-order lag ``t_m`` [s]."""
    if len(rec.wheel_t) == 0:
        return np.zeros_like(t_grid)
    lim = setup.wheel_torque_limit
    cmd = np.clip(_held(t_grid + 0.5 * DT, rec.wheel_t, rec.wheel_tau), -lim, lim)
    sat = ((w_grid >= setup.wheel_speed_limit) & (cmd > 0)) | (
        (w_grid <= -setup.wheel_speed_limit) & (cmd < 0))
    cmd = np.where(sat, 0.0, cmd)
    if t_m <= 0:
        return cmd
    # the exact first-order lag of a command held over each step, averaged over the step
    a = math.exp(-DT / t_m)
    end, _ = scipy.signal.lfilter([1.0 - a], [1.0, -a], cmd, zi=[0.0])
    start = np.concatenate([[0.0], end[:-1]])
    return np.asarray(cmd + (start - cmd) * (t_m / DT) * (1.0 - a))


class Problem:
    """The regressors of one or more recordings, ready for :meth:`solve`."""

    def __init__(self, recordings: Sequence[Recording], setup: Setup, floor: FloorBasis | None,
                 window_s: float = WINDOW_S, known_floor: FloorMap | None = None) -> None:
        """``floor``: the height map's basis to learn (None: none); ``known_floor``: a floor
        known beforehand (measured, or learnt from other logs), whose push along the logged
        track is taken off the measurements instead of learnt."""
        self.recs = list(recordings)
        self.setup = setup
        self.floor = floor
        self.window_s = window_s
        self.known_floor = known_floor
        self._prior_rows: tuple[NDArray[np.float64], NDArray[np.int64]] | None = None
        self.parts = [self._prepare(r) for r in self.recs]

    # ------------------------------------------------------------------ fixed parts

    def _prepare(self, rec: Recording) -> dict[str, Any]:
        t_end = max(rec.pose_t[-1], rec.enc_t[-1] if len(rec.enc_t) else 0.0)
        t_grid = np.arange(rec.pose_t[0] - 0.5, t_end + DT, DT)
        th = np.interp(t_grid, rec.pose_t, rec.pose[:, 2])
        px = np.interp(t_grid, rec.pose_t, rec.pose[:, 0])
        py = np.interp(t_grid, rec.pose_t, rec.pose[:, 1])
        if len(rec.enc_t) >= 2:
            w = np.interp(t_grid, rec.enc_t, rec.enc_w)
        else:
            w = np.zeros_like(t_grid)
        k = _grid_index(rec.pose_t, t_grid[0])
        win = np.floor((rec.pose_t - rec.pose_t[0]) / self.window_s).astype(int)
        ke = _grid_index(rec.enc_t, t_grid[0]) if len(rec.enc_t) else np.zeros(0, int)
        wine = (np.floor((rec.enc_t - rec.pose_t[0]) / self.window_s).astype(int)
                if len(rec.enc_t) else np.zeros(0, int))
        part: dict[str, Any] = {
            "t": t_grid, "c": np.cos(th), "s": np.sin(th), "w": w, "k": k, "win": win,
            "ke": ke, "wine": wine, "rec": rec,
        }
        # the projections that remove each window's unknown start
        part["P2"] = _window_projector(rec.pose_t, win, degree=1)
        part["P1e"] = (_window_projector(rec.enc_t, wine, degree=0)
                       if len(rec.enc_t) else None)
        # fixed regressors: the floor, the centre of mass, the wheel's friction
        fixed_x: dict[str, NDArray[np.float64]] = {}
        fixed_y: dict[str, NDArray[np.float64]] = {}
        fixed_th: dict[str, NDArray[np.float64]] = {}
        cth, sth = np.cos(rec.pose[:, 2]), np.sin(rec.pose[:, 2])
        fixed_x["com_x"], fixed_y["com_x"] = -cth, -sth
        fixed_x["com_y"], fixed_y["com_y"] = sth, -cth
        sgn = np.tanh(w / COULOMB_SMOOTHING)
        fixed_th["k_visc"] = _double(w, k)
        fixed_th["k_coul"] = _double(sgn, k)
        sub = FLOOR_SUBSTEP  # on a 10 ms grid: the floor changes slowly along a track
        part["track"] = (px[::sub], py[::sub], th[::sub])
        su = self.setup
        if self.floor is not None:
            accels = self.floor.contact_regressors(*part["track"], su.pads, su.pad_shares,
                                                   su.com_offset, su.mass / su.inertia)
            for mat, target in zip(accels, (fixed_x, fixed_y, fixed_th), strict=True):
                at = _floor_motion(STANDARD_GRAVITY * mat, k)
                for j in range(mat.shape[1]):
                    target[f"h{j}"] = at[:, j]
        part["known"] = self._known_motion(part, k, su.com_offset, su.mass / su.inertia)
        part["fixed"] = (fixed_x, fixed_y, fixed_th)
        part["fixed_w"] = ({"w_visc": _single(-w, ke), "w_coul": _single(-sgn, ke)}
                           if len(ke) else {})
        return part

    def _known_motion(self, part: dict[str, Any], k: NDArray[np.int64],
                      com: NDArray[np.float64], mass_over_inertia: float
                      ) -> NDArray[np.float64] | None:
        """The known floor's push integrated twice along the recording's track, (x, y, θ)
        at its pose samples ``k``, shape (len(k), 3); None without a known floor."""
        if self.known_floor is None:
            return None
        accels = pad_accelerations(self.known_floor.gradient, *part["track"], self.setup.pads,
                                   self.setup.pad_shares_for(com), com, mass_over_inertia)
        return _floor_motion(STANDARD_GRAVITY * np.column_stack(accels), k)

    def refine_known_floor(self, com_offset: NDArray[np.float64], mass: float,
                           inertia: float) -> None:
        """The known floor's push again, with the pads' shares of the weight for this centre
        of mass (2,) [m] and this mass [kg] and inertia [kg m²] (the identified ones: the
        nominal's shares are off by a few per cent with a centre of mass 2 cm away, which
        long windows add up)."""
        for part in self.parts:
            part["known"] = self._known_motion(part, part["k"], np.asarray(com_offset, float),
                                               mass / inertia)
            part.pop("fixed_projected", None)  # the projected measurements change

    # ------------------------------------------------------------------ the system

    def columns(self, nl: NDArray[np.float64]) -> tuple[list[str], NDArray[np.float64],
                                                         NDArray[np.float64], list[slice]]:
        """(parameter names, A, y, channel slices): the whitening is applied by
        :meth:`solve`; ``nl`` the nonlinear parameters (:data:`NONLINEAR`)."""
        d_open, d_close, droop, t_m = (float(v) for v in nl)
        names = self.names()
        blocks_a: list[NDArray[np.float64]] = []
        blocks_y: list[NDArray[np.float64]] = []
        slices: list[slice] = []
        row = 0
        for part in self.parts:
            rec: Recording = part["rec"]
            t = part["t"]
            s_open = valve_open(t, rec, d_open, d_close)
            n_open = s_open.sum(axis=1)
            g = np.where(n_open > 0, 1.0 - droop * np.maximum(n_open - 1.0, 0.0), 0.0)
            sg = s_open * g[:, None]
            k = part["k"]
            c, s = part["c"], part["s"]
            cols_x: dict[str, NDArray[np.float64]] = {}
            cols_y: dict[str, NDArray[np.float64]] = {}
            cols_th: dict[str, NDArray[np.float64]] = {}
            for i in range(self.setup.n):
                cols_x[f"bx{i}"] = _double(sg[:, i] * c, k)
                cols_y[f"bx{i}"] = _double(sg[:, i] * s, k)
                cols_x[f"by{i}"] = _double(-sg[:, i] * s, k)
                cols_y[f"by{i}"] = _double(sg[:, i] * c, k)
                cols_th[f"a{i}"] = _double(sg[:, i], k)
            tau = motor_torque(t, rec, self.setup, part["w"], t_m)
            cols_th["k_inv_i"] = _double(-tau, k)
            cols_w: dict[str, NDArray[np.float64]] = {}
            if len(part["ke"]):
                cols_w["inv_iw"] = _single(tau, part["ke"])
            channels = [("x", cols_x, rec.pose[:, 0], part["P2"]),
                        ("y", cols_y, rec.pose[:, 1], part["P2"]),
                        ("theta", cols_th, rec.pose[:, 2], part["P2"])]
            if part["P1e"] is not None:
                channels.append(("wheel", cols_w, rec.enc_w, part["P1e"]))
            fixed = self._fixed_projected(part, names)
            for chan, cols, y, project in channels:
                # the columns that do not depend on nl are projected once (the floor's many)
                a = fixed[chan].copy()
                idx = [j for j, nm in enumerate(names) if nm in cols]
                a[:, idx] += project(np.column_stack([cols[names[j]] for j in idx]))
                blocks_a.append(a)
                blocks_y.append(part["y_projected"][chan])
                slices.append(slice(row, row + len(y)))
                row += len(y)
                self._chan_names.append(chan)
        return names, np.vstack(blocks_a), np.concatenate(blocks_y), slices

    def _fixed_projected(self, part: dict[str, Any], names: list[str]
                         ) -> dict[str, NDArray[np.float64]]:
        """Each channel's columns that do not depend on the nonlinear parameters (the floor,
        the centre of mass, the wheel's friction), windows' starts projected out, and its
        projected measurements (``part["y_projected"]``): computed once per recording."""
        if "fixed_projected" not in part:
            rec: Recording = part["rec"]
            fx, fy, fth = part["fixed"]
            chans = [("x", fx, len(rec.pose), part["P2"], rec.pose[:, 0]),
                     ("y", fy, len(rec.pose), part["P2"], rec.pose[:, 1]),
                     ("theta", fth, len(rec.pose), part["P2"], rec.pose[:, 2])]
            if part["P1e"] is not None:
                chans.append(("wheel", part["fixed_w"], len(rec.enc_w), part["P1e"],
                              rec.enc_w))
            known = part["known"]
            if known is not None:  # the known floor's push, off the pose
                chans = [(c, cols, rows, project, y - known[:, j] if j < 3 else y)
                         for j, (c, cols, rows, project, y) in enumerate(chans)]
            out, ys = {}, {}
            for chan, cols, rows, project, y in chans:
                a = np.zeros((rows, len(names)))
                for j, nm in enumerate(names):
                    if nm in cols:
                        a[:, j] = cols[nm]
                out[chan] = project(a)
                ys[chan] = project(y[:, None])[:, 0]
            part["fixed_projected"], part["y_projected"] = out, ys
        return part["fixed_projected"]

    def names(self) -> list[str]:
        n = self.setup.n
        out = [f"bx{i}" for i in range(n)] + [f"by{i}" for i in range(n)]
        out += [f"a{i}" for i in range(n)]
        out += ["com_x", "com_y", "k_inv_i", "k_visc", "k_coul", "inv_iw", "w_visc", "w_coul"]
        if self.floor is not None:
            out += [f"h{j}" for j in range(self.floor.size)]
        return out

    _chan_names: list[str]

    def solve_linear(self, nl: NDArray[np.float64], sigmas: dict[str, float]
                     ) -> dict[str, Any]:
        """The linear least-squares solution at ``nl`` with the channels weighted by
        ``sigmas``: estimates, whitened residuals, the system."""
        self._chan_names = []
        names, a, y, slices = self.columns(nl)
        wts = np.empty(len(y))
        for chan, sl in zip(self._chan_names, slices, strict=True):
            wts[sl] = 1.0 / sigmas[chan]
        aw = a * wts[:, None]
        yw = y * wts
        # columns with no energy are not excited: left out of the solve
        energy = np.sqrt((aw**2).sum(axis=0))
        scale = np.where(energy > 0, energy, 1.0)
        excited = energy > 1e-9 * max(float(energy.max()), 1e-300)
        an = aw[:, excited] / scale[excited]
        prior = self._floor_prior(names, excited, scale)
        if prior is not None:
            an = np.vstack([an, prior])
            yn = np.concatenate([yw, np.zeros(prior.shape[0])])
        else:
            yn = yw
        # R of [A | y] (Householder, Q never formed: half the work of the reduced QR); its
        # last column holds Qᵀ y
        p = an.shape[1]
        r_aug = np.linalg.qr(np.column_stack([an, yn]), mode="r")
        r = r_aug[:p, :p]
        xn = scipy.linalg.solve_triangular(r, r_aug[:p, p])
        x = np.zeros(len(names))
        x[excited] = xn / scale[excited]
        resid = yw - aw @ x
        return {"names": names, "x": x, "aw": aw, "resid": resid, "excited": excited,
                "r": r, "scale": scale, "slices": slices, "chans": list(self._chan_names),
                "y": y, "a": a}

    def predicted(self, nl: NDArray[np.float64], sigmas: dict[str, float],
                  x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The whitened prediction ``A(nl) x`` (the Jacobian's nonlinear columns)."""
        self._chan_names = []
        _, a, y, slices = self.columns(nl)
        wts = np.empty(len(y))
        for chan, sl in zip(self._chan_names, slices, strict=True):
            wts[sl] = 1.0 / sigmas[chan]
        return (a @ x) * wts

    def _floor_prior(self, names: list[str], excited: NDArray[np.bool_],
                     scale: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Rows of a smoothness prior on the height map's coefficients (second differences,
        and a weak pull to zero for the null space), in the scaled columns."""
        if self.floor is None:
            return None
        if self._prior_rows is None:  # unscaled, every column: built once
            idx = [j for j, nm in enumerate(names) if nm.startswith("h")]
            lam = 1.0 / (self.floor.spacing**2 * self.floor.curvature)
            d = self.floor.smoothness()  # (m, size): second differences of the coefficients
            rows = np.zeros((d.shape[0] + len(idx), len(names)))
            rows[: d.shape[0], idx] = lam * d
            # the absolute height (and unseen cells) pulled weakly to zero
            rows[d.shape[0] + np.arange(len(idx)), idx] = 1e-3 * lam
            self._prior_rows = (rows, np.array(idx))
        rows, idx = self._prior_rows
        keep = np.concatenate([np.ones(rows.shape[0] - len(idx), bool), excited[idx]])
        return rows[keep][:, excited] / scale[excited]


def _floor_motion(acc: NDArray[np.float64], k: NDArray[np.int64]) -> NDArray[np.float64]:
    """Accelerations ``acc`` (g_s, m) on the floor's grid (every :data:`FLOOR_SUBSTEP` steps
    of the 1 ms grid, held over each step) integrated twice, at the 1 ms grid points ``k``
    (linear between the floor grid's points): (len(k), m)."""
    kf = k / FLOOR_SUBSTEP
    h = FLOOR_SUBSTEP * DT
    n_sub = len(acc)  # the integrated columns have n_sub + 1 rows
    lo = np.clip(np.floor(kf).astype(int), 0, n_sub)
    hi = np.clip(lo + 1, 0, n_sub)
    f = (kf - lo)[:, None]
    v = np.vstack([np.zeros((1, acc.shape[1])), np.cumsum(acc, axis=0)]) * h
    c2 = np.vstack([np.zeros((1, acc.shape[1])), np.cumsum(
        v[:-1] * h + acc * (0.5 * h * h), axis=0)])
    return c2[lo] * (1 - f) + c2[hi] * f


def _window_projector(t: NDArray[np.float64], win: NDArray[np.int64], degree: int) -> Any:
    """A function removing, window by window, the least-squares polynomial of ``degree`` in
    t from the columns of an array (the unknown start of each window)."""
    groups = [np.flatnonzero(win == w) for w in np.unique(win)]
    bases = []
    for g in groups:
        tt = t[g] - t[g][0]
        v = np.vander(tt, degree + 1, increasing=True)
        q, _ = np.linalg.qr(v)
        bases.append((g, q))

    def project(a: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.array(a, dtype=float, copy=True)
        for g, q in bases:
            blk = out[g]
            out[g] = blk - q @ (q.T @ blk)
        return out

    return project


def _integrals(r: NDArray[np.float64], dt: float = DT
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(∫ r, ∫∫ r) at the grid's points t_0 … t_g of ``r`` held over each step [t_k, t_k+1)
    (exact for a piecewise-constant r), each (g + 1,)."""
    v = np.concatenate([[0.0], np.cumsum(r)]) * dt
    p = np.concatenate([[0.0], np.cumsum(v[:-1] * dt + r * (0.5 * dt * dt))])
    return v, p


def _double(r: NDArray[np.float64], k: NDArray[np.int64]) -> NDArray[np.float64]:
    """∫∫ r at the grid points k (the start's constant and slope are projected out)."""
    return _integrals(r)[1][k]


def _single(r: NDArray[np.float64], k: NDArray[np.int64]) -> NDArray[np.float64]:
    """∫ r at the grid points k."""
    return _integrals(r)[0][k]


# ----------------------------------------------------------------------------- the fit


@dataclass
class Fit:
    """The estimate: the model's coefficients with their covariance, the nonlinear
    parameters, each channel's noise."""

    names: list[str]
    x: NDArray[np.float64]
    cov: NDArray[np.float64]
    excited: NDArray[np.bool_]
    nonlinear: NDArray[np.float64]
    nonlinear_excited: NDArray[np.bool_]
    sigmas: dict[str, float]
    rms: dict[str, float]
    samples: dict[str, int]
    problem: Problem
    solution: dict[str, Any]

    def value(self, name: str) -> float:
        return float(self.x[self.names.index(name)])


SIGMA0 = {"x": 0.005, "y": 0.005, "theta": math.radians(0.5), "wheel": 0.1}
"""First guess of each channel's noise (the simulator's defaults); then its residual RMS."""


def fit(problem: Problem, nl0: Sequence[float] = (0.01, 0.01, 0.01, 0.02),
        iterations: int = 3) -> Fit:
    """Fit the model: the nonlinear parameters by variable projection, the channels'
    weights from their residuals, then the joint covariance. With a known floor its push is
    then recomputed with the identified centre of mass, mass and inertia
    (:meth:`Problem.refine_known_floor`) and the fit repeated from there."""
    result = _fit(problem, nl0, iterations)
    if problem.known_floor is None:
        return result
    est = physical(result)
    su = problem.setup

    def value(name: str, nominal: float) -> float:
        e = est.get(name)
        return float(e.value) if e is not None and e.value is not None else nominal

    com = np.array([value("com_offset_x", float(su.com_offset[0])),
                    value("com_offset_y", float(su.com_offset[1]))])
    problem.refine_known_floor(com, value("mass", su.mass), value("inertia", su.inertia))
    return _fit(problem, result.nonlinear, iterations)


def _fit(problem: Problem, nl0: Sequence[float], iterations: int) -> Fit:
    """One fit of :func:`fit` about the problem's current known floor."""
    sigmas = dict(SIGMA0)
    nl = np.array(nl0, dtype=float)
    lo, hi = np.array(BOUNDS[0]), np.array(BOUNDS[1])
    for _ in range(iterations):
        res = scipy.optimize.least_squares(
            lambda v, sg=sigmas: problem.solve_linear(v, sg)["resid"], nl, bounds=(lo, hi),
            diff_step=1e-3, x_scale=np.array([0.01, 0.01, 0.01, 0.02]), max_nfev=60)
        nl = res.x
        sol = problem.solve_linear(nl, sigmas)
        new = {}
        for chan in set(sol["chans"]):
            rows = _channel_rows(sol, chan)
            # residual RMS in the channel's own units, with the windows' starts taken out
            raw = sol["resid"][rows] * sigmas[chan]
            dof_frac = 1.0 - _nuisance_fraction(problem, chan)
            new[chan] = float(np.sqrt(np.mean(raw**2) / max(dof_frac, 0.1)))
        sigmas = {**sigmas, **new}
    sol = problem.solve_linear(nl, sigmas)
    cov, nl_ok = _covariance(problem, nl, sigmas, sol)
    rms = {}
    samples = {}
    for chan in set(sol["chans"]):
        rows = _channel_rows(sol, chan)
        rms[chan] = float(np.sqrt(np.mean((sol["resid"][rows] * sigmas[chan]) ** 2)))
        samples[chan] = len(rows)
    return Fit(sol["names"], sol["x"], cov, sol["excited"], nl, nl_ok, sigmas, rms, samples,
               problem, sol)


def _channel_rows(sol: dict[str, Any], chan: str) -> NDArray[np.int64]:
    """The rows of a solution's system that belong to the channel ``chan``."""
    return np.concatenate([np.arange(sl.start, sl.stop) for c, sl in
                           zip(sol["chans"], sol["slices"], strict=True) if c == chan])


def _nuisance_fraction(problem: Problem, chan: str) -> float:
    """The fraction of a channel's samples spent on its windows' unknown starts."""
    n = k = 0
    for part in problem.parts:
        if chan == "wheel":
            w = part["wine"]
            per = 1
        else:
            w = part["win"]
            per = 2
        n += len(w)
        k += per * len(np.unique(w))
    return k / max(n, 1)


def _covariance(problem: Problem, nl: NDArray[np.float64], sigmas: dict[str, float],
                sol: dict[str, Any]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The covariance of (linear coefficients, nonlinear parameters) from the whitened
    Jacobian (the nonlinear columns by central differences, the linear ones held)."""
    aw = sol["aw"]
    x = sol["x"]
    cols = [aw[:, j] for j in range(aw.shape[1])]
    nl_ok = np.zeros(len(nl), bool)
    steps = np.array([1e-3, 1e-3, 2e-3, 2e-3])
    for i in range(len(nl)):
        hi, lo = nl.copy(), nl.copy()
        hi[i] = min(nl[i] + steps[i], BOUNDS[1][i])
        lo[i] = max(nl[i] - steps[i], BOUNDS[0][i])
        fh = problem.predicted(hi, sigmas, x)
        fl = problem.predicted(lo, sigmas, x)
        col = (fh - fl) / (hi[i] - lo[i])
        cols.append(col)
        nl_ok[i] = float(np.linalg.norm(col)) > 1e-9
    j = np.column_stack(cols)
    keep = np.concatenate([sol["excited"], nl_ok])
    jk = j[:, keep]
    scale = np.sqrt((jk**2).sum(axis=0))
    scale[scale == 0] = 1.0
    jn = jk / scale
    prior = problem._floor_prior(sol["names"], sol["excited"], sol["scale"])
    if prior is not None:
        pad = np.zeros((prior.shape[0], jn.shape[1]))
        # the prior's rows in the scaled columns of jn (the linear part comes first)
        lin = np.flatnonzero(sol["excited"])
        pad[:, :len(lin)] = prior * sol["scale"][lin] / scale[:len(lin)]
        jn = np.vstack([jn, pad])
    r = np.linalg.qr(jn, mode="r")
    rinv = scipy.linalg.solve_triangular(r, np.eye(r.shape[0]))
    cn = rinv @ rinv.T
    c = cn / np.outer(scale, scale)
    full = np.full((len(keep), len(keep)), np.nan)
    idx = np.flatnonzero(keep)
    full[np.ix_(idx, idx)] = c
    return full, nl_ok



# ----------------------------------------------------------------------------- physical


@dataclass
class Estimate:
    """One physical parameter: its value and 1σ (None: not excited, flagged)."""

    value: float | None
    sigma: float | None
    unit: str
    nominal: float | None = None
    note: str = ""

    @property
    def excited(self) -> bool:
        return self.value is not None


RELATIVE_SIGMA_LIMIT = 0.5
"""A magnitude (mass, inertia, a force) whose σ exceeds this fraction of its value is
reported as not excited."""
ANGLE_SIGMA_LIMIT = math.radians(20.0)
"""A thruster direction whose σ exceeds this is reported as not excited [rad]."""


def _physical_vector(fit: Fit, v: NDArray[np.float64]) -> dict[str, float]:
    """The physical parameters as functions of the fit's coefficients ``v`` (linear, then
    nonlinear): what the delta method differentiates."""
    setup = fit.problem.setup
    names = fit.names
    lin = v[: len(names)]
    nl = v[len(names):]
    get = dict(zip(names, lin, strict=True))
    out: dict[str, float] = {}
    k = get["k_inv_i"]
    inertia = 1.0 / k if k else math.nan
    out["inertia"] = inertia
    com = np.array([get["com_x"], get["com_y"]])
    out["com_offset_x"], out["com_offset_y"] = float(com[0]), float(com[1])
    masses, weights = [], []
    for i in range(setup.n):
        b = np.array([get[f"bx{i}"], get[f"by{i}"]])
        nb = float(np.hypot(*b))
        d = b / nb if nb else setup.directions[i]
        arm = setup.positions[i] - com
        lever = float(arm[0] * d[1] - arm[1] * d[0])
        f_i = get[f"a{i}"] * inertia / lever if lever else math.nan
        out[f"thruster{i}_accel"] = nb
        out[f"thruster{i}_angle"] = math.atan2(d[1], d[0])
        out[f"thruster{i}_torque"] = f_i * lever
        masses.append(f_i / nb if nb else math.nan)
        weights.append(nb * abs(lever))  # the better determined, the more its pull
    m = np.array(masses)
    w = np.array(weights)
    ok = np.isfinite(m)
    mass = float(np.sum(w[ok] * m[ok]) / np.sum(w[ok])) if ok.any() else math.nan
    out["mass"] = mass
    for i in range(setup.n):
        out[f"thruster{i}_force"] = mass * out[f"thruster{i}_accel"]
    iw = 1.0 / get["inv_iw"] if get["inv_iw"] else math.nan
    out["wheel_inertia"] = iw
    out["wheel_friction_viscous"] = get["w_visc"] * iw
    out["wheel_friction_coulomb"] = get["w_coul"] * iw
    for name, val in zip(NONLINEAR, nl, strict=True):
        out[name] = float(val)
    return out


def physical(fit: Fit) -> dict[str, Estimate]:
    """The physical parameters with their 1σ (the delta method on the fit's covariance);
    a parameter that the logs do not excite is flagged (value None)."""
    v0 = np.concatenate([fit.x, fit.nonlinear])
    cov = fit.cov
    ok = np.concatenate([fit.excited, fit.nonlinear_excited])
    base = _physical_vector(fit, v0)
    keys = list(base)
    jac = np.zeros((len(keys), len(v0)))
    for j in np.flatnonzero(ok):
        if j >= len(fit.names) or not fit.names[j].startswith("h"):
            h = 1e-6 * max(abs(v0[j]), 1e-6)
            vp = v0.copy()
            vp[j] += h
            plus = _physical_vector(fit, vp)
            jac[:, j] = [(plus[k] - base[k]) / h for k in keys]
    c = np.where(np.isnan(cov), 0.0, cov)
    var = np.einsum("ij,jk,ik->i", jac, c, jac)
    setup = fit.problem.setup
    names = fit.names
    excited = dict(zip(names, fit.excited, strict=True))

    def depends(k: str) -> list[str]:
        """The coefficients a physical parameter is made of (its excitation)."""
        if k.startswith("thruster"):
            i = int(k[len("thruster"):].split("_")[0])
            return [f"bx{i}", f"by{i}", f"a{i}", "k_inv_i"]
        return {"inertia": ["k_inv_i"], "mass": ["k_inv_i"], "com_offset_x": ["com_x"],
                "com_offset_y": ["com_y"], "wheel_inertia": ["inv_iw"],
                "wheel_friction_viscous": ["inv_iw", "w_visc"],
                "wheel_friction_coulomb": ["inv_iw", "w_coul"]}.get(k, [])

    used = {k: [d for d in depends(k) if not excited.get(d, True)] for k in keys}
    nominal: dict[str, float] = {"mass": setup.mass, "inertia": setup.inertia,
                                 "wheel_inertia": setup.wheel_inertia,
                                 "com_offset_x": 0.0, "com_offset_y": 0.0}
    for i in range(setup.n):
        nominal[f"thruster{i}_force"] = float(setup.forces[i])
        nominal[f"thruster{i}_angle"] = math.atan2(setup.directions[i, 1],
                                                   setup.directions[i, 0])
    units = {"mass": "kg", "inertia": "kg m^2", "wheel_inertia": "kg m^2",
             "com_offset_x": "m", "com_offset_y": "m", "wheel_friction_viscous": "N m s/rad",
             "wheel_friction_coulomb": "N m", "valve_delay_open": "s",
             "valve_delay_close": "s", "droop": "-", "wheel_motor_time_constant": "s"}
    out: dict[str, Estimate] = {}
    for i, k in enumerate(keys):
        unit = units.get(k, "N" if k.endswith("_force") else "rad" if k.endswith("_angle")
                         else "m/s^2" if k.endswith("_accel") else "N m")
        val, sig = base[k], math.sqrt(max(var[i], 0.0))
        flagged = (not math.isfinite(val) or bool(used[k])
                   or (k in NONLINEAR and not fit.nonlinear_excited[NONLINEAR.index(k)]))
        if not flagged and k.endswith("_angle"):
            flagged = sig > ANGLE_SIGMA_LIMIT
        elif not flagged and k in ("mass", "inertia", "wheel_inertia") or k.endswith(
                ("_force", "_accel")):
            flagged = flagged or sig > RELATIVE_SIGMA_LIMIT * abs(val)
        note = ""
        if flagged:
            why = used[k] or ["its σ is too large for a value"]
            note = "not excited by the logs: " + ", ".join(why)
            out[k] = Estimate(None, None, unit, nominal.get(k), note)
        else:
            out[k] = Estimate(float(val), float(sig), unit, nominal.get(k))
    return out
