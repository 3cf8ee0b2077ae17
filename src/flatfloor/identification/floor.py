"""The floor's height map as identification learns it: a uniform cubic B-spline surface.

``h(x, y) = Σ η_ij B_i(x) B_j(y)`` over the area the platform traversed (plus a margin),
knots every :attr:`FloorBasis.spacing`; its slope pushes each air-bearing pad with
``−N_k ∇h`` (``N_k`` the pad's load), which moves and turns the platform
(:meth:`FloorBasis.contact_regressors`). The absolute height and the heights far from the
track are not seen by a log: a smoothness prior (second differences, on the scale of
:data:`CURVATURE`) holds them, and the identification's confidence mask marks where the
data, not the prior, sets the slope.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

CURVATURE = 1e-3
"""The smoothness prior's curvature scale [1/m]: a floor levelled to a millimetre over
metres bends by about this much."""


def _cubic(u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The four uniform cubic B-spline weights and their derivatives (per unit of u) at the
    local coordinate u ∈ [0, 1), shape (4, k) each."""
    v = 1.0 - u
    b = np.stack([v**3, 3 * u**3 - 6 * u**2 + 4, -3 * u**3 + 3 * u**2 + 3 * u + 1, u**3]) / 6
    d = np.stack([-(v**2), 3 * u**2 - 4 * u, -3 * u**2 + 2 * u + 1, u**2]) / 2
    return b, d


