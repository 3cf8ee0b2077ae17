"""Tests of the uneven-floor model :mod:`flatfloor.sim.floor` and the shipped default map."""

from __future__ import annotations

import dataclasses
import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from flatfloor.config import FloorConfig
from flatfloor.errors import FloorMapError
from flatfloor.sim.floor import FloorMap, floor_gradient_nb, load_floor

DEFAULT_PNG = Path(__file__).resolve().parents[2] / "src/flatfloor/data/floors/default.png"


# ---- helpers ---------------------------------------------------------------------------------


def _grid(n: int, size: float) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) of every pixel of an n × n map, shape (n, n), image order (row 0 = +y)."""
    c = np.linspace(-size / 2, size / 2, n)
    return np.meshgrid(c, c[::-1])


def _random_map(seed: int, n: int = 9, size: float = 2.0) -> tuple[FloorMap, np.ndarray]:
    heights = np.random.default_rng(seed).uniform(0.0, 1e-3, size=(n, n))
    return FloorMap.from_array(heights, size), heights


def _nb(floor: FloorMap, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """floor_gradient_nb at each point, shape (len, 3)."""
    args = floor.kernel_args()
    pts = zip(x, y, strict=True)
    return np.array([floor_gradient_nb(*args, float(a), float(b)) for a, b in pts])


def _np(floor: FloorMap, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h = floor.height(x, y)
    gx, gy = floor.gradient(x, y)
    return np.stack([h, gx, gy], axis=-1)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _raw_png(path: Path, width: int, height: int, depth: int, colour: int) -> Path:
    """A hand-made PNG with the given IHDR (zero pixels), for cases Pillow cannot write."""
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}[colour]
    row = b"\x00" + bytes((width * channels * depth + 7) // 8)
    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    body = _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(row * height))
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + body + _chunk(b"IEND", b""))
    return path


def _png16(path: Path, values: np.ndarray) -> Path:
    Image.fromarray(np.asarray(values, dtype=np.uint16)).save(path)
    return path


# ---- the spline ------------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    sx=st.floats(-5e-3, 5e-3),
    sy=st.floats(-5e-3, 5e-3),
    n=st.sampled_from([3, 5, 9, 17]),
    seed=st.integers(0, 2**16),
)
def test_plane_has_uniform_gradient_everywhere_inside(sx: float, sy: float, n: int, seed: int):
    size = (3.0, 2.0)
    c_x = np.linspace(-1.5, 1.5, n)
    c_y = np.linspace(1.0, -1.0, n)  # row 0 = top = +y
    heights = 2e-4 + sx * c_x[None, :] + sy * c_y[:, None]
    floor = FloorMap.from_array(heights, size)
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-1.5, 1.5, 200), rng.uniform(-1.0, 1.0, 200)
    gx, gy = floor.gradient(x, y)
    np.testing.assert_allclose(gx, sx, rtol=0, atol=1e-9 * max(1.0, abs(sx)))
    np.testing.assert_allclose(gy, sy, rtol=0, atol=1e-9 * max(1.0, abs(sy)))
    np.testing.assert_allclose(floor.height(x, y), 2e-4 + sx * x + sy * y, rtol=0, atol=1e-15)


def test_spline_passes_through_pixel_values():
    floor, heights = _random_map(1, n=17, size=3.0)
    x, y = _grid(17, 3.0)
    np.testing.assert_allclose(floor.height(x, y), heights, rtol=0, atol=1e-15)
    assert floor.nx == floor.ny == 17
    assert floor.x0 == -1.5 and floor.y0 == -1.5
    assert floor.inv_dx == floor.inv_dy == pytest.approx(16 / 3.0)
    # coeffs[r + 1, c + 1] belongs to the grid point at (x0 + c dx, y0 + r dy): world order
    assert floor.coeffs.shape == (19, 19)
    assert floor.coeffs.flags.c_contiguous and floor.coeffs.dtype == np.float64


def test_gradient_and_curvature_are_continuous_across_pixel_edges():
    floor, _ = _random_map(2, n=9, size=2.0)
    dx = 2.0 / 8
    along = np.linspace(-0.9, 0.9, 7)

    def at(axis: int, across: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h, ∂h/∂x, ∂h/∂y) on the line where coordinate ``axis`` equals ``across``."""
        line = np.full_like(along, across)
        pts = (line, along) if axis == 0 else (along, line)
        gx, gy = floor.gradient(*pts)
        return floor.height(*pts), gx, gy

    for axis in (0, 1):
        for k in range(1, 8):  # the interior grid lines (pixel edges) across this axis
            e = -1.0 + k * dx
            d = 1e-9
            h_l, *g_l = at(axis, e - d)
            h_r, *g_r = at(axis, e + d)
            assert np.max(np.abs(h_r - h_l)) < 1e-10  # ≈ slope · 2d
            assert np.max(np.abs(np.subtract(g_r, g_l))) < 1e-9
            # second derivative across the edge: one-sided differences agree (C2)
            s = 1e-5
            g_m, g_0, g_p = (at(axis, e + o)[1 + axis] for o in (-s, 0.0, s))
            curvature_scale = 1e-3 / dx**2
            assert np.max(np.abs((g_p - g_0) / s - (g_0 - g_m) / s)) < 1e-3 * curvature_scale


