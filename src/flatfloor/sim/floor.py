"""The uneven floor: a Gazebo-style height map with a smooth (cubic B-spline) surface.

The map
-------
A height map is a square grayscale PNG, 8- or 16-bit, ``n × n`` pixels with ``n = 2^N + 1``
(``N ≥ 1``; e.g. 513), as in Gazebo's heightmap. It covers ``size = (size_x, size_y)`` metres,
centred on the world origin, and a pixel of value ``v`` stands for the height

    h = v / maxval · height_range   [m]     (maxval = 255 or 65535)

Image-to-world axes (kept fixed; the plant, the CLI and the default-map script rely on it):

- column ``i`` (left to right) → ``x = −size_x/2 + i · size_x/(n − 1)``: left to right is +x;
- row ``j`` (top to bottom)    → ``y = +size_y/2 − j · size_y/(n − 1)``: the top row is +y;

so the PNG looks like the floor seen from above with x to the right and y up. Pixel values are
samples *at* these grid points (the corner pixels sit on the corners of the footprint).

The surface
-----------
The height between the samples is the interpolating bicubic B-spline of the pixel grid: it
passes through every pixel value, the height is C2 and the gradient C1 everywhere on the map
(no steps at pixel edges). The spline has *natural* end conditions (zero second derivative
across each edge of the map), so a plane is reproduced exactly, right up to the edges. Outside
the map the coordinate is clamped to the edge: the height is that of the nearest edge point and
the gradient component across the edge is zero (the component along the edge is kept).

Coefficient layout (:class:`FloorMap`)
--------------------------------------
``coeffs`` has shape ``(ny + 2, nx + 2)``: the ``ny × nx`` spline coefficients of the pixel
grid, in *world* order (row index increasing with y — the image flipped upside down — and
column index increasing with x), with one ring of extra coefficients around them.
``coeffs[r + 1, c + 1]`` belongs to the grid point at ``(x0 + c/inv_dx, y0 + r/inv_dy)``,
where ``(x0, y0) = (−size_x/2, −size_y/2)`` is the world position of the bottom-left pixel
(image column 0, last image row). The height at a point with grid coordinates
``u = (x − x0)·inv_dx``, ``v = (y − y0)·inv_dy`` in cell ``(kx, ky) = (⌊u⌋, ⌊v⌋)`` is

    h = Σ_{r,c=0..3} coeffs[ky + r, kx + c] · B_r(v − ky) · B_c(u − kx)

with the uniform cubic B-spline weights ``B_0..B_3``.

:func:`floor_gradient_nb` (numba) evaluates exactly the same arithmetic as the numpy methods
:meth:`FloorMap.height` / :meth:`FloorMap.gradient`; numba is imported only when it is first
used (``floor_gradient_nb`` is made on first attribute access).

Roughness and joints
--------------------
:func:`load_floor` adds ``floor.roughness`` (a seeded Gaussian random field,
:func:`roughness_heights`) and ``floor.joints`` (steps or grooves between panels,
:func:`joint_heights`) to the map's heights when the config asks for them
(:func:`with_features`): on the map's own pixel grid when it resolves them, else on a finer
2^N + 1 grid over the footprint; the result is a map like any other. Without them the map is
the PNG's alone, read exactly as before.

The plant kernel (:mod:`flatfloor.sim.kernel`) evaluates the gradient another way, faster:
from the power-basis polynomial of the point's cell (:func:`_cell_slope_poly`, located by
:func:`_cell_locate`), cached while a pad stays in its cell. That is the same surface, equal
to :meth:`FloorMap.gradient` to rounding (~1e-15 relative), with the same clamping outside.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image

from flatfloor.config import FLOOR_MAX_SIDE_PX, FLOOR_SAMPLES_PER_FEATURE
from flatfloor.errors import FloorMapError

if TYPE_CHECKING:
    from flatfloor.config import FloorConfig

__all__ = [
    "FloorMap", "floor_gradient_nb", "load_floor", "DEFAULT_MAP", "roughness_heights",
    "joint_heights", "with_features", "png_heights",
]

DEFAULT_MAP = ("data", "floors", "default.png")
"""Location of the shipped default map inside the ``flatfloor`` package."""

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_COLOUR_TYPES = {0: "grayscale", 2: "RGB", 3: "palette", 4: "grayscale+alpha", 6: "RGBA"}
_MAXVAL = {8: 255, 16: 65535}

SizeLike = float | Sequence[float]


# --------------------------------------------------------------------------------------------
# Spline arithmetic shared by numpy and numba (plain Python; registered as jitable lazily)
# --------------------------------------------------------------------------------------------


def _cubic_weights(t: Any) -> tuple[tuple[Any, Any, Any, Any], tuple[Any, Any, Any, Any]]:
    """Uniform cubic B-spline weights and their derivatives at ``t ∈ [0, 1]`` within a cell.

    ``t`` is a float or an ndarray (any shape). Returns ``(w0, w1, w2, w3), (d0, d1, d2, d3)``
    for the coefficients of grid points ``k−1, k, k+1, k+2``; the derivatives are per unit of
    grid coordinate (multiply by ``1/spacing`` for per metre).
    """
    s = 1.0 - t
    t2 = t * t
    w0 = s * s * s / 6.0
    w1 = ((3.0 * t - 6.0) * t2 + 4.0) / 6.0
    w2 = (((-3.0 * t + 3.0) * t + 3.0) * t + 1.0) / 6.0
    w3 = t2 * t / 6.0
    d0 = -0.5 * s * s
    d1 = (1.5 * t - 2.0) * t
    d2 = (-1.5 * t + 1.0) * t + 0.5
    d3 = 0.5 * t2
    return (w0, w1, w2, w3), (d0, d1, d2, d3)


def _patch_sum(p: Any, wx: Any, dwx: Any, wy: Any, dwy: Any) -> tuple[Any, Any, Any]:
    """Tensor-product sum over a 4 × 4 coefficient patch ``p`` (``p[r, c]``, r ~ y, c ~ x).

    ``p[r, c]`` is a float (numba: a view into ``coeffs``) or an ndarray of points (numpy).
    Returns ``(h, ∂h/∂u, ∂h/∂v)`` in grid units.
    """
    h = 0.0
    hu = 0.0
    hv = 0.0
    for r in range(4):
        row = p[r, 0] * wx[0] + p[r, 1] * wx[1] + p[r, 2] * wx[2] + p[r, 3] * wx[3]
        drow = p[r, 0] * dwx[0] + p[r, 1] * dwx[1] + p[r, 2] * dwx[2] + p[r, 3] * dwx[3]
        h = h + wy[r] * row
        hu = hu + wy[r] * drow
        hv = hv + dwy[r] * row
    return h, hu, hv


def _floor_gradient_py(
    coeffs: NDArray[np.float64],
    x0: float,
    y0: float,
    inv_dx: float,
    inv_dy: float,
    nx: int,
    ny: int,
    flat: int,
    px: float,
    py: float,
) -> tuple[float, float, float]:
    """Python source of :func:`floor_gradient_nb` (see there)."""
    if flat != 0:
        return 0.0, 0.0, 0.0
    if px != px or py != py:  # NaN in, NaN out
        return math.nan, math.nan, math.nan
    u = (px - x0) * inv_dx
    sx = inv_dx
    if u < 0.0:
        u = 0.0
        sx = 0.0
    elif u > nx - 1.0:
        u = nx - 1.0
        sx = 0.0
    kx = int(u)
    if kx > nx - 2:
        kx = nx - 2
    v = (py - y0) * inv_dy
    sy = inv_dy
    if v < 0.0:
        v = 0.0
        sy = 0.0
    elif v > ny - 1.0:
        v = ny - 1.0
        sy = 0.0
    ky = int(v)
    if ky > ny - 2:
        ky = ny - 2
    wx, dwx = _cubic_weights(u - kx)
    wy, dwy = _cubic_weights(v - ky)
    h, hu, hv = _patch_sum(coeffs[ky : ky + 4, kx : kx + 4], wx, dwx, wy, dwy)
    return h, hu * sx, hv * sy


# ---- the cell polynomial: a faster path for a point that stays in one cell -----------------
#
# Inside a cell the spline is a bicubic polynomial of the in-cell coordinates (t, s) ∈ [0, 1]²
# (t along x, s along y). Its two partial derivatives, written in the power basis,
#
#     ∂h/∂u = Σ_{j=0..3} s^j (du_j0 + du_j1 t + du_j2 t²)
#     ∂h/∂v = Σ_{i=0..3} t^i (dv_i0 + dv_i1 s + dv_i2 s²)
#
# cost 22 multiply-adds by Horner's rule, against ~70 operations and 16 scattered loads for
# the B-spline sum. The plant kernel (flatfloor.sim.kernel) keeps them per pad while the pad
# stays in its cell (a pad moves ~0.1 mm in a 1 ms step, a cell of the default map is 17.6 mm)
# and rebuilds them when it leaves. It is the same function as FloorMap.gradient, equal to
# rounding (~1e-15 relative), and the numbers at a point depend only on the point, not on what
# was cached before.

CELL_POLY_SIZE = 24
"""Number of coefficients of one cell's polynomial in :func:`_cell_slope_poly`'s layout:
``du_jm`` at ``3 j + m`` (j = 0..3 for ``s^j``, m = 0..2 for ``t^m``), then ``dv_im`` at
``12 + 3 i + m`` (i for ``t^i``, m for ``s^m``). Stored coefficient-major, ``poly[k, contact]``,
so that one coefficient of several contacts is contiguous (the kernel reads 4 at a time)."""


def _cell_locate(u: float, n: int) -> tuple[float, int, float]:
    """In-cell coordinate, cell index and in-map mask of a grid coordinate along one axis.

    ``u = (a − a0)·inv_d`` is the grid coordinate of the world coordinate ``a`` [m] (``a0``
    [m] the position of grid point 0, ``inv_d`` [1/m] 1 / spacing); ``n`` ≥ 2 grid points.
    Same clamping as :func:`_floor_gradient_py`: ``u`` is clamped to ``[0, n − 1]``, the cell
    is ``k = min(⌊u⌋, n − 2)``, and the mask is 1.0 inside and 0.0 where ``u`` was clamped
    (beyond an edge the derivative across it is 0). Returns ``(u − k, k, mask)``; a NaN ``u``
    gives ``(nan, 0, 1.0)``, so that the result is NaN and the cell index stays valid.
    """
    if u != u:
        return math.nan, 0, 1.0
    m = 1.0
    if u < 0.0:
        u = 0.0
        m = 0.0
    elif u > n - 1.0:
        u = n - 1.0
        m = 0.0
    k = int(u)
    if k > n - 2:
        k = n - 2
    return u - k, k, m


def _cell_slope_poly(
    coeffs: NDArray[np.float64],
    kx: int,
    ky: int,
    gu: float,
    gv: float,
    poly: NDArray[np.float64],
    i: int,
) -> None:
    """Write the power-basis polynomials of ``gu·∂h/∂u`` and ``gv·∂h/∂v`` of cell (kx, ky)
    into ``poly[:, i]``.

    Parameters
    ----------
    coeffs : ndarray, shape (ny + 2, nx + 2) — :attr:`FloorMap.coeffs` [m]
    kx, ky : cell, 0 ≤ kx ≤ nx − 2, 0 ≤ ky ≤ ny − 2 (not checked)
    gu, gv : scale of ∂h/∂u and ∂h/∂v (grid units): ``inv_dx``, ``inv_dy`` [1/m] give the
        gradient [m/m]; the plant folds −(m g / pads) in as well, giving the pad force [N].
    poly : ndarray, shape (CELL_POLY_SIZE, p), written — layout of :data:`CELL_POLY_SIZE`
    i : column of ``poly`` (the contact)

    Evaluated by ``flatfloor.sim.kernel._poly_slope``. No branches (the numba plant kernel
    inlines it). The 1-D map from the B-spline coefficients ``p_0..p_3`` of points
    ``k−1..k+2`` to the power basis ``1, t, t², t³``, scaled by 6, is ``(p_0 + 4 p_1 + p_2,
    3 (p_2 − p_0), 3 (p_0 + p_2) − 6 p_1, p_3 − p_0 + 3 (p_1 − p_2))``; applied to the rows and
    then the columns of the 4 × 4 window it gives ``b{j}{i}`` = 36 × the coefficient of
    ``t^i s^j`` of the height.
    """
    # rows of the window (r ~ y), each mapped along x: a{r}{i} ~ t^i, × 6
    p0 = coeffs[ky, kx]
    p1 = coeffs[ky, kx + 1]
    p2 = coeffs[ky, kx + 2]
    p3 = coeffs[ky, kx + 3]
    a00 = p0 + 4.0 * p1 + p2
    a01 = 3.0 * (p2 - p0)
    a02 = 3.0 * (p0 + p2) - 6.0 * p1
    a03 = p3 - p0 + 3.0 * (p1 - p2)
    p0 = coeffs[ky + 1, kx]
    p1 = coeffs[ky + 1, kx + 1]
    p2 = coeffs[ky + 1, kx + 2]
    p3 = coeffs[ky + 1, kx + 3]
    a10 = p0 + 4.0 * p1 + p2
    a11 = 3.0 * (p2 - p0)
    a12 = 3.0 * (p0 + p2) - 6.0 * p1
    a13 = p3 - p0 + 3.0 * (p1 - p2)
    p0 = coeffs[ky + 2, kx]
    p1 = coeffs[ky + 2, kx + 1]
    p2 = coeffs[ky + 2, kx + 2]
    p3 = coeffs[ky + 2, kx + 3]
    a20 = p0 + 4.0 * p1 + p2
    a21 = 3.0 * (p2 - p0)
    a22 = 3.0 * (p0 + p2) - 6.0 * p1
    a23 = p3 - p0 + 3.0 * (p1 - p2)
    p0 = coeffs[ky + 3, kx]
    p1 = coeffs[ky + 3, kx + 1]
    p2 = coeffs[ky + 3, kx + 2]
    p3 = coeffs[ky + 3, kx + 3]
    a30 = p0 + 4.0 * p1 + p2
    a31 = 3.0 * (p2 - p0)
    a32 = 3.0 * (p0 + p2) - 6.0 * p1
    a33 = p3 - p0 + 3.0 * (p1 - p2)
    # the columns mapped along y: b{j}{i} ~ t^i s^j, × 36 (b00 is not needed)
    b10 = 3.0 * (a20 - a00)
    b20 = 3.0 * (a00 + a20) - 6.0 * a10
    b30 = a30 - a00 + 3.0 * (a10 - a20)
    b01 = a01 + 4.0 * a11 + a21
    b11 = 3.0 * (a21 - a01)
    b21 = 3.0 * (a01 + a21) - 6.0 * a11
    b31 = a31 - a01 + 3.0 * (a11 - a21)
    b02 = a02 + 4.0 * a12 + a22
    b12 = 3.0 * (a22 - a02)
    b22 = 3.0 * (a02 + a22) - 6.0 * a12
    b32 = a32 - a02 + 3.0 * (a12 - a22)
    b03 = a03 + 4.0 * a13 + a23
    b13 = 3.0 * (a23 - a03)
    b23 = 3.0 * (a03 + a23) - 6.0 * a13
    b33 = a33 - a03 + 3.0 * (a13 - a23)
    # derivative coefficients: ∂/∂t of t^i is i t^(i−1); undo the 36
    u1 = gu / 36.0
    u2 = gu / 18.0
    u3 = gu / 12.0
    v1 = gv / 36.0
    v2 = gv / 18.0
    v3 = gv / 12.0
    poly[0, i] = u1 * b01
    poly[1, i] = u2 * b02
    poly[2, i] = u3 * b03
    poly[3, i] = u1 * b11
    poly[4, i] = u2 * b12
    poly[5, i] = u3 * b13
    poly[6, i] = u1 * b21
    poly[7, i] = u2 * b22
    poly[8, i] = u3 * b23
    poly[9, i] = u1 * b31
    poly[10, i] = u2 * b32
    poly[11, i] = u3 * b33
    poly[12, i] = v1 * b10
    poly[13, i] = v2 * b20
    poly[14, i] = v3 * b30
    poly[15, i] = v1 * b11
    poly[16, i] = v2 * b21
    poly[17, i] = v3 * b31
    poly[18, i] = v1 * b12
    poly[19, i] = v2 * b22
    poly[20, i] = v3 * b32
    poly[21, i] = v1 * b13
    poly[22, i] = v2 * b23
    poly[23, i] = v3 * b33


_KERNEL: Callable[..., tuple[float, float, float]] | None = None


def _build_kernel() -> Callable[..., tuple[float, float, float]]:
    """Compile-on-demand: register the shared helpers with numba and jit the kernel."""
    global _KERNEL
    if _KERNEL is None:
        # numba only when the kernel is compiled: loading a map (a report, a sweep's checks)
        # stays without it
        import numba
        from numba.extending import register_jitable  # as above: only when compiling

        register_jitable(_cubic_weights)
        register_jitable(_patch_sum)
        _KERNEL = numba.njit(cache=True)(_floor_gradient_py)
    return _KERNEL


if TYPE_CHECKING:

    def floor_gradient_nb(
        coeffs: NDArray[np.float64],
        x0: float,
        y0: float,
        inv_dx: float,
        inv_dy: float,
        nx: int,
        ny: int,
        flat: int,
        px: float,
        py: float,
    ) -> tuple[float, float, float]:
        """Height [m] and gradient (∂h/∂x, ∂h/∂y) [-] at the world point (px, py) [m]."""
        ...


def __getattr__(name: str) -> Any:
    """Module attribute hook: ``floor_gradient_nb`` is jitted on first access.

    ``floor_gradient_nb(coeffs, x0, y0, inv_dx, inv_dy, nx, ny, flat, px, py)`` —
    ``@numba.njit(cache=True)``; arguments as returned by :meth:`FloorMap.kernel_args`, then
    the world point ``(px, py)`` [m]. Returns ``(h [m], ∂h/∂x, ∂h/∂y)``, bit-for-bit the
    numbers of :meth:`FloorMap.height` and :meth:`FloorMap.gradient`. Callable from other
    numba functions.
    """
    if name == "floor_gradient_nb":
        kernel = _build_kernel()
        globals()["floor_gradient_nb"] = kernel
        return kernel
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --------------------------------------------------------------------------------------------
# Prefilter: pixel values → spline coefficients
# --------------------------------------------------------------------------------------------


def _prefilter(f: NDArray[np.float64], axis: int) -> NDArray[np.float64]:
    """Natural-spline coefficients along ``axis``: n samples → n + 2 coefficients.

    Coefficients ``c_{-1} … c_n`` (index 0 is ``c_{-1}``) of the interpolating cubic B-spline
    with natural end conditions: ``(c_{i−1} + 4 c_i + c_{i+1}) / 6 = f_i`` for every sample and
    zero second derivative at both ends, ``c_{−1} − 2 c_0 + c_1 = 0`` (so ``c_0 = f_0``) and
    likewise at ``n − 1``. The tridiagonal system is solved by the Thomas algorithm with
    element-wise operations only, so the result is the same bit for bit whatever the number of
    BLAS threads (a matrix product would not be).
    """
    g = np.moveaxis(np.asarray(f, dtype=float), axis, 0)
    n = g.shape[0]
    c = np.empty((n + 2, *g.shape[1:]))
    c[1] = g[0]
    c[n] = g[n - 1]
    m = n - 2
    if m > 0:
        rhs = 6.0 * g[1 : n - 1]
        rhs[0] = rhs[0] - g[0]
        rhs[m - 1] = rhs[m - 1] - g[n - 1]
        # forward sweep of 4 on the diagonal, 1 off it
        diag = np.empty(m)
        diag[0] = 4.0
        for i in range(1, m):
            diag[i] = 4.0 - 1.0 / diag[i - 1]
        for i in range(1, m):
            rhs[i] = rhs[i] - rhs[i - 1] / diag[i - 1]
        x = c[2 : n]
        x[m - 1] = rhs[m - 1] / diag[m - 1]
        for i in range(m - 2, -1, -1):
            x[i] = (rhs[i] - x[i + 1]) / diag[i]
    c[0] = 2.0 * c[1] - c[2]
    c[n + 1] = 2.0 * c[n] - c[n - 1]
    return np.moveaxis(c, 0, axis)


def _parse_size(size: SizeLike) -> tuple[float, float]:
    """``size`` [m] as ``(size_x, size_y)``; a single number is a square footprint."""
    if isinstance(size, bool):
        raise FloorMapError(f"floor size {size!r}: must be a number of metres or an (x, y) pair")
    if isinstance(size, int | float | np.integer | np.floating):
        pair: tuple[Any, ...] = (size, size)
    else:
        try:
            pair = tuple(size)
        except TypeError:
            raise FloorMapError(
                f"floor size {size!r}: must be a number of metres or an (x, y) pair"
            ) from None
    if len(pair) != 2:
        raise FloorMapError(f"floor size {size!r}: must be a number or an (x, y) pair")
    out = []
    for side in pair:
        try:
            value = float(side)
        except (TypeError, ValueError):
            raise FloorMapError(f"floor size {size!r}: sides must be numbers [m]") from None
        if isinstance(side, bool) or not math.isfinite(value) or value <= 0.0:
            raise FloorMapError(f"floor size {size!r}: sides must be finite and positive [m]")
        out.append(value)
    return out[0], out[1]


# --------------------------------------------------------------------------------------------
# The map
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FloorMap:
    """A floor's height field (immutable). Build it with :meth:`flat_floor`, :meth:`from_png`
    or :meth:`from_array`, not with the constructor.

    Attributes
    ----------
    coeffs : ndarray, shape (ny + 2, nx + 2), float64, C-contiguous, read-only
        Spline coefficients [m], world order (row ~ y increasing, column ~ x increasing), one
        ring of padding; ``coeffs[r + 1, c + 1]`` belongs to grid point ``(c, r)``.
    x0, y0 : float
        World position [m] of grid point (0, 0) — the bottom-left pixel, i.e. image column 0
        of the *last* image row — which is ``coeffs[1, 1]``. For a map: ``(−size_x/2, −size_y/2)``.
    inv_dx, inv_dy : float
        1 / pixel spacing [1/m]: ``(nx − 1)/size_x`` and ``(ny − 1)/size_y``.
    nx, ny : int
        Pixel counts along x (image columns) and y (image rows).
    flat : bool
        True: the perfectly flat floor, height 0 and gradient 0 everywhere.
    """

    coeffs: NDArray[np.float64]
    x0: float
    y0: float
    inv_dx: float
    inv_dy: float
    nx: int
    ny: int
    flat: bool

    # ---- constructors ------------------------------------------------------------------

    @classmethod
    def flat_floor(cls) -> FloorMap:
        """The perfectly flat floor (a dummy 2 × 2 zero map with ``flat=True``)."""
        coeffs = np.zeros((4, 4))
        coeffs.setflags(write=False)
        return cls(coeffs, 0.0, 0.0, 1.0, 1.0, 2, 2, True)

    @classmethod
    def from_array(cls, heights: ArrayLike, size: SizeLike) -> FloorMap:
        """A map from a grid of heights.

        Parameters
        ----------
        heights : array_like, shape (ny, nx), ny, nx ≥ 2
            Heights [m] in image order: row 0 is the top (+y) edge, column 0 the left (−x)
            edge (the PNG convention of the module docstring). Usually square; the 2^N+1 rule
            applies to PNG files only.
        size : float or (float, float)
            Footprint side [m], or the (x, y) sides, centred on the origin.
        """
        size_x, size_y = _parse_size(size)
        grid = np.asarray(heights)
        if grid.ndim != 2 or min(grid.shape) < 2:
            raise FloorMapError(
                f"floor heights of shape {grid.shape}: must be a 2-D grid at least 2 × 2"
            )
        if not np.issubdtype(grid.dtype, np.number) or np.iscomplexobj(grid):
            raise FloorMapError(f"floor heights of dtype {grid.dtype}: must be real numbers [m]")
        grid = grid.astype(np.float64)
        if not np.all(np.isfinite(grid)):
            raise FloorMapError("floor heights: must all be finite numbers [m]")
        ny, nx = grid.shape
        world = grid[::-1, :]  # row index increasing with y
        coeffs = _prefilter(_prefilter(world, 0), 1)
        coeffs = np.ascontiguousarray(coeffs)
        coeffs.setflags(write=False)
        return cls(
            coeffs=coeffs,
            x0=-size_x / 2.0,
            y0=-size_y / 2.0,
            inv_dx=(nx - 1) / size_x,
            inv_dy=(ny - 1) / size_y,
            nx=nx,
            ny=ny,
            flat=False,
        )

    @classmethod
    def from_png(cls, path: str | Path, size: SizeLike, height_range: float) -> FloorMap:
        """A map from a Gazebo-style PNG height map.

        Parameters
        ----------
        path : str or Path
            Square grayscale PNG, 8- or 16-bit, side 2^N + 1 px.
        size : float or (float, float)
            Footprint side [m], or the (x, y) sides, centred on the origin.
        height_range : float
            Height of a white pixel above a black one [m], ≥ 0.

        Raises
        ------
        FloorMapError
            One-line message naming the file: missing, not a PNG, corrupt or truncated,
            colour, bit depth other than 8 or 16, not square, side not 2^N + 1.
        """
        hr = float(height_range)
        if not math.isfinite(hr) or hr < 0.0:
            raise FloorMapError(
                f"floor map {path}: height range {height_range!r} must be finite and ≥ 0 [m]"
            )
        _parse_size(size)  # fail on a bad size before reading the file
        return cls.from_array(png_heights(path, hr), size)

    # ---- evaluation --------------------------------------------------------------------

    def _evaluate(
        self, x: ArrayLike, y: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(h, ∂h/∂x, ∂h/∂y) at broadcast points, the arithmetic of :func:`floor_gradient_nb`."""
        xa, ya = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=float))
        if self.flat:
            zero = np.zeros(xa.shape)
            return zero, zero.copy(), zero.copy()
        nan = np.isnan(xa) | np.isnan(ya)
        u, kx, sx = _locate(xa, nan, self.x0, self.inv_dx, self.nx)
        v, ky, sy = _locate(ya, nan, self.y0, self.inv_dy, self.ny)
        wx, dwx = _cubic_weights(u - kx)
        wy, dwy = _cubic_weights(v - ky)
        patch = self.coeffs[
            ky[None, None] + np.arange(4).reshape((4, 1) + (1,) * ky.ndim),
            kx[None, None] + np.arange(4).reshape((1, 4) + (1,) * kx.ndim),
        ]
        h, hu, hv = _patch_sum(patch, wx, dwx, wy, dwy)
        h, gx, gy = np.asarray(h), np.asarray(hu * sx), np.asarray(hv * sy)
        if nan.any():
            h, gx, gy = (np.where(nan, np.nan, a) for a in (h, gx, gy))
        return h, gx, gy

    def height(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64] | float:
        """Floor height [m] at world points.

        ``x``, ``y`` [m]: floats or arrays (broadcast together). Returns a float for scalar
        input, else an ndarray of the broadcast shape. Outside the map: the nearest edge's height.
        """
        h, _, _ = self._evaluate(x, y)
        return float(h) if h.ndim == 0 else h

    def gradient(
        self, x: ArrayLike, y: ArrayLike
    ) -> tuple[NDArray[np.float64] | float, NDArray[np.float64] | float]:
        """Floor slope ``(∂h/∂x, ∂h/∂y)`` [m/m] at world points (shapes as :meth:`height`).

        Beyond an edge the component across that edge is 0.
        """
        _, gx, gy = self._evaluate(x, y)
        if gx.ndim == 0:
            return float(gx), float(gy)
        return gx, gy

    def kernel_args(self) -> tuple[NDArray[np.float64], float, float, float, float, int, int, int]:
        """``(coeffs, x0, y0, inv_dx, inv_dy, nx, ny, flat)`` for :func:`floor_gradient_nb`
        (``flat`` as int 0/1; ``coeffs`` read-only)."""
        return (
            self.coeffs,
            float(self.x0),
            float(self.y0),
            float(self.inv_dx),
            float(self.inv_dy),
            int(self.nx),
            int(self.ny),
            int(self.flat),
        )

    @property
    def size(self) -> tuple[float, float]:
        """Footprint ``(size_x, size_y)`` [m]; ``(inf, inf)`` for the flat floor."""
        if self.flat:
            return (math.inf, math.inf)
        return ((self.nx - 1) / self.inv_dx, (self.ny - 1) / self.inv_dy)


