"""A planned trajectory: knots plus evaluation at any time.

Between knots the state is the cubic Hermite interpolant of the knot states and their
derivatives (the polynomial Hermite–Simpson collocation assumes: its midpoint
``x_{k+½} = (x_k + x_{k+1})/2 + Δt/8 (f_k − f_{k+1})`` is this cubic at the half step) and the
input is a first-order hold (linear between knots), as in docs/design.md §4.

State ``x = [x, y, θ, ẋ, ẏ, θ̇, ω_w]`` in [m, m, rad, m/s, m/s, rad/s, rad/s]; the heading is
continuous (never wrapped), so a full lap ends near θ₀ + 2π.

Outside ``[t0, tf]`` the trajectory is *held*: :meth:`Trajectory.state` returns the end knot's
state, :meth:`Trajectory.input` the end knot's input and :meth:`Trajectory.derivative` zero
(the derivative of the held, constant state). A tracker that keeps following the plan after its
end therefore regulates to the final state. For a rest-to-rest plan this is exact; after a plan
that ends moving, the held reference is not a solution of the dynamics (it keeps the end
velocity in the state while the position stops) — plan a final rest segment if that matters.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor.atomic import atomic_write
from flatfloor.model.dynamics import state_derivative

if TYPE_CHECKING:
    from flatfloor.model.platform import Platform

Array = NDArray[np.float64]

_NX = 7


class Trajectory:
    """Knots plus evaluation: cubic Hermite state, first-order-hold input.

    Parameters
    ----------
    t : array_like, shape (N,) — knot times, strictly increasing [s]
    x : array_like, shape (N, 7) — knot states
    u : array_like, shape (N, nu) — knot inputs [N m, N …]
    dx : array_like, shape (N, 7) — ẋ at the knots (the dynamics evaluated at (x_k, u_k))

    The arrays are copied and made read-only.
    """

    t: Array
    x: Array
    u: Array
    dx: Array

    def __init__(self, t: ArrayLike, x: ArrayLike, u: ArrayLike, dx: ArrayLike) -> None:
        ta = np.array(t, dtype=float).reshape(-1)
        xa = np.array(x, dtype=float)
        ua = np.array(u, dtype=float)
        dxa = np.array(dx, dtype=float)
        n = ta.size
        if n < 2:
            raise ValueError(f"a trajectory needs at least 2 knots, got {n}")
        if xa.shape != (n, _NX) or dxa.shape != (n, _NX):
            raise ValueError(
                f"x and dx must have shape ({n}, {_NX}), got {xa.shape} and {dxa.shape}"
            )
        if ua.ndim != 2 or ua.shape[0] != n:
            raise ValueError(f"u must have shape ({n}, nu), got {ua.shape}")
        if not np.all(np.diff(ta) > 0):
            raise ValueError("knot times must be strictly increasing")
        for a in (ta, xa, ua, dxa):
            if not np.all(np.isfinite(a)):
                raise ValueError("trajectory knots must be finite")
            a.setflags(write=False)
        self.t, self.x, self.u, self.dx = ta, xa, ua, dxa

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_knots(
        cls, t: ArrayLike, x: ArrayLike, u: ArrayLike, platform: Platform
    ) -> Trajectory:
        """A trajectory whose knot derivatives come from the flat-floor dynamics.

        Parameters
        ----------
        t : shape (N,) [s]; x : shape (N, 7); u : shape (N, nu)
        platform : the model whose :func:`flatfloor.model.dynamics.xdot` gives ``dx``
        """
        xa = np.asarray(x, dtype=float)
        ua = np.asarray(u, dtype=float)
        if xa.ndim != 2 or ua.ndim != 2 or ua.shape[1] != platform.nu:
            raise ValueError(
                f"x must be (N, 7) and u (N, {platform.nu}), got {xa.shape} and {ua.shape}"
            )
        # the one definition of the dynamics, evaluated on all knots at once (it is
        # element-wise arithmetic, so rows of knots work as well as scalars)
        xt, ut = xa.T, ua.T
        z = np.zeros(xa.shape[0])
        cols = state_derivative(
            xt, ut, np.sin(xt[2]), np.cos(xt[2]), platform.mass, platform.inertia,
            platform.wheel_inertia, platform.wrench_matrix, z, z, z, z,
        )
        dx = np.column_stack([np.broadcast_to(c, z.shape) for c in cols])
        return cls(t, xa, ua, dx)

    # ------------------------------------------------------------------ properties

    @property
    def t0(self) -> float:
        """Start time [s]."""
        return float(self.t[0])

    @property
    def tf(self) -> float:
        """End time [s]."""
        return float(self.t[-1])

    @property
    def duration(self) -> float:
        """tf − t0 [s]."""
        return self.tf - self.t0

    @property
    def n_knots(self) -> int:
        return int(self.t.size)

    @property
    def nu(self) -> int:
        """Input size."""
        return int(self.u.shape[1])

    def __len__(self) -> int:
        return self.n_knots

    def __repr__(self) -> str:
        return (
            f"Trajectory(N={self.n_knots}, t0={self.t0:g} s, tf={self.tf:g} s, nu={self.nu})"
        )

    # ------------------------------------------------------------------ evaluation

    def _locate(self, t: ArrayLike) -> tuple[Array, NDArray[np.intp], Array, Array, bool]:
        """(clamped times, interval index k, local s in [0, 1], interval length h, scalar?)."""
        ta = np.asarray(t, dtype=float)
        scalar = ta.ndim == 0
        tt = np.atleast_1d(ta).reshape(-1)
        if not np.all(np.isfinite(tt)):
            raise ValueError("evaluation times must be finite")
        tc = np.clip(tt, self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, self.t.size - 2)
        h = self.t[k + 1] - self.t[k]
        s = (tc - self.t[k]) / h
        return tt, k, s, h, scalar

    def state(self, t: ArrayLike) -> Array:
        """State at time(s) t: shape (7,) for a scalar t, (M, 7) for an array of M times.

        Cubic Hermite through (x_k, dx_k) and (x_{k+1}, dx_{k+1}); clamped to the end knots
        outside [t0, tf]. The heading is not wrapped.
        """
        _, k, s, h, scalar = self._locate(t)
        s2 = s * s
        s3 = s2 * s
        h00 = 2 * s3 - 3 * s2 + 1
        h10 = s3 - 2 * s2 + s
        h01 = -2 * s3 + 3 * s2
        h11 = s3 - s2
        out = (
            h00[:, None] * self.x[k]
            + (h10 * h)[:, None] * self.dx[k]
            + h01[:, None] * self.x[k + 1]
            + (h11 * h)[:, None] * self.dx[k + 1]
        )
        return out[0] if scalar else out

    def derivative(self, t: ArrayLike) -> Array:
        """Time derivative of :meth:`state` at t, same shape as ``state(t)``.

        The exact derivative of the Hermite cubic (so it equals ``dx`` at the knots); zero
        outside [t0, tf], where the state is held.
        """
        tt, k, s, h, scalar = self._locate(t)
        s2 = s * s
        d00 = (6 * s2 - 6 * s) / h
        d10 = 3 * s2 - 4 * s + 1
        d01 = (-6 * s2 + 6 * s) / h
        d11 = 3 * s2 - 2 * s
        out = (
            d00[:, None] * self.x[k]
            + d10[:, None] * self.dx[k]
            + d01[:, None] * self.x[k + 1]
            + d11[:, None] * self.dx[k + 1]
        )
        outside = (tt < self.t[0]) | (tt > self.t[-1])
        out[outside] = 0.0
        return out[0] if scalar else out

    def input(self, t: ArrayLike) -> Array:
        """Input at time(s) t by first-order hold: shape (nu,) or (M, nu).

        Linear between knots; the end knot's input outside [t0, tf].
        """
        _, k, s, _, scalar = self._locate(t)
        out = (1.0 - s)[:, None] * self.u[k] + s[:, None] * self.u[k + 1]
        return out[0] if scalar else out

    # ------------------------------------------------------------------ JSON

    def to_json(self, meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The trajectory as plain JSON data (docs/design.md §7).

        Keys ``t`` (N), ``x`` (N×7), ``u`` (N×nu), ``dx`` (N×7), then the entries of ``meta``
        (the planner adds ``cost``, ``solve_time_s``, ``iterations``, ``status``). Floats are
        written with ``repr`` precision, so a save/load round trip is exact.
        """
        out: dict[str, Any] = {
            "t": self.t.tolist(),
            "x": self.x.tolist(),
            "u": self.u.tolist(),
            "dx": self.dx.tolist(),
        }
        if meta:
            for key, value in meta.items():
                if key in out:
                    raise ValueError(f"meta key {key!r} clashes with a trajectory key")
                out[key] = value
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any], platform: Platform | None = None) -> Trajectory:
        """Inverse of :meth:`to_json`; extra keys are ignored.

        A file without ``dx`` needs ``platform`` to recompute it from the dynamics.
        """
        try:
            t, x, u = data["t"], data["x"], data["u"]
        except KeyError as e:
            raise ValueError(f"trajectory JSON has no {e.args[0]!r} key") from None
        if "dx" in data:
            return cls(t, x, u, data["dx"])
        if platform is None:
            raise ValueError("trajectory JSON has no 'dx' key; pass the platform to compute it")
        return cls.from_knots(t, x, u, platform)

    def save(self, path: str | os.PathLike[str], meta: Mapping[str, Any] | None = None) -> None:
        """Write :meth:`to_json` to ``path`` atomically (temporary file, then rename)."""
        write_json_atomic(path, self.to_json(meta))

    @classmethod
    def load(cls, path: str | os.PathLike[str], platform: Platform | None = None) -> Trajectory:
        """Read a trajectory written by :meth:`save` (or ``flatfloor plan``)."""
        with open(path, encoding="utf-8") as f:
            return cls.from_json(json.load(f), platform)

    # ------------------------------------------------------------------ stitching

    @staticmethod
    def concatenate(segments: Sequence[Trajectory], atol: float = 1e-6) -> Trajectory:
        """Stitch segments that share their end/start knots into one trajectory.

        Segment i+1 must start at segment i's end time and state (within ``atol``; the heading
        is compared modulo 2π and the later segment's heading is shifted by the multiple of 2π
        that keeps the result continuous). The duplicated knot is dropped: the junction keeps
        the *later* segment's first knot (its input and ``dx``), i.e. each segment's plan takes
        over at its start time. Where the two plans' inputs differ at the junction, the last
        interval of the earlier segment is therefore evaluated with the next segment's first
        input (first-order hold from u_{N−2} to the next u_0).

        Raises
        ------
        ValueError : no segments, different input sizes, or segments that do not join.
        """
        if not segments:
            raise ValueError("nothing to concatenate")
        nu = segments[0].nu
        ts, xs, us, dxs = [segments[0].t], [segments[0].x], [segments[0].u], [segments[0].dx]
        prev = segments[0]
        prev_x_end = prev.x[-1]
        for i, seg in enumerate(segments[1:], start=1):
            if seg.nu != nu:
                raise ValueError(f"segment {i} has {seg.nu} inputs, segment 0 has {nu}")
            scale = max(1.0, abs(prev.tf))
            if abs(seg.t0 - prev.tf) > 1e-9 * scale:
                raise ValueError(
                    f"segment {i} starts at t={seg.t0!r} s but segment {i - 1} ends at "
                    f"t={prev.tf!r} s"
                )
            x = np.array(seg.x)
            turns = round((prev_x_end[2] - x[0, 2]) / (2 * math.pi))
            x[:, 2] += 2 * math.pi * turns
            gap = np.abs(x[0] - prev_x_end)
            if np.max(gap) > atol:
                j = int(np.argmax(gap))
                raise ValueError(
                    f"segment {i} does not start where segment {i - 1} ends "
                    f"(state index {j} differs by {gap[j]:.3g})"
                )
            # drop the earlier segment's end knot, keep the later segment's start knot
            ts[-1], xs[-1], us[-1], dxs[-1] = ts[-1][:-1], xs[-1][:-1], us[-1][:-1], dxs[-1][:-1]
            ts.append(seg.t)
            xs.append(x)
            us.append(seg.u)
            dxs.append(seg.dx)
            prev, prev_x_end = seg, x[-1]
        return Trajectory(
            np.concatenate(ts), np.concatenate(xs), np.concatenate(us), np.concatenate(dxs)
        )

    def shifted(self, dt: float) -> Trajectory:
        """The same trajectory with every knot time moved by ``dt`` [s]."""
        return Trajectory(self.t + dt, self.x, self.u, self.dx)


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> None:
    """Write ``data`` as JSON to ``path``: a temporary file in the same folder, then
    ``os.replace``, so a reader never sees a half-written file.

    Raises
    ------
    OSError : the folder does not exist or cannot be written.
    """
    atomic_write(Path(path), lambda f: (json.dump(data, f, allow_nan=False), f.write("\n")))