def test_gradient_matches_finite_differences_of_height():
    floor, _ = _random_map(3, n=17, size=2.0)
    rng = np.random.default_rng(4)
    x, y = rng.uniform(-0.99, 0.99, 300), rng.uniform(-0.99, 0.99, 300)
    gx, gy = floor.gradient(x, y)
    e = 1e-6
    fx = (floor.height(x + e, y) - floor.height(x - e, y)) / (2 * e)
    fy = (floor.height(x, y + e) - floor.height(x, y - e)) / (2 * e)
    np.testing.assert_allclose(gx, fx, rtol=0, atol=1e-8)
    np.testing.assert_allclose(gy, fy, rtol=0, atol=1e-8)


def test_outside_the_map_clamps_to_the_edge():
    floor, _ = _random_map(5, n=9, size=2.0)
    y = np.linspace(-0.8, 0.8, 5)
    for x_out in (1.0 + 1e-9, 1.3, 50.0, np.inf):
        np.testing.assert_allclose(floor.height(x_out, y), floor.height(1.0, y), atol=1e-15)
        gx, gy = floor.gradient(x_out, y)
        assert np.all(gx == 0.0)
        np.testing.assert_allclose(gy, floor.gradient(1.0, y)[1], atol=1e-15)
        np.testing.assert_allclose(floor.height(-x_out, y), floor.height(-1.0, y), atol=1e-15)
    # beyond a corner: the corner's height, no slope
    assert floor.height(7.0, -9.0) == pytest.approx(floor.height(1.0, -1.0), abs=1e-15)
    assert floor.gradient(7.0, -9.0) == (0.0, 0.0)


def test_shapes_and_scalars():
    floor, _ = _random_map(6)
    assert isinstance(floor.height(0.1, 0.2), float)
    gx, gy = floor.gradient(0.1, 0.2)
    assert isinstance(gx, float) and isinstance(gy, float)
    h = floor.height(np.zeros((3, 1)), np.zeros(4))
    assert h.shape == (3, 4)
    assert floor.gradient([0.0, 0.1], 0.3)[0].shape == (2,)
    assert np.isnan(floor.height(np.nan, 0.0)) and np.all(np.isnan(floor.gradient(0.0, np.nan)))
    assert all(np.isnan(v) for v in floor_gradient_nb(*floor.kernel_args(), np.nan, 0.0))


def test_flat_floor():
    flat = FloorMap.flat_floor()
    assert flat.flat
    assert flat.height(3.0, -2.0) == 0.0
    assert flat.gradient(np.arange(3.0), 1.0)[0].tolist() == [0.0, 0.0, 0.0]
    args = flat.kernel_args()
    assert args[-1] == 1 and isinstance(args[-1], int)
    assert floor_gradient_nb(*args, 1.0, 2.0) == (0.0, 0.0, 0.0)


def test_map_is_immutable():
    floor, _ = _random_map(7)
    with pytest.raises(dataclasses.FrozenInstanceError):
        floor.x0 = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        floor.coeffs[0, 0] = 1.0