def _locate(
    a: NDArray[np.float64], nan: NDArray[np.bool_], a0: float, inv_d: float, n: int
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.float64]]:
    """Clamped grid coordinate, cell index and derivative scale along one axis (numpy).

    Mirrors :func:`_floor_gradient_py`: ``u = (a − a0)·inv_d`` clamped to ``[0, n − 1]``; the
    cell ``k = min(⌊u⌋, n − 2)``; the scale is ``inv_d`` inside and 0 where ``u`` was clamped.
    """
    u = (a - a0) * inv_d
    scale = np.where((u < 0.0) | (u > n - 1.0), 0.0, inv_d)
    u = np.where(nan, 0.0, np.clip(u, 0.0, n - 1.0))
    k = np.minimum(u.astype(np.intp), n - 2)
    return u, k, scale


# --------------------------------------------------------------------------------------------
# PNG reading
# --------------------------------------------------------------------------------------------


def _check_pixel_data(path: Path, name: str, n: int, depth: int) -> None:
    """Refuse a PNG whose image data holds another number of rows than its header says (a
    decoder would fill the missing rows with zeros). Non-interlaced: each of the n rows is
    a filter byte and n pixels of ``depth`` bits."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FloorMapError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    if data[28:29] not in (b"\0", b""):
        return  # interlaced (Adam7): the rows are in passes; Pillow checks the passes
    expected = n * (1 + n * depth // 8)
    inflate = zlib.decompressobj()
    got, pos = 0, 8
    try:
        while pos + 8 <= len(data):
            length, kind = struct.unpack(">I4s", data[pos:pos + 8])
            if kind == b"IDAT":
                got += len(inflate.decompress(data[pos + 8:pos + 8 + length],
                                              expected + 1 - got))
                if got > expected:
                    break
            elif kind == b"IEND":
                break
            pos += 12 + length
    except zlib.error as exc:
        raise FloorMapError(f"{name}: is a corrupt or truncated PNG ({exc})") from None
    if got != expected:
        rows = got / (1 + n * depth // 8)
        raise FloorMapError(f"{name}: is a corrupt or truncated PNG (its pixel data holds "
                            f"{rows:.4g} rows; the header says {n})")


def _read_png(path: Path) -> tuple[NDArray[np.float64], int]:
    """Pixel values, shape (n, n) in image order, and maxval (255 or 65535) of a height-map PNG.

    The header is checked by hand (signature, IHDR: size, colour type, bit depth) before
    Pillow decodes the pixels, so every error names the actual problem.
    """
    name = f"floor map {path}"
    if not path.exists():
        raise FloorMapError(f"{name}: no such file")
    if not path.is_file():
        raise FloorMapError(f"{name}: is not a file")
    try:
        with path.open("rb") as f:
            head = f.read(33)
    except OSError as exc:
        raise FloorMapError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    if head[:8] != _PNG_SIGNATURE:
        raise FloorMapError(f"{name}: is not a PNG file")
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise FloorMapError(f"{name}: is a corrupt or truncated PNG (no IHDR header)")
    width, height, depth, colour = struct.unpack(">IIBB", head[16:26])
    if colour != 0:
        kind = _PNG_COLOUR_TYPES.get(colour, f"colour type {colour}")
        raise FloorMapError(f"{name}: has {kind} pixels; a height map must be grayscale")
    if depth not in _MAXVAL:
        raise FloorMapError(
            f"{name}: has {depth}-bit pixels; a height map must be 8- or 16-bit grayscale"
        )
    if width != height:
        raise FloorMapError(f"{name}: is {width}×{height} px; a height map must be square")
    n = width
    if n < 3 or (n - 1) & (n - 2) != 0:
        raise FloorMapError(f"{name}: is {width}×{height} px; the side must be 2^N+1 px, e.g. 513")

    _check_pixel_data(path, name, n, depth)
    try:
        with Image.open(path) as img:
            img.load()
            mode = img.mode
            values = np.array(img)
    except (OSError, SyntaxError, ValueError, EOFError, Image.DecompressionBombError) as exc:
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise FloorMapError(f"{name}: is a corrupt or truncated PNG ({detail})") from None
    if values.shape != (n, n) or not np.issubdtype(values.dtype, np.integer):
        raise FloorMapError(f"{name}: decodes to an unexpected image (mode {mode})")
    maxval = _MAXVAL[depth]
    if values.min() < 0 or values.max() > maxval:
        raise FloorMapError(f"{name}: pixel values outside 0..{maxval} for a {depth}-bit PNG")
    return values.astype(np.float64), maxval


# --------------------------------------------------------------------------------------------
# Roughness and joints: features added to a map's heights
# --------------------------------------------------------------------------------------------


def _smootherstep(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """``6 s⁵ − 15 s⁴ + 10 s³`` of ``s`` clamped to [0, 1]: 0 → 1 with zero first and second
    derivatives at both ends (C²)."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (s * (6.0 * s - 15.0) + 10.0)


