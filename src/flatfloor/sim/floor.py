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
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor.errors import FloorMapError

if TYPE_CHECKING:
    from flatfloor.io.config import FloorConfig

__all__ = ["FloorMap", "floor_gradient_nb", "load_floor", "DEFAULT_MAP"]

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


_KERNEL: Callable[..., tuple[float, float, float]] | None = None


def _build_kernel() -> Callable[..., tuple[float, float, float]]:
    """Compile-on-demand: register the shared helpers with numba and jit the kernel."""
    global _KERNEL
    if _KERNEL is None:
        import numba
        from numba.extending import register_jitable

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
        values, maxval = _read_png(Path(path))
        return cls.from_array(values / maxval * hr, size)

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

    from PIL import Image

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
# From the configuration
# --------------------------------------------------------------------------------------------


def load_floor(cfg: FloorConfig, base_dir: Path | None = None) -> FloorMap:
    """The floor of a configuration.

    ``cfg.map``: ``"flat"`` → :meth:`FloorMap.flat_floor`; ``"default"`` → the shipped
    ``flatfloor/data/floors/default.png``; anything else is a PNG path, relative paths taken
    from ``base_dir`` (e.g. the config file's folder) or else the working directory. The PNG is
    read with ``cfg.size`` [m] and ``cfg.height_range`` [m].
    """
    if cfg.map == "flat":
        return FloorMap.flat_floor()
    if cfg.map == "default":
        ref = resources.files("flatfloor").joinpath(*DEFAULT_MAP)
        with resources.as_file(ref) as path:
            return FloorMap.from_png(path, cfg.size, cfg.height_range)
    path = Path(cfg.map).expanduser()
    if not path.is_absolute():
        path = (base_dir if base_dir is not None else Path.cwd()) / path
    return FloorMap.from_png(path, cfg.size, cfg.height_range)