# ---- numba kernel vs numpy -------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    nx=st.integers(2, 12),
    ny=st.integers(2, 12),
    sx=st.floats(0.5, 10.0),
    sy=st.floats(0.5, 10.0),
    seed=st.integers(0, 2**16),
)
def test_numba_kernel_matches_numpy(nx: int, ny: int, sx: float, sy: float, seed: int):
    rng = np.random.default_rng(seed)
    floor = FloorMap.from_array(rng.uniform(-1e-3, 1e-3, (ny, nx)), (sx, sy))
    # random points, inside and well outside the map, plus grid lines, edges and corners
    x = np.concatenate([rng.uniform(-sx, sx, 40), [-sx / 2, sx / 2, 0.0, -sx / 2, sx]])
    y = np.concatenate([rng.uniform(-sy, sy, 40), [sy / 2, -sy / 2, 0.0, -sy, sy / 2]])
    np.testing.assert_allclose(_nb(floor, x, y), _np(floor, x, y), rtol=0, atol=1e-12)


def test_numba_kernel_matches_numpy_on_default_map():
    floor = load_floor(FloorConfig(map="default"))
    rng = np.random.default_rng(8)
    x, y = rng.uniform(-6.0, 6.0, 2000), rng.uniform(-6.0, 6.0, 2000)
    np.testing.assert_allclose(_nb(floor, x, y), _np(floor, x, y), rtol=0, atol=1e-12)


# ---- the shipped default map -----------------------------------------------------------------


@pytest.fixture(scope="module")
def default_floor() -> FloorMap:
    return load_floor(FloorConfig(map="default"))


@pytest.fixture(scope="module")
def area_grid(default_floor: FloorMap) -> tuple[np.ndarray, ...]:
    x, y = np.meshgrid(np.linspace(-2.4, 2.4, 481), np.linspace(-4.5, 4.5, 901))
    h = default_floor.height(x, y)
    gx, gy = default_floor.gradient(x, y)
    return x, y, h, np.hypot(gx, gy)


def test_default_map_file():
    with Image.open(DEFAULT_PNG) as img:
        assert img.size == (513, 513)
        assert img.mode in ("I;16", "I;16B", "I")
    with DEFAULT_PNG.open("rb") as f:
        assert f.read(26)[24] == 16  # IHDR bit depth


def test_default_map_loads(default_floor: FloorMap):
    assert not default_floor.flat
    assert (default_floor.nx, default_floor.ny) == (513, 513)
    assert default_floor.size == pytest.approx((9.0, 9.0))


def test_default_map_peak_to_peak_and_slopes(default_floor: FloorMap, area_grid):
    _, _, h, slope = area_grid
    assert h.max() - h.min() == pytest.approx(0.8e-3, rel=0.01)
    assert slope.max() < 3e-3
    # between the maximum (1.75, 1.5) and the minimum (0.5, 1.5): slopes of order 1e-3
    xl = np.linspace(0.5, 1.75, 101)
    gx = default_floor.gradient(xl, np.full_like(xl, 1.5))[0]
    assert 3e-4 < np.mean(gx) < 2e-3
    # outside the area: medium height
    out = default_floor.height(np.array([-4.0, 3.0, 4.5, -2.8]), np.array([0.0, -3.0, 4.0, 1.5]))
    np.testing.assert_allclose(out, 0.4e-3, atol=1e-8)


@pytest.mark.parametrize(
    ("cx", "cy", "kind"), [(1.75, 1.5, "max"), (0.5, 1.5, "min"), (0.0, 2.0, "min")]
)
def test_default_map_features(default_floor: FloorMap, area_grid, cx: float, cy: float, kind: str):
    x, y, h, _ = area_grid
    near = np.hypot(x - cx, y - cy) <= 0.3
    hood = np.where(near, h, np.nan)
    i = np.nanargmax(hood) if kind == "max" else np.nanargmin(hood)
    assert np.hypot(x.flat[i] - cx, y.flat[i] - cy) <= 0.03
    h_feature = default_floor.height(cx, cy)
    extreme = np.nanmax(hood) if kind == "max" else np.nanmin(hood)
    assert abs(h_feature - extreme) < 1e-8
    assert np.hypot(*default_floor.gradient(cx, cy)) < 1e-5


def test_default_map_script_is_deterministic(tmp_path: Path):
    from runpy import run_path

    script = DEFAULT_PNG.with_name("make_default_floor.py")
    main = run_path(str(script))["main"]
    out = tmp_path / "again.png"
    assert main([str(out)]) == 0
    assert out.read_bytes() == DEFAULT_PNG.read_bytes()