def roughness_heights(
    shape: tuple[int, int], spacing: tuple[float, float], rms: float,
    correlation_length: float, seed: int,
) -> NDArray[np.float64]:
    """Heights of a seeded stationary Gaussian random field on a grid.

    The field has mean 0, variance ``rms²`` and correlation ``exp(−r² / ℓ²)`` at a distance
    r (ℓ = ``correlation_length``: the correlation falls to 1/e at ℓ). It is white noise
    (``numpy.random.default_rng(seed).standard_normal``, one value per grid point and per
    point of a margin of 3ℓ around the grid) smoothed by the separable kernel
    ``exp(−2 r² / ℓ²)``, whose autocorrelation is ``exp(−r² / ℓ²)``, truncated at 3ℓ
    (e^−18), and scaled so that the variance of the discrete field is exactly ``rms²``.
    Element-wise sums only, so the bits do not depend on the machine's BLAS or FFT.

    Parameters
    ----------
    shape : (ny, nx) grid points, image order (row 0 is +y, column 0 is −x)
    spacing : (dx, dy) grid spacing [m]
    rms : root-mean-square height [m]
    correlation_length : ℓ [m]
    seed : seed of the noise, ≥ 0

    Returns
    -------
    ndarray, shape (ny, nx) — heights [m]
    """
    ny, nx = shape
    dx, dy = spacing
    kernels = []
    for d in (dx, dy):
        half = int(math.ceil(3.0 * correlation_length / d))
        r = np.arange(-half, half + 1) * d
        kernels.append(np.exp(-2.0 * (r / correlation_length) ** 2))
    kx, ky = kernels
    mx, my = len(kx) - 1, len(ky) - 1
    noise = np.random.default_rng(seed).standard_normal((ny + my, nx + mx))
    rows = np.zeros((ny + my, nx))
    for k, w in enumerate(kx):  # along x
        rows += w * noise[:, k:k + nx]
    field = np.zeros((ny, nx))
    for k, w in enumerate(ky):  # along y
        field += w * rows[k:k + ny, :]
    scale = rms / math.sqrt(float(np.sum(kx * kx)) * float(np.sum(ky * ky)))
    return field * scale


