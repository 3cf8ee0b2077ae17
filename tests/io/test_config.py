"""Configuration: typed sections, overrides, and errors that name the key."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from flatfloor.config import Config, load_config, parse_override
from flatfloor.errors import ConfigError


def test_defaults_are_the_esa_platform():
    cfg = load_config()
    assert cfg.platform.mass == 221.67
    assert cfg.platform.inertia == 12.223
    assert cfg.sensors.sigma_angular_velocity == pytest.approx(math.radians(0.5))
    assert cfg.plant == cfg.plant.model_validate(cfg.platform.model_dump())


def test_esa_yaml_loads_and_matches_defaults():
    cfg = load_config(["configs/esa_platform.yaml"])
    d = load_config()
    for key in ("mass", "inertia", "wheel_inertia", "radius", "thruster_force", "thruster_arm"):
        assert getattr(cfg.platform, key) == getattr(d.platform, key)
    assert cfg.floor.map == "default"


def test_plant_defaults_to_platform_key_by_key():
    cfg = load_config(overrides=["platform.mass=200", "plant.inertia=13.0"])
    assert cfg.plant.mass == 200.0
    assert cfg.plant.inertia == 13.0
    assert cfg.platform.inertia == 12.223


def test_set_parses_yaml_values():
    cfg = load_config(
        overrides=["plant.failed_thrusters=[1, 3]", "floor.size=[9, 10]", "seed=7"]
    )
    assert cfg.plant.failed_thrusters == [1, 3]
    assert cfg.floor.size == (9.0, 10.0)
    assert cfg.seed == 7


def test_files_apply_in_order(tmp_path):
    a = tmp_path / "a.yaml"
    b = tmp_path / "b.yaml"
    a.write_text("platform: {mass: 100}\nsensors: {rate: 20}\n")
    b.write_text("platform: {mass: 150}\n")
    cfg = load_config([a, b], ["sensors.latency=0.02"])
    assert (cfg.platform.mass, cfg.sensors.rate, cfg.sensors.latency) == (150, 20, 0.02)


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("platform.mas=3", "unknown key platform.mas (did you mean 'mass'?)"),
        ("plantt.mass=3", "unknown section plantt (did you mean 'plant'?)"),
        ("platform.mass=heavy", "platform.mass"),
        ("platform.mass='3'", "platform.mass"),
        ("platform.mass=-1", "platform.mass"),
        ("platform.mass=0", "platform.mass"),
        ("platform.inertia=.nan", "platform.inertia"),
        ("sensors.sigma_position=.inf", "sensors.sigma_position"),
        ("plant.thruster_force_scale=[1, 1]", "plant.thruster_force_scale: expected 8"),
        ("plant.failed_thrusters=[9]", "no thruster 9"),
        ("platform.thrusters=[{position: [0, 0], direction: [0, 0]}]", "direction"),
        ("sim.dt=0.01", "sim.dt"),
        (
            "platform.thrusters=[{position: [0.3, 0], direction: [0, 1]},"
            " {position: [-0.3, 0], direction: [0, 1]}, {position: [0, 0.3], direction: [1, 0]}]",
            "cannot push the platform in every direction",
        ),
        ("seed=1.5", "seed"),
        ("floor.contact=double", "floor.contact"),
    ],
)
def test_bad_values_name_the_key_on_one_line(override, fragment):
    with pytest.raises(ConfigError) as e:
        load_config(overrides=[override])
    msg = str(e.value)
    assert fragment in msg
    assert "\n" not in msg


def test_bad_yaml_file_names_file_and_line(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("platform:\n  mass: [1,\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml line \d+"):
        load_config([f])


def test_missing_file_is_one_line(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config([tmp_path / "none.yaml"])


def test_malformed_override():
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_override("platform.mass")


@given(st.floats(min_value=1.0, max_value=1e4, allow_nan=False), st.integers(0, 2**31))
def test_valid_overrides_round_trip(mass, seed):
    cfg = load_config(overrides=[f"platform.mass={mass!r}", f"seed={seed}"])
    assert cfg.platform.mass == mass and cfg.seed == seed
    assert Config.model_validate(cfg.model_dump()) == cfg