@dataclass
class FloorBasis:
    """A cubic B-spline height map over a rectangle.

    x0, y0 : the rectangle's lower corner [m]; cells_x, cells_y : its cells; spacing : the
    cell (knot) size [m]; curvature : the smoothness prior's scale, the floor's expected
    curvature [1/m] (a coefficient's second difference over spacing², in units of it, is
    one more whitened residual)
    """

    x0: float
    y0: float
    cells_x: int
    cells_y: int
    spacing: float
    curvature: float = CURVATURE

    @classmethod
    def around(cls, xs: NDArray[np.float64], ys: NDArray[np.float64], spacing: float = 0.5,
               margin: float = 0.5) -> FloorBasis:
        """The basis over the bounding box of the traversed points, with a margin."""
        x0, x1 = float(np.min(xs)) - margin, float(np.max(xs)) + margin
        y0, y1 = float(np.min(ys)) - margin, float(np.max(ys)) + margin
        return cls(x0, y0, max(1, math.ceil((x1 - x0) / spacing)),
                   max(1, math.ceil((y1 - y0) / spacing)), spacing)

    @property
    def nx(self) -> int:
        return self.cells_x + 3

    @property
    def ny(self) -> int:
        return self.cells_y + 3

    @property
    def size(self) -> int:
        """Number of coefficients."""
        return self.nx * self.ny

    def _local(self, v: NDArray[np.float64], v0: float, cells: int
               ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        s = (np.asarray(v, dtype=float) - v0) / self.spacing
        i = np.clip(np.floor(s).astype(np.int64), 0, cells - 1)
        return i, np.clip(s - i, 0.0, 1.0)

    def design(self, x: NDArray[np.float64], y: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(h, ∂h/∂x, ∂h/∂y) basis matrices at the points, each (k, size)."""
        ix, ux = self._local(x, self.x0, self.cells_x)
        iy, uy = self._local(y, self.y0, self.cells_y)
        bx, dx = _cubic(ux)
        by, dy = _cubic(uy)
        k = len(ix)
        h = np.zeros((k, self.size))
        gx = np.zeros((k, self.size))
        gy = np.zeros((k, self.size))
        rows = np.arange(k)
        for a in range(4):
            for b in range(4):
                col = (ix + a) * self.ny + (iy + b)
                np.add.at(h, (rows, col), bx[a] * by[b])
                np.add.at(gx, (rows, col), dx[a] * by[b] / self.spacing)
                np.add.at(gy, (rows, col), bx[a] * dy[b] / self.spacing)
        return h, gx, gy

    def contact_regressors(self, px: NDArray[np.float64], py: NDArray[np.float64],
                           theta: NDArray[np.float64], pads: NDArray[np.float64],
                           shares: NDArray[np.float64], com: NDArray[np.float64],
                           mass_over_inertia: float
                           ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                      NDArray[np.float64]]:
        """The floor's accelerations per coefficient and per unit of gravity, (p̈_x, p̈_y, θ̈)
        / g each (k, size), of a platform whose geometric centre is at (px, py) [m] with
        heading theta [rad], each (k,): at each contact ``pads[j]`` (body frame from the
        geometric centre, (p, 2) [m]) the force ``−shares[j] m g ∇h``, and its torque about
        the centre of mass ``com`` (body frame, (2,) [m]) divided by the inertia
        (``mass_over_inertia`` [1/m²])."""
        return pad_accelerations(lambda x, y: self.design(x, y)[1:], px, py, theta, pads,
                                 shares, com, mass_over_inertia)

    def smoothness(self) -> NDArray[np.float64]:
        """Second differences of the coefficients along x and along y, (m, size)."""
        rows = []
        for i in range(self.nx):
            for j in range(self.ny):
                if 0 < i < self.nx - 1:
                    r = np.zeros(self.size)
                    r[[(i - 1) * self.ny + j, i * self.ny + j, (i + 1) * self.ny + j]] = (
                        1, -2, 1)
                    rows.append(r)
                if 0 < j < self.ny - 1:
                    r = np.zeros(self.size)
                    r[[i * self.ny + j - 1, i * self.ny + j, i * self.ny + j + 1]] = (1, -2, 1)
                    rows.append(r)
        return np.array(rows)

    def grid(self, step: float = 0.05) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points covering the basis's rectangle every ``step`` [m]: (xs, ys) 1-D."""
        xs = np.arange(self.x0, self.x0 + self.cells_x * self.spacing + 1e-9, step)
        ys = np.arange(self.y0, self.y0 + self.cells_y * self.spacing + 1e-9, step)
        return xs, ys

    def to_dict(self) -> dict[str, Any]:
        return {"x0": self.x0, "y0": self.y0, "cells_x": self.cells_x, "cells_y": self.cells_y,
                "spacing": self.spacing}


def pad_accelerations(
    gradient: Callable[[NDArray[np.float64], NDArray[np.float64]],
                       tuple[NDArray[np.float64], NDArray[np.float64]]],
    px: NDArray[np.float64], py: NDArray[np.float64], theta: NDArray[np.float64],
    pads: NDArray[np.float64], shares: NDArray[np.float64], com: NDArray[np.float64],
    mass_over_inertia: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The floor's accelerations per unit of gravity, (p̈_x, p̈_y, θ̈) / g, of a platform
    whose geometric centre is at (px, py) [m] with heading theta [rad], each (k,): at each
    contact ``pads[j]`` (body frame from the geometric centre, (p, 2) [m]) the force
    ``−shares[j] m g ∇h``, and its torque about the centre of mass ``com`` (body frame,
    (2,) [m]) divided by the inertia (``mass_over_inertia`` [1/m²]). ``gradient(x, y)``
    gives ∇h at k world points, each component (k,) — a known floor — or (k, m) — a
    basis's columns —; the accelerations have its shape."""
    c, s = np.cos(theta), np.sin(theta)
    ax = ay = alpha = None
    for (rx, ry), w in zip(pads, shares, strict=True):
        wx, wy = c * rx - s * ry, s * rx + c * ry  # the pad from the centre, world frame
        gx, gy = (np.asarray(g, dtype=float) for g in gradient(px + wx, py + wy))
        lx = wx - (c * com[0] - s * com[1])  # … and from the centre of mass
        ly = wy - (s * com[0] + c * com[1])
        if gx.ndim == 2:
            lx, ly = lx[:, None], ly[:, None]
        if ax is None or ay is None or alpha is None:
            ax, ay, alpha = np.zeros_like(gx), np.zeros_like(gx), np.zeros_like(gx)
        ax -= w * gx
        ay -= w * gy
        alpha -= w * mass_over_inertia * (lx * gy - ly * gx)
    assert ax is not None and ay is not None and alpha is not None
    return ax, ay, alpha