def joint_heights(x: ArrayLike, y: ArrayLike, start: Sequence[float], end: Sequence[float],
                  height: float, width: float, profile: str = "step") -> NDArray[np.float64]:
    """Height [m] that a joint between floor panels adds at world points (x, y) [m].

    With e the unit vector from ``start`` to ``end`` (length L) and n = (−e_y, e_x) the
    normal to its left (seen from above, z up), a point is at distance ``d = (p − start)·n``
    across the line and ``a = (p − start)·e`` along it. With w = ``width``:

    - ``profile="step"``: ``height · S(d / w + 1/2)``: 0 on the right of the line, ``height``
      on its left, the smootherstep S (C²) over |d| ≤ w/2;
    - ``profile="groove"``: ``height · (1 − (2d / w)²)³`` for |d| < w/2, else 0: ``height``
      on the line (negative: a groove; positive: a raised seam), C² at its edges;

    times the taper along the line: 1 for 0 ≤ a ≤ L, ``S(1 + a / w)`` before the start and
    ``S(1 − (a − L) / w)`` past the end (0 from w beyond the ends).
    """
    px, py = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    ex, ey = float(end[0]) - float(start[0]), float(end[1]) - float(start[1])
    length = math.hypot(ex, ey)
    ex, ey = ex / length, ey / length
    rx, ry = px - float(start[0]), py - float(start[1])
    d = ry * ex - rx * ey  # (p − start)·n with n = (−e_y, e_x)
    a = rx * ex + ry * ey
    if profile == "step":
        across = _smootherstep(d / width + 0.5)
    elif profile == "groove":
        u = np.minimum((2.0 * d / width) ** 2, 1.0)
        across = (1.0 - u) ** 3
    else:
        raise FloorMapError(f"floor joint profile {profile!r}: must be 'step' or 'groove'")
    along = np.where(a < 0.0, _smootherstep(1.0 + a / width),
                     np.where(a > length, _smootherstep(1.0 - (a - length) / width), 1.0))
    return float(height) * across * along


