"""Make ``default.png``, the shipped height map of the ESA ORGL flat floor (deterministic).

Run ``python data/floors/make_default_floor.py [OUT.png]`` (default: ``default.png`` next to
this script). No randomness: the same numbers give the same file, byte for byte.

The map
-------
- 513 × 513 px, 16-bit grayscale PNG, read with ``floor.size = 9.0`` m (square, so
  9/512 m ≈ 1.76 cm per pixel) and ``floor.height_range = 0.0008`` m. Axes as in
  :mod:`flatfloor.sim.floor`: column i → x = −4.5 + i · 9/512 m, row j → y = +4.5 − j · 9/512 m
  (the image is the floor seen from above, x right, y up; origin at the floor's centre).
- The usable epoxy floor is |x| ≤ 2.4 m, |y| ≤ 4.5 m (4.8 m × 9 m, ``floor.area``). Inside
  it the surface is smooth and uses the whole 0..65535 range: 0.8 mm peak to peak.
- The features the paper names (Bredenbeck et al., Fig. "height-map"), in world metres:

  * a local maximum at (1.75, 1.5) — the highest point of the floor;
  * a local minimum at (0.5, 1.5), 1.25 m west of it: the slope between the two
    (≈ 0.67 mm over 1.25 m: 5e-4 on average, 9e-4 at the steepest) is the paper's
    "significant acceleration";
  * a local minimum at (0, 2) — the lowest point of the floor, a narrow dip with the
    steepest slopes of the area (≈ 1.5e-3), separated from (0.5, 1.5) by a low saddle.

  Slopes elsewhere are mostly 1e-4 … 8e-4 (median ≈ 1e-4).

  Each is a Gaussian bump or dip (``FEATURES``). Elsewhere the floor undulates gently: a few
  broad Gaussians (``UNDULATIONS``) and two long-wavelength waves (``WAVES``). The sum is then
  *pinned*: at each feature a small, local tilt ``−g·(r − r_k)·exp(−|r − r_k|²/2s²)`` cancels
  the slope ``g`` the other terms leave there, so each extremum sits exactly at its coordinates
  (the tilt leaves the curvature at r_k unchanged).
- Outside the area (|x| > 2.4 m) the floor is at medium height (32768, i.e. 0.4 mm): the
  deviation from it is faded out with a C2 smootherstep over ``BLEND`` metres beyond the
  area's edge, so no pixel inside the area is touched by the fade.

Units: positions and widths in metres; amplitudes in arbitrary units — the surface is
normalised to 0..1 over the area afterwards, so only their ratios matter.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image

N_PX = 513  # side [px], 2^9 + 1
SIZE = 9.0  # side of the map [m]
AREA = (4.8, 9.0)  # usable floor (x, y) [m], centred
BLEND = 0.20  # width of the fade to medium height outside the area [m]
MEDIUM = 0.5  # height outside the area, fraction of the range

# (x [m], y [m], amplitude, sigma [m]): the paper's features
FEATURES = (
    (1.75, 1.5, +1.00, 0.55),  # local maximum
    (0.50, 1.5, -0.75, 0.32),  # local minimum
    (0.00, 2.0, -1.00, 0.20),  # local minimum (the "blue" one), steep
)
# (x [m], y [m], amplitude, sigma [m]): gentle large-scale undulation elsewhere
UNDULATIONS = (
    (-1.40, -2.80, +0.45, 0.90),
    (1.20, -1.60, -0.40, 0.80),
    (-1.50, 3.20, +0.30, 0.70),
    (-0.80, -0.20, -0.30, 0.75),
    (1.40, -3.80, +0.30, 0.60),
    (-1.90, 0.90, +0.20, 0.50),
)
# (amplitude, wavelength_x [m], wavelength_y [m], phase [rad]): a·cos(2π(x/λx + y/λy) + φ)
WAVES = (
    (0.12, 7.0, 11.0, 0.4),
    (0.08, -9.0, 5.5, 1.9),
)
PIN_SIGMA = 0.10  # width s of the pinning tilt [m]


def _gauss(
    x: NDArray[np.float64], y: NDArray[np.float64], cx: float, cy: float, sigma: float
) -> NDArray[np.float64]:
    return np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2.0 * sigma**2))


def raw_surface(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Features + undulation, unnormalised, at world points (x, y) [m] (any shape)."""
    z = np.zeros(np.broadcast(x, y).shape)
    for cx, cy, a, s in FEATURES + UNDULATIONS:
        z += a * _gauss(x, y, cx, cy, s)
    for a, lx, ly, phase in WAVES:
        z += a * np.cos(2.0 * np.pi * (x / lx + y / ly) + phase)
    return z


def surface(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`raw_surface` with each feature pinned at its coordinates (no slope there)."""
    z = raw_surface(x, y)
    eps = 1e-5
    for cx, cy, _, _ in FEATURES:
        c = np.array([cx, cy])
        gx = (raw_surface(c[:1] + eps, c[1:]) - raw_surface(c[:1] - eps, c[1:]))[0] / (2 * eps)
        gy = (raw_surface(c[:1], c[1:] + eps) - raw_surface(c[:1], c[1:] - eps))[0] / (2 * eps)
        z -= (gx * (x - cx) + gy * (y - cy)) * _gauss(x, y, cx, cy, PIN_SIGMA)
    return z


def _smootherstep(s: NDArray[np.float64]) -> NDArray[np.float64]:
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (s * (6.0 * s - 15.0) + 10.0)


def make_map() -> NDArray[np.uint16]:
    """The map's pixels, shape (513, 513), uint16, image order (row 0 = +y, column 0 = −x)."""
    coord = np.linspace(-SIZE / 2.0, SIZE / 2.0, N_PX)
    x, y = np.meshgrid(coord, coord[::-1])  # x along columns, y decreasing down the rows
    z = surface(x, y)
    half_x, half_y = AREA[0] / 2.0, AREA[1] / 2.0
    inside = (np.abs(x) <= half_x) & (np.abs(y) <= half_y)
    lo, hi = z[inside].min(), z[inside].max()
    z = (z - lo) / (hi - lo)  # 0..1 over the area's pixels
    fade = 1.0 - _smootherstep((np.abs(x) - half_x) / BLEND)  # 1 inside, 0 beyond the blend
    fade *= 1.0 - _smootherstep((np.abs(y) - half_y) / BLEND)
    z = MEDIUM + (z - MEDIUM) * fade
    z = np.clip(z, 0.0, 1.0)
    return np.rint(z * 65535.0).astype(np.uint16)


def main(argv: list[str] | None = None) -> int:
    """Write the map to ``argv[0]`` (default: ``default.png`` beside this script)."""
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else Path(__file__).with_name("default.png")
    Image.fromarray(make_map()).save(out, format="PNG", optimize=False)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
