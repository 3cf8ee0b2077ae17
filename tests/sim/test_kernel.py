"""The plant kernel's fast paths: the cached cell polynomial of the floor, the 4-lane pad
evaluation, the wheel friction and the stage rotation, against the plain definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatfloor.config import FloorConfig, load_config
from flatfloor.sim import floor as floor_mod
from flatfloor.sim.floor import CELL_POLY_SIZE, FloorMap, load_floor
from flatfloor.sim.kernel import (
    COULOMB_SMOOTHING,
    TANH_SATURATED,
    _rotate,
    advance,
    advance_reference,
    contact_points,
    floor_slopes,
    wheel_torque,
)

P = load_config().plant.to_platform()


@pytest.fixture(scope="module")
def default_floor() -> FloorMap:
    return load_floor(FloorConfig(map="default"))


def _scale(floor: FloorMap) -> float:
    """Size of a gradient [m/m] made of the map's coefficients: the rounding yardstick."""
    return float(np.max(np.abs(floor.coeffs))) * max(floor.inv_dx, floor.inv_dy)


def _check_slopes(floor: FloorMap, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """floor_slopes against FloorMap.gradient at the points, to rounding; returns them."""
    got = floor_slopes(*floor.kernel_args(), x, y)
    gx, gy = floor.gradient(x, y)
    want = np.stack([gx, gy], axis=-1)
    tol = 1e-12 * np.abs(want) + 1e-13 * _scale(floor)
    assert np.all(np.abs(got - want) <= tol), np.max(np.abs(got - want))
    # beyond an edge the component across it is exactly zero, as in FloorMap.gradient
    with np.errstate(invalid="ignore"):
        u, v = (x - floor.x0) * floor.inv_dx, (y - floor.y0) * floor.inv_dy
        out_x, out_y = (u < 0) | (u > floor.nx - 1), (v < 0) | (v > floor.ny - 1)
    assert np.all(got[out_x, 0] == 0.0) and np.all(got[out_y, 1] == 0.0)
    return got


def _edge_points(floor: FloorMap, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Grid lines (cell edges), map edges and corners, just inside/outside them, far out."""
    sx, sy = floor.size
    gx = floor.x0 + np.arange(floor.nx) / floor.inv_dx
    gy = floor.y0 + np.arange(floor.ny) / floor.inv_dy
    eps = np.array([0.0, 1e-12, -1e-12, 1e-9, -1e-9])
    ex = (gx[:, None] + eps[None, :] * sx).ravel()
    ey = (gy[:, None] + eps[None, :] * sy).ravel()
    ox = np.array([-sx, sx, 10 * sx, -np.inf, np.inf, floor.x0, -floor.x0])
    oy = np.array([-sy, sy, -10 * sy, np.inf, -np.inf, floor.y0, -floor.y0])
    x = np.concatenate([ex, rng.uniform(-sx, sx, ey.size), ox, ox])
    y = np.concatenate([rng.uniform(-sy, sy, ex.size), ey, oy, oy[::-1]])
    return x, y


# ---- the cell polynomial against FloorMap.gradient -------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    nx=st.integers(2, 12),
    ny=st.integers(2, 12),
    sx=st.floats(0.5, 10.0),
    sy=st.floats(0.5, 10.0),
    offset=st.sampled_from([0.0, 1e-3, -0.5]),
    seed=st.integers(0, 2**16),
)
def test_cell_polynomial_matches_gradient(nx, ny, sx, sy, offset, seed):
    rng = np.random.default_rng(seed)
    floor = FloorMap.from_array(offset + rng.uniform(-1e-3, 1e-3, (ny, nx)), (sx, sy))
    x, y = _edge_points(floor, rng)
    got = _check_slopes(floor, x, y)
    # the numbers at a point do not depend on what was cached before: any order, same bits
    order = rng.permutation(x.size)
    again = floor_slopes(*floor.kernel_args(), x[order], y[order])
    assert np.array_equal(again, got[order])


def test_cell_polynomial_on_default_map_and_a_slow_walk(default_floor: FloorMap):
    rng = np.random.default_rng(11)
    x, y = rng.uniform(-6.0, 6.0, 3000), rng.uniform(-6.0, 6.0, 3000)
    _check_slopes(default_floor, x, y)
    # a pad's path: many points per cell (cache hits), crossing cells and leaving the map
    wx = np.concatenate([np.linspace(4.0, 4.6, 2000), np.linspace(-1.3, -1.2, 500)])
    wy = np.concatenate([np.linspace(-4.3, -4.55, 2000), 1.5 + 1e-5 * np.arange(500)])
    _check_slopes(default_floor, wx, wy)


def test_cell_polynomial_nan_and_flat():
    floor = FloorMap.from_array(np.random.default_rng(12).uniform(0, 1e-3, (5, 5)), 2.0)
    x = np.array([0.1, np.nan, 0.1, 0.2])
    y = np.array([0.1, 0.1, np.nan, 0.2])
    got = floor_slopes(*floor.kernel_args(), x, y)
    assert np.all(np.isnan(got[1:3]))
    np.testing.assert_allclose(got[[0, 3]], _check_slopes(floor, x[[0, 3]], y[[0, 3]]))
    flat = FloorMap.flat_floor()
    assert np.all(floor_slopes(*flat.kernel_args(), x, y) == 0.0)


def test_cell_polynomial_in_plain_python():
    """The shared helpers run as plain Python too (they are also what numba compiles)."""
    floor = FloorMap.from_array(np.random.default_rng(13).uniform(0, 1e-3, (6, 7)), (3.0, 2.0))
    poly = np.zeros((CELL_POLY_SIZE, 1))
    for px, py in [(0.3, -0.2), (-1.5, 1.0), (1.49, -0.99), (2.0, 0.5)]:
        t, kx, mx = floor_mod._cell_locate((px - floor.x0) * floor.inv_dx, floor.nx)
        s, ky, my = floor_mod._cell_locate((py - floor.y0) * floor.inv_dy, floor.ny)
        floor_mod._cell_slope_poly(floor.coeffs, kx, ky, floor.inv_dx, floor.inv_dy, poly, 0)
        c = poly[:, 0]
        du = sum(c[3 * j + m] * t**m * s**j for j in range(4) for m in range(3))
        dv = sum(c[12 + 3 * i + m] * s**m * t**i for i in range(4) for m in range(3))
        gx, gy = floor.gradient(px, py)
        assert mx * du == pytest.approx(gx, rel=1e-12, abs=1e-15)
        assert my * dv == pytest.approx(gy, rel=1e-12, abs=1e-15)


# ---- the whole kernel ------------------------------------------------------------------------


def _inputs(steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u = np.zeros((steps, P.nu))
    u[:, 0] = rng.uniform(-2, 2, steps)
    u[:, 1:] = 10.0 * (rng.random((steps, P.n_thrusters)) < 0.3)
    return u


def _run(x0, u, pads, floor, visc=1e-3, coul=2e-3):
    return advance(
        x0, u, 0.001, P.mass, P.inertia, P.wheel_inertia, P.wrench_matrix,
        P.wheel_torque_limit, P.wheel_speed_limit, visc, coul, pads, *floor.kernel_args(),
    )


STARTS = [
    np.array([0.4, 1.5, 0.3, 0.3, -0.2, 0.5, 10.0]),  # crosses many cells
    np.array([4.45, -4.46, 3.1, 0.05, -0.02, -0.4, 61.0]),  # at the corner, leaves the map
]


@pytest.mark.parametrize("contact", ["pads", "single"])
@pytest.mark.parametrize("start", [0, 1])
def test_kernel_matches_reference_on_default_map(default_floor, contact, start):
    u = _inputs(1500, 14)
    pads = contact_points(P, contact)
    ref = advance_reference(STARTS[start], u, 0.001, P, default_floor, pads, 1e-3, 2e-3)
    got, _ = _run(STARTS[start], u, pads, default_floor)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("n", [2, 4, 5, 7])
def test_kernel_with_other_contact_counts(default_floor, n):
    """2 and 4 contacts use the vector lanes partly / fully, 5 and 7 the scalar path only."""
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + 0.3
    pads = np.ascontiguousarray(0.17 * np.column_stack([np.cos(a), np.sin(a)]))
    u = _inputs(800, 15)
    ref = advance_reference(STARTS[0], u, 0.001, P, default_floor, pads, 1e-3, 2e-3)
    got, _ = _run(STARTS[0], u, pads, default_floor)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("contact", ["pads", "single"])
@pytest.mark.parametrize("start", [0, 1])
def test_kernel_is_deterministic_and_independent_of_how_a_run_is_split(
    default_floor, contact, start
):
    """Each call starts on the scalar path with an empty cache; the vector path takes over.
    Split or whole, the same bits: the paths agree exactly and the cache holds no history."""
    u = _inputs(6000, 16)
    pads = contact_points(P, contact)
    whole, sat = _run(STARTS[start], u, pads, default_floor)
    again, _ = _run(STARTS[start], u, pads, default_floor)
    assert np.array_equal(whole, again)
    for chunk in (1, 7, 100):
        x, total = STARTS[start].copy(), 0
        for k in range(0, len(u), chunk):
            x, s = _run(x, u[k : k + chunk], pads, default_floor)
            total += s
        assert np.array_equal(x, whole), chunk
        assert total == sat


# ---- wheel friction and stage rotation -------------------------------------------------------


def test_tanh_is_one_exactly_where_the_friction_skips_it():
    z = np.concatenate([TANH_SATURATED + np.linspace(0.0, 10.0, 101), [1e3, 1e300, np.inf]])
    assert all(math.tanh(v) == 1.0 and math.tanh(-v) == -1.0 for v in z)
    for w in (TANH_SATURATED * COULOMB_SMOOTHING * 0.999, 0.3, -5.0, 700.0, 0.0):
        _, friction, _ = wheel_torque(0.0, w, 1.0, 1e9, 1e-3, 2e-3)
        assert friction == -1e-3 * w - 2e-3 * math.tanh(w / COULOMB_SMOOTHING)


def test_stage_rotation_is_sin_and_cos_of_the_sum():
    rng = np.random.default_rng(17)
    angles = zip(rng.uniform(-20, 20, 500), rng.uniform(-0.012, 0.012, 500), strict=True)
    for theta, delta in angles:
        s, c = _rotate(math.sin(theta), math.cos(theta), delta)
        # the rotation is of the exact θ + δ; math.sin sees it rounded (by up to ulp(θ)/2)
        tol = 4e-16 + np.spacing(abs(theta))
        assert abs(s - math.sin(theta + delta)) < tol
        assert abs(c - math.cos(theta + delta)) < tol