def _grid_points(n: int, side: float) -> NDArray[np.float64]:
    """World coordinates [m] of n grid points spanning ``side`` [m], centred on 0."""
    return -side / 2.0 + np.arange(n) * (side / (n - 1))


def _side_points(side: float, spacing: float) -> int:
    """The fewest grid points 2^N + 1 (3 … FLOOR_MAX_SIDE_PX) with a spacing of at most
    ``spacing`` [m] over ``side`` [m]."""
    n = 3
    while (side / (n - 1) > spacing * (1.0 + 1e-12)) and n < FLOOR_MAX_SIDE_PX:
        n = 2 * n - 1
    return n


def with_features(cfg: FloorConfig, base: FloorMap,
                  base_heights: NDArray[np.float64] | None = None) -> FloorMap:
    """The floor ``base`` with ``cfg.roughness`` and ``cfg.joints`` added to its heights.

    The features are sampled on a grid fine enough for them (at least
    :data:`~flatfloor.config.FLOOR_SAMPLES_PER_FEATURE` points per correlation length and per
    joint width): the base map's own pixel grid if it is fine enough (``base_heights``, its
    pixel heights [m] in image order, are then used as they are), else the fewest 2^N + 1
    points per side that are (the base surface evaluated there). A flat base takes
    ``cfg.size``. The sum is a new map (:meth:`FloorMap.from_array`).
    """
    if base.flat:
        size = _parse_size(cfg.size)
    else:
        size = base.size
    lengths = [j.width for j in cfg.joints]
    if cfg.roughness is not None:
        lengths.append(cfg.roughness.correlation_length)
    need = min(lengths) / FLOOR_SAMPLES_PER_FEATURE
    if (not base.flat and base_heights is not None and 1.0 / base.inv_dx <= need * (1 + 1e-12)
            and 1.0 / base.inv_dy <= need * (1 + 1e-12)):
        heights = np.array(base_heights, dtype=float)
        ny, nx = heights.shape
    else:
        nx, ny = _side_points(size[0], need), _side_points(size[1], need)
        if base.flat:
            heights = np.zeros((ny, nx))
        else:
            ys = _grid_points(ny, size[1])[::-1]  # image order: row 0 is +y
            heights = np.asarray(base.height(_grid_points(nx, size[0])[None, :], ys[:, None]),
                                 dtype=float)
    xs = _grid_points(nx, size[0])[None, :]
    ys = _grid_points(ny, size[1])[::-1][:, None]
    if cfg.roughness is not None:
        r = cfg.roughness
        heights = heights + roughness_heights(
            (ny, nx), (size[0] / (nx - 1), size[1] / (ny - 1)), r.rms, r.correlation_length,
            r.seed)
    for j in cfg.joints:
        heights = heights + joint_heights(xs, ys, j.start, j.end, j.height, j.width,
                                          j.profile)
    return FloorMap.from_array(heights, size)


