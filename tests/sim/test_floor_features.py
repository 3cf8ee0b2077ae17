"""Floor roughness and panel joints (``floor.roughness``, ``floor.joints``) against their
definitions: the field's RMS height, slope and correlation length over many seeds, a joint's
rise and shape, the same seed giving the same floor, and the default floor untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatfloor.config import FloorConfig, load_config
from flatfloor.errors import ConfigError
from flatfloor.sim.floor import DEFAULT_MAP, FloorMap, joint_heights, load_floor

RMS = 1e-4  # [m]
ELL = 0.1  # correlation length [m]
SEEDS = range(24)


def _rough(seed: int, size: float = 3.0, **extra: object) -> FloorMap:
    return load_floor(FloorConfig(map="flat", size=size, roughness={
        "rms": RMS, "correlation_length": ELL, "seed": seed}, **extra))


def _correlation_length(h: np.ndarray, d: float) -> float:
    """Where the sample autocorrelation of the rows of ``h`` (spacing ``d`` [m]) falls to
    1/e, linearly interpolated."""
    var = float(np.mean(h * h))
    lags = np.arange(int(3 * ELL / d))
    c = np.array([np.mean(h[:, : h.shape[1] - k] * h[:, k:]) for k in lags]) / var
    k = int(np.argmax(c < 1 / math.e))
    return (k - 1 + (c[k - 1] - 1 / math.e) / (c[k - 1] - c[k])) * d


@pytest.fixture(scope="module")
def surfaces():
    """Heights and slopes of the spline surface of each seed's map, sampled off the grid
    along x (rows) and along y (the transposed grid)."""
    d = ELL / 20
    a = np.arange(-1.3, 1.3, d)
    b = np.arange(-1.3, 1.3, 0.05)  # rows 5 cm apart: many independent-ish rows
    out = []
    for seed in SEEDS:
        f = _rough(seed)
        hx = np.asarray(f.height(a[None, :], b[:, None]))
        hy = np.asarray(f.height(b[:, None], a[None, :]))  # rows along y
        gx, _ = f.gradient(a[None, :] + 0.003, b[:, None])
        out.append((hx, hy, np.asarray(gx)))
    return d, out


def test_roughness_rms_over_many_seeds(surfaces):
    _, out = surfaces
    rms = np.mean([math.sqrt(np.mean(hx * hx)) for hx, _, _ in out])
    assert rms == pytest.approx(RMS, rel=0.05)


def test_roughness_correlation_length_over_many_seeds(surfaces):
    d, out = surfaces
    along_x = np.mean([_correlation_length(hx, d) for hx, _, _ in out])
    along_y = np.mean([_correlation_length(hy, d) for _, hy, _ in out])
    assert along_x == pytest.approx(ELL, rel=0.05)
    assert along_y == pytest.approx(ELL, rel=0.05)  # isotropic


def test_roughness_slope_is_that_of_the_gaussian_correlation(surfaces):
    """var(∂h/∂x) = −C''(0) = 2 rms² / ℓ² for C(r) = rms² exp(−r²/ℓ²): the slope the pads
    feel, so their torques."""
    _, out = surfaces
    slope_rms = np.mean([math.sqrt(np.mean(gx * gx)) for _, _, gx in out])
    assert slope_rms == pytest.approx(math.sqrt(2) * RMS / ELL, rel=0.05)


def test_same_seed_same_floor_other_seed_other_floor():
    a, b, c = _rough(7), _rough(7), _rough(8)
    assert np.array_equal(a.coeffs, b.coeffs)
    assert not np.allclose(a.coeffs, c.coeffs)
    # the run's own seed plays no part: the floor is the config's
    cfg1 = load_config(overrides=["seed=1", "floor.roughness={rms: 1e-4, correlation_length:"
                                  " 0.1, seed: 3}"])
    cfg2 = load_config(overrides=["seed=2", "floor.roughness={rms: 1e-4, correlation_length:"
                                  " 0.1, seed: 3}"])
    assert np.array_equal(load_floor(cfg1.floor).coeffs, load_floor(cfg2.floor).coeffs)


def test_roughness_on_the_default_map_keeps_its_grid_and_adds_to_it():
    """ℓ = 0.1 m is resolved by the default map's 1.76 cm pixels: the rough map is the same
    grid, and its heights at the pixels are the map's plus the field."""
    base = load_floor(FloorConfig(map="default"))
    rough = load_floor(FloorConfig(map="default", roughness={
        "rms": RMS, "correlation_length": ELL, "seed": 0}))
    assert (rough.nx, rough.ny, rough.inv_dx) == (base.nx, base.ny, base.inv_dx)
    xs = base.x0 + np.arange(100, 400, 7) / base.inv_dx  # pixel positions
    diff = np.asarray(rough.height(xs[:, None], xs[None, :])) - np.asarray(
        base.height(xs[:, None], xs[None, :]))
    assert math.sqrt(np.mean(diff**2)) == pytest.approx(RMS, rel=0.25)  # one seed