# ---- PNG files -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("corner", "x_sign", "y_sign"),
    [("top-left", -1, 1), ("top-right", 1, 1), ("bottom-left", -1, -1), ("bottom-right", 1, -1)],
)
def test_image_axis_convention(tmp_path: Path, corner: str, x_sign: int, y_sign: int):
    img = np.zeros((9, 9), dtype=np.uint8)
    rows = slice(0, 3) if corner.startswith("top") else slice(6, 9)
    cols = slice(0, 3) if corner.endswith("left") else slice(6, 9)
    img[rows, cols] = 255
    path = tmp_path / "corner.png"
    Image.fromarray(img).save(path)
    floor = FloorMap.from_png(path, 2.0, 1e-3)
    # the block's centre pixel is at (±0.75, ±0.75) m; the spline passes through it
    assert floor.height(x_sign * 0.75, y_sign * 0.75) == pytest.approx(1e-3, abs=1e-15)
    assert floor.height(-x_sign * 0.75, y_sign * 0.75) == pytest.approx(0.0, abs=1e-15)
    assert floor.height(x_sign * 0.75, -y_sign * 0.75) == pytest.approx(0.0, abs=1e-15)
    assert floor.height(-x_sign * 0.75, -y_sign * 0.75) == pytest.approx(0.0, abs=1e-15)


def test_8_and_16_bit_give_the_same_heights(tmp_path: Path):
    v8 = np.random.default_rng(9).integers(0, 256, size=(17, 17), dtype=np.uint8)
    p8, p16 = tmp_path / "eight.png", tmp_path / "sixteen.png"
    Image.fromarray(v8).save(p8)
    _png16(p16, v8.astype(np.uint16) * 257)
    with Image.open(p8) as a, Image.open(p16) as b:
        assert a.mode == "L" and b.mode.startswith("I")
    f8 = FloorMap.from_png(p8, 4.0, 8e-4)
    f16 = FloorMap.from_png(p16, 4.0, 8e-4)
    assert np.array_equal(f8.coeffs, f16.coeffs)
    x, y = _grid(17, 4.0)
    np.testing.assert_allclose(f8.height(x, y), v8 / 255 * 8e-4, rtol=0, atol=1e-18)


def test_png_size_pair_and_height_range(tmp_path: Path):
    ramp = np.tile(np.arange(5) * 16000, (5, 1))  # a plane rising along +x
    path = _png16(tmp_path / "ramp.png", ramp)
    floor = FloorMap.from_png(path, (2.0, 1.0), 1e-3)
    assert floor.size == pytest.approx((2.0, 1.0))
    top = 64000 / 65535 * 1e-3
    assert floor.gradient(0.3, 0.1) == pytest.approx((top / 2.0, 0.0), abs=1e-15)
    assert floor.height(1.0, 0.0) == pytest.approx(top, abs=1e-15)


def _missing(p: Path) -> Path:
    return p / "nope.png"


def _directory(p: Path) -> Path:
    (p / "dir.png").mkdir()
    return p / "dir.png"


def _text(p: Path) -> Path:
    (p / "text.png").write_text("a height map, honest\n")
    return p / "text.png"


def _jpeg(p: Path) -> Path:
    Image.fromarray(np.zeros((9, 9), np.uint8)).save(p / "photo.png", format="JPEG")
    return p / "photo.png"


def _noise16(p: Path, name: str) -> Path:
    rng = np.random.default_rng(10)
    return _png16(p / name, rng.integers(0, 65536, size=(65, 65)))


def _truncated(p: Path) -> Path:
    path = _noise16(p, "cut.png")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _truncated_header(p: Path) -> Path:
    path = _noise16(p, "stub.png")
    path.write_bytes(path.read_bytes()[:20])
    return path


def _bad_crc(p: Path) -> Path:
    path = _noise16(p, "crc.png")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


def _pil(mode: str, w: int, h: int, name: str) -> Callable[[Path], Path]:
    def make(p: Path) -> Path:
        Image.new(mode, (w, h)).save(p / name)
        return p / name

    return make


