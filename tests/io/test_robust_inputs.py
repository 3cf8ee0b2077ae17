"""Property tests and a fixed-budget fuzz run: bad input is a one-line error, never a crash."""

import io
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from flatfloor.commands.plan import parse_state
from flatfloor.config import load_config
from flatfloor.errors import ConfigError, FlatfloorError, FloorMapError
from flatfloor.sim.floor import FloorMap, load_floor

KEYS = [
    "platform.mass", "platform.inertia", "platform.radius", "platform.thruster_force",
    "plant.mass", "plant.valve_delay", "plant.thruster_force_scale", "plant.failed_thrusters",
    "floor.size", "floor.height_range", "floor.area", "sensors.rate", "sensors.latency",
    "sensors.sigma_position", "sensors.dropout_probability", "controller.rate",
    "planner.knots", "scenario.initial_state", "scenario.duration", "sim.dt", "seed",
    "platform.thrusters", "sensors.fault_schedule", "plant.fault_schedule",
]
values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10, 10**6),
    st.text(max_size=12),
    st.booleans(),
    st.none(),
    st.lists(st.floats(-5, 5), max_size=9),
    st.lists(st.integers(-2, 9), max_size=4),
)


def yaml_of(v) -> str:
    if isinstance(v, float) and math.isnan(v):
        return ".nan"
    if isinstance(v, float) and math.isinf(v):
        return ".inf" if v > 0 else "-.inf"
    if isinstance(v, str):
        return repr(v)
    if v is None:
        return "null"
    if isinstance(v, list):
        return "[" + ", ".join(yaml_of(x) for x in v) + "]"
    return str(v).lower() if isinstance(v, bool) else repr(v)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(KEYS), values), min_size=1, max_size=4))
def test_any_override_gives_a_config_or_a_one_line_error(overrides):
    try:
        cfg = load_config(overrides=[f"{k}={yaml_of(v)}" for k, v in overrides])
    except ConfigError as e:
        assert "\n" not in str(e) and str(e)
    else:
        assert cfg.platform.mass > 0 and math.isfinite(cfg.plant.mass)


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=60),
                 st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=9).map(
                     lambda xs: ",".join(repr(x) for x in xs))))
def test_any_state_text_parses_or_is_a_one_line_error(text):
    try:
        x = parse_state(text, "--from")
    except FlatfloorError as e:
        assert "\n" not in str(e) and "--from" in str(e)
    else:
        assert x.shape == (7,) and np.isfinite(x).all()


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 70), st.integers(1, 70),
    st.sampled_from(["L", "I;16", "RGB", "LA", "P", "1", "F", "I"]),
)
def test_any_image_loads_or_is_a_one_line_error(tmp_path_factory, w, h, mode):
    path = tmp_path_factory.mktemp("maps") / "m.png"
    try:
        Image.new(mode, (w, h)).save(path)
    except OSError:
        return  # Pillow cannot write that mode as PNG
    try:
        fm = FloorMap.from_png(path, 9.0, 0.001)
    except FloorMapError as e:
        assert "\n" not in str(e) and "m.png" in str(e)
    else:
        assert w == h and ((w - 1) & (w - 2)) == 0 and np.isfinite(fm.height(0.0, 0.0))


def test_fuzz_height_map_loader_with_a_fixed_budget(tmp_path, mutated):
    """Random byte mutations of a valid map: every one loads or fails with a FloorMapError."""
    buf = io.BytesIO()
    Image.fromarray(np.linspace(0, 60000, 33 * 33).reshape(33, 33).astype(np.uint16)).save(
        buf, format="PNG"
    )
    good = buf.getvalue()
    rng = np.random.default_rng(1234)
    path = tmp_path / "fuzz.png"
    outcomes = {"loaded": 0, "rejected": 0}
    for _ in range(300):
        path.write_bytes(mutated(good, rng, max_edits=7))
        try:
            FloorMap.from_png(path, 9.0, 0.001)
            outcomes["loaded"] += 1
        except FloorMapError as e:
            assert "\n" not in str(e)
            outcomes["rejected"] += 1
    assert outcomes["rejected"] > 0 and sum(outcomes.values()) == 300


def test_default_map_survives_the_loader():
    cfg = load_config(overrides=["floor.map=default"]).floor
    assert load_floor(cfg).nx == 513


@pytest.mark.parametrize("bad", ["1,2,3", "a,b,c,d,e,f,g", "1,2,3,4,5,6,nan", "", "1,,2,3,4,5,6"])
def test_state_examples(bad):
    with pytest.raises(FlatfloorError):
        parse_state(bad, "--to")