def test_the_default_floor_is_unchanged():
    from importlib import resources

    ref = resources.files("flatfloor").joinpath(*DEFAULT_MAP)
    with resources.as_file(ref) as path:
        direct = FloorMap.from_png(path, 9.0, 0.0008)
    assert np.array_equal(load_floor(FloorConfig(map="default")).coeffs, direct.coeffs)
    assert load_floor(FloorConfig()).flat
    assert not FloorConfig().featured


@pytest.mark.parametrize("height", [2e-4, -3e-4])
def test_a_step_joint_rises_by_its_height_on_its_left(height):
    """A step along +y at x = 0: the floor on its left (x < 0) is ``height`` above the floor
    on its right, reached within width/2 of the line, and the rise fades out beyond the
    ends."""
    joint = {"start": [0.0, -1.0], "end": [0.0, 1.0], "height": height, "width": 0.08}
    f = load_floor(FloorConfig(map="flat", size=4.0, joints=[joint]))
    left, right = f.height(-0.5, 0.3), f.height(0.5, 0.3)
    assert left - right == pytest.approx(height, rel=1e-6)
    assert right == pytest.approx(0.0, abs=1e-6 * abs(height))
    # beyond w/2 of the line (the spline of ~5 samples per width rings by < 1 %), the middle
    assert f.height(-0.041, 0.0) == pytest.approx(height, rel=1e-2)
    assert f.height(0.0, 0.0) == pytest.approx(height / 2, rel=1e-3)
    assert f.height(-0.5, 1.2) == pytest.approx(0.0, abs=1e-3 * abs(height))  # past the end
    # the steepest slope of the smootherstep, 15/8 · height / width, across the line
    gx, _ = f.gradient(0.0, 0.0)
    assert -gx == pytest.approx(15 / 8 * height / 0.08, rel=0.02)


def test_a_groove_joint_is_its_height_on_its_line():
    joint = {"start": [-1.0, 0.5], "end": [1.0, 0.5], "height": -2e-4, "width": 0.1,
             "profile": "groove"}
    f = load_floor(FloorConfig(map="flat", size=4.0, joints=[joint]))
    assert f.height(0.0, 0.5) == pytest.approx(-2e-4, rel=1e-3)
    assert f.height(0.0, 0.56) == pytest.approx(0.0, abs=2e-6)  # 1 %: the spline rings
    assert f.height(0.0, 0.44) == pytest.approx(0.0, abs=2e-6)
    # the profile (1 − (2d/w)²)³ at d = w/4
    assert f.height(0.3, 0.525) == pytest.approx(-2e-4 * (1 - 0.25) ** 3, rel=1e-2)


def test_joint_profile_sign_convention():
    """Left is left of start → end seen from above: a step drawn the other way rises on the
    other side."""
    east = joint_heights(np.array([0.0]), np.array([1.0]), (0, 0), (1, 0), 1.0, 0.1)
    west = joint_heights(np.array([0.0]), np.array([1.0]), (1, 0), (0, 0), 1.0, 0.1)
    assert east[0] == pytest.approx(1.0) and west[0] == pytest.approx(0.0)


def test_a_joint_on_the_default_map_adds_its_height():
    joint = {"start": [1.0, -2.0], "end": [1.0, 2.0], "height": 3e-4, "width": 0.1}
    base = load_floor(FloorConfig(map="default"))
    f = load_floor(FloorConfig(map="default", joints=[joint]))
    for x, want in ((0.7, 3e-4), (1.3, 0.0)):
        assert f.height(x, 0.2) - base.height(x, 0.2) == pytest.approx(want, abs=1e-9)


@pytest.mark.parametrize("override, key", [
    ("floor.roughness={rms: 1e-4, correlation_length: 0.005}", "roughness.correlation_length"),
    ("floor.joints=[{start: [0, 0], end: [1, 0], height: 1e-4, width: 0.002}]",
     "joints.0.width"),
    ("floor.joints=[{start: [1, 1], end: [1, 1], height: 1e-4, width: 0.1}]", "floor.joints.0"),
    ("floor.roughness={rms: -1e-4, correlation_length: 0.1}", "floor.roughness.rms"),
    ("floor.joints=[{start: [0, 0], end: [1, 0], height: 1e-4, width: 0.1, profile: v}]",
     "floor.joints.0.profile"),
])
def test_bad_features_are_one_line_errors_naming_the_key(override, key):
    with pytest.raises(ConfigError) as e:
        load_config(overrides=[override])
    assert key in str(e.value) and "\n" not in str(e.value)