def _raw(w: int, h: int, depth: int, colour: int, name: str) -> Callable[[Path], Path]:
    return lambda p: _raw_png(p / name, w, h, depth, colour)


BAD_PNGS = [
    ("missing", _missing, "no such file"),
    ("directory", _directory, "not a file"),
    ("text", _text, "not a PNG"),
    ("jpeg", _jpeg, "not a PNG"),
    ("truncated", _truncated, "corrupt or truncated"),
    ("truncated-header", _truncated_header, "corrupt or truncated"),
    ("bad-crc", _bad_crc, "corrupt or truncated"),
    ("not-square", _pil("L", 513, 300, "wide.png"), "is 513×300 px; a height map must be square"),
    ("side-512", _pil("L", 512, 512, "even.png"), "is 512×512 px; the side must be 2^N+1 px"),
    ("side-2", _pil("L", 2, 2, "two.png"), "the side must be 2^N+1 px"),
    ("side-1", _pil("L", 1, 1, "one.png"), "the side must be 2^N+1 px"),
    ("rgb", _pil("RGB", 9, 9, "rgb.png"), "must be grayscale"),
    ("rgba", _pil("RGBA", 9, 9, "rgba.png"), "must be grayscale"),
    ("palette", _pil("P", 9, 9, "palette.png"), "must be grayscale"),
    ("gray-alpha", _pil("LA", 9, 9, "la.png"), "must be grayscale"),
    ("rgb16", _raw(9, 9, 16, 2, "rgb16.png"), "must be grayscale"),
    ("1-bit", _pil("1", 9, 9, "bits.png"), "1-bit"),
    ("4-bit", _raw(9, 9, 4, 0, "nibbles.png"), "4-bit"),
]


@pytest.mark.parametrize(("case", "make", "fragment"), BAD_PNGS, ids=[c[0] for c in BAD_PNGS])
def test_bad_png_gives_one_line_error_naming_the_file(
    tmp_path: Path, case: str, make: Callable[[Path], Path], fragment: str
):
    path = make(tmp_path)
    with pytest.raises(FloorMapError) as info:
        FloorMap.from_png(path, 9.0, 8e-4)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    assert fragment in message


@pytest.mark.parametrize(
    "size", [0.0, -1.0, np.nan, np.inf, (1.0, 0.0), (1.0,), (1, 2, 3), "9", True, None]
)
def test_bad_size(size):
    with pytest.raises(FloorMapError) as info:
        FloorMap.from_array(np.zeros((3, 3)), size)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "heights",
    [
        np.zeros(5),
        np.zeros((1, 5)),
        np.array([[0.0, np.nan], [0, 0]]),
        np.full((3, 3), np.inf),
        np.zeros((3, 3), complex),
        np.array([["a", "b"], ["c", "d"]]),
    ],
)
def test_bad_heights(heights):
    with pytest.raises(FloorMapError):
        FloorMap.from_array(heights, 1.0)


def test_bad_height_range(tmp_path: Path):
    path = _png16(tmp_path / "ok.png", np.zeros((3, 3)))
    with pytest.raises(FloorMapError, match="height range"):
        FloorMap.from_png(path, 1.0, -1e-3)


# ---- load_floor ------------------------------------------------------------------------------


def test_load_floor_flat_and_paths(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    assert load_floor(FloorConfig(map="flat")).flat
    sub = tmp_path / "maps"
    sub.mkdir()
    v = np.random.default_rng(11).integers(0, 65536, size=(5, 5))
    path = _png16(sub / "mine.png", v)
    cfg = FloorConfig(map="maps/mine.png", size=2.0, height_range=1e-3)
    from_base = load_floor(cfg, base_dir=tmp_path)
    monkeypatch.chdir(tmp_path)
    from_cwd = load_floor(cfg)
    absolute = load_floor(FloorConfig(map=str(path), size=2.0, height_range=1e-3), base_dir=sub)
    for floor in (from_base, from_cwd, absolute):
        assert np.array_equal(floor.coeffs, from_base.coeffs)
    x, y = _grid(5, 2.0)
    np.testing.assert_allclose(from_cwd.height(x, y), v / 65535 * 1e-3, rtol=0, atol=1e-18)
    with pytest.raises(FloorMapError, match="no such file"):
        load_floor(FloorConfig(map="maps/other.png"), base_dir=tmp_path)