# --------------------------------------------------------------------------------------------
# From the configuration
# --------------------------------------------------------------------------------------------


def _map_path(cfg: FloorConfig, base_dir: Path | None) -> Path:
    path = Path(cfg.map).expanduser()
    if not path.is_absolute():
        path = (base_dir if base_dir is not None else Path.cwd()) / path
    return path


def load_floor(cfg: FloorConfig, base_dir: Path | None = None) -> FloorMap:
    """The floor of a configuration.

    ``cfg.map``: ``"flat"`` → :meth:`FloorMap.flat_floor`; ``"default"`` → the shipped
    ``flatfloor/data/floors/default.png``; anything else is a PNG path, relative paths taken
    from ``base_dir`` (e.g. the config file's folder) or else the working directory. The PNG is
    read with ``cfg.size`` [m] and ``cfg.height_range`` [m]. ``cfg.roughness`` and
    ``cfg.joints``, when given, are added to it (:func:`with_features`); without them the map
    is the PNG's alone.
    """
    if not cfg.featured:
        if cfg.map == "flat":
            return FloorMap.flat_floor()
        if cfg.map == "default":
            ref = resources.files("flatfloor").joinpath(*DEFAULT_MAP)
            with resources.as_file(ref) as path:
                return FloorMap.from_png(path, cfg.size, cfg.height_range)
        return FloorMap.from_png(_map_path(cfg, base_dir), cfg.size, cfg.height_range)
    if cfg.map == "flat":
        return with_features(cfg, FloorMap.flat_floor())
    if cfg.map == "default":
        ref = resources.files("flatfloor").joinpath(*DEFAULT_MAP)
        with resources.as_file(ref) as path:
            heights = png_heights(path, cfg.height_range)
    else:
        heights = png_heights(_map_path(cfg, base_dir), cfg.height_range)
    return with_features(cfg, FloorMap.from_array(heights, cfg.size), heights)


def png_heights(path: str | Path, height_range: float) -> NDArray[np.float64]:
    """The heights [m] of a height-map PNG's pixels, shape (n, n), image order: what
    :meth:`FloorMap.from_png` fits its spline to."""
    hr = float(height_range)
    if not math.isfinite(hr) or hr < 0.0:
        raise FloorMapError(
            f"floor map {path}: height range {height_range!r} must be finite and ≥ 0 [m]"
        )
    values, maxval = _read_png(Path(path))
    return values / maxval * hr
