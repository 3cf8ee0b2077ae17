"""Configuration: typed sections, overrides, and errors that name the key."""

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flatfloor.config import (
    PLUGIN_TAG,
    ROLE_TYPES,
    Config,
    ControllerConfig,
    ControllerPluginConfig,
    KalmanConfig,
    ModulatorConfig,
    ModulatorPluginConfig,
    ObserverConfig,
    ObserverPluginConfig,
    PWMConfig,
    PWPFConfig,
    TrackerConfig,
    TVLQRConfig,
    WrenchSigmaDeltaConfig,
    build_config,
    config_to_dict,
    load_config,
    parse_override,
    section_keys,
)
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


# ----------------------------------------------------------------------------- role sections
# controller, modulator and observer: the keys of a section are those of its type

TODAY_DEFAULTS = {
    "controller": {
        "flatfloor.control.tracker:Tracker": {
            "rate": 10.0, "q": None, "r": None, "qf": None, "max_position_error": 0.02,
            "max_heading_error_deg": 3.0, "max_velocity_error": 0.1,
            "max_angular_rate_error_deg": 10.0, "max_wheel_speed_error": 31.4,
            "max_thrust": None, "max_wheel_torque": None, "wheel_first": True,
            "max_thruster_torque": 1.0, "disturbance_time_constant": 5.0,
            "disturbance_torque_time_constant": 5.0, "owed_impulse": True,
            "owed_impulse_time_constant": 5.0, "fault_detection": True,
            "replan_horizon": 5.0, "replan_lead": 0.05, "replan_period": 1.0, "replan_knots": 11,
        },
        "flatfloor.control.tvlqr:TVLQR": {
            "rate": 10.0, "q": None, "r": None, "qf": None, "max_position_error": 0.02,
            "max_heading_error_deg": 3.0, "max_velocity_error": 0.05,
            "max_angular_rate_error_deg": 10.0, "max_wheel_speed_error": 31.4,
            "max_thrust": None, "max_wheel_torque": None,
        },
    },
    "modulator": {
        "wrench_sigma_delta": {"min_on": 0.1, "min_off": 0.2, "firing_cost": 1.5,
                               "fuel_cost": 0.0, "body_torque_scale": 1.0,
                               "thruster_torque_scale": 1.0},
        "sigma_delta": {"min_on": 0.1, "min_off": 0.2},
        "pwpf": {"min_on": 0.1, "min_off": 0.2, "pwpf_gain": 16.0, "pwpf_time_constant": 1.0,
                 "pwpf_on": 0.5, "pwpf_off": 0.1},
        "pwm": {"min_on": 0.1, "min_off": 0.2, "pwm_window": 1.0},
    },
    "observer": {
        "flatfloor.control.observer:KalmanFilter": {
            "accel_noise": 0.01, "angular_accel_noise": 0.001, "thruster_force_error": 0.05,
            "wheel_torque_noise": 0.005, "gate_probability": 1e-6, "soft_gate": 10.0,
            "history": 1.0, "max_rejections": 10,
        },
    },
}
"""Every built-in type's keys and defaults (user contracts: they must not change)."""

PLUGIN_SHARED = {"controller": {"rate": 10.0}, "modulator": {"min_on": 0.1, "min_off": 0.2},
                 "observer": {}}

BUILTIN_CASES = [(s, t) for s, types in TODAY_DEFAULTS.items() for t in types]


def error(overrides, files=()):
    with pytest.raises(ConfigError) as e:
        load_config(list(files), overrides)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_the_default_types_stay_the_defaults():
    cfg = load_config()
    assert cfg.controller.type == "flatfloor.control.tracker:Tracker"
    assert cfg.modulator.type == "wrench_sigma_delta"
    assert cfg.observer.type == "flatfloor.control.observer:KalmanFilter"
    assert (ControllerConfig, ModulatorConfig, ObserverConfig) == (
        TrackerConfig, WrenchSigmaDeltaConfig, KalmanConfig)
    assert {s: r.default for s, r in ROLE_TYPES.items()} == {
        s: next(iter(types)) for s, types in TODAY_DEFAULTS.items()}


@pytest.mark.parametrize("section", ROLE_TYPES)
def test_the_union_of_a_role_section_is_tagged_by_its_types(section):
    from typing import get_args

    from pydantic import Tag

    role = ROLE_TYPES[section]
    members = get_args(Config.model_fields[section].annotation)
    tagged = {next(m.tag for m in get_args(a)[1:] if isinstance(m, Tag)): get_args(a)[0]
              for a in members}
    assert tagged == role.models
    assert [role.tag(n) for n in role.names] == role.names
    assert role.tag("mypkg:Anything") == role.tag("not a type") == PLUGIN_TAG


@pytest.mark.parametrize("section, type_name", BUILTIN_CASES)
def test_each_built_in_type_keeps_its_keys_and_defaults(section, type_name):
    cfg = getattr(load_config(overrides=[f"{section}.type={type_name}"]), section)
    assert cfg.model_dump() == {"type": type_name, **TODAY_DEFAULTS[section][type_name]}
    # readers of the flat keys keep working for the matching type
    for key, value in TODAY_DEFAULTS[section][type_name].items():
        assert getattr(cfg, key) == value


@pytest.mark.parametrize("section", ROLE_TYPES)
def test_a_plugin_type_has_the_shared_keys_and_free_params(section):
    cfg = getattr(load_config(overrides=[f"{section}.type=mypkg.mod:Mine"]), section)
    assert cfg.model_dump() == {"type": "mypkg.mod:Mine", **PLUGIN_SHARED[section], "params": {}}
    own = {k for t in TODAY_DEFAULTS[section].values() for k in t} - set(PLUGIN_SHARED[section])
    assert not any(hasattr(cfg, k) for k in own)


@pytest.mark.parametrize(
    "overrides, expected",
    [
        (["modulator.pwm_window=2"],
         "modulator.pwm_window: not a key of modulator type 'wrench_sigma_delta' (it belongs to "
         "'pwm')"),
        (["modulator.type=pwm", "modulator.pwpf_gain=2"],
         "modulator.pwpf_gain: not a key of modulator type 'pwm' (it belongs to 'pwpf')"),
        (["modulator.type=flatfloor.control.modulators:SigmaDelta", "modulator.pwpf_on=0.4"],
         "modulator.pwpf_on: not a key of modulator type "
         "'flatfloor.control.modulators:SigmaDelta' (it belongs to 'pwpf')"),
        (["modulator.params={a: 1}"],
         "modulator.params: not a key of modulator type 'wrench_sigma_delta' (it belongs to "
         "plug-in types 'package.module:Class' / 'path/file.py:Class')"),
        (["modulator.type=mine.py:Bang", "modulator.pwm_window=2"],
         "modulator.pwm_window: not a key of modulator type 'mine.py:Bang' (it belongs to "
         "'pwm')"),
        (["controller.type=mypkg:Ctrl", "controller.q=[1, 2]"],
         "controller.q: not a key of controller type 'mypkg:Ctrl' (it belongs to "
         "'flatfloor.control.tracker:Tracker' and 'flatfloor.control.tvlqr:TVLQR')"),
        (["controller.params={gain: 2}"],
         "controller.params: not a key of controller type 'flatfloor.control.tracker:Tracker' "
         "(it belongs to plug-in types 'package.module:Class' / 'path/file.py:Class')"),
        (["observer.type=obs.py:Mine", "observer.soft_gate=2"],
         "observer.soft_gate: not a key of observer type 'obs.py:Mine' (it belongs to "
         "'flatfloor.control.observer:KalmanFilter')"),
    ],
)
def test_a_key_of_another_type_names_the_type_it_belongs_to(overrides, expected):
    assert error(overrides) == f"--set: {expected}"


@pytest.mark.parametrize("section, type_name", [*BUILTIN_CASES, *(
    (s, "mypkg:Mine") for s in ROLE_TYPES)])
def test_every_key_of_another_type_is_an_error_naming_its_type(section, type_name):
    role = ROLE_TYPES[section]
    mine = role.models[role.tag(type_name)].model_fields
    foreign = [k for k in role.keys() if k not in mine]
    assert foreign
    for key in foreign:
        owners = [t for t, m in role.models.items() if key in m.model_fields]
        msg = error([f"{section}.type={type_name}", f"{section}.{key}=1"])
        assert msg.startswith(
            f"--set: {section}.{key}: not a key of {section} type {type_name!r} (it belongs to ")
        for owner in owners:
            assert (repr(owner) if owner != PLUGIN_TAG else "plug-in types") in msg


@pytest.mark.parametrize(
    "overrides, expected",
    [
        (["controller.max_postion_error=0.1"],
         "unknown key controller.max_postion_error (did you mean 'max_position_error'?)"),
        (["controller.rat=20"], "unknown key controller.rat (did you mean 'rate'?)"),
        (["modulator.min_onn=0.1"], "unknown key modulator.min_onn (did you mean 'min_on'?)"),
        (["modulator.type=pwpf", "modulator.pwpf_gian=3"],
         "unknown key modulator.pwpf_gian (did you mean 'pwpf_gain'?)"),
        (["modulator.type=pwm", "modulator.pwm_widow=3"],
         "unknown key modulator.pwm_widow (did you mean 'pwm_window'?)"),
        (["modulator.pwm_windw=3"],
         "unknown key modulator.pwm_windw (did you mean 'pwm_window'? it belongs to 'pwm')"),
        (["observer.accel_nosie=0.1"],
         "unknown key observer.accel_nosie (did you mean 'accel_noise'?)"),
        (["controller.type=mypkg:Ctrl", "controller.gain=3"],
         "unknown key controller.gain (a plug-in's own settings go under controller.params)"),
    ],
)
def test_a_misspelt_key_of_each_type_names_the_key(overrides, expected):
    assert error(overrides) == f"--set: {expected}"


@pytest.mark.parametrize("section, type_name", BUILTIN_CASES)
def test_every_misspelt_key_of_a_built_in_type_is_an_unknown_key(section, type_name):
    for key in TODAY_DEFAULTS[section][type_name]:
        bad = key + "_"
        msg = error([f"{section}.type={type_name}", f"{section}.{bad}=1"])
        assert msg.startswith(f"--set: unknown key {section}.{bad}")


def test_the_error_names_the_file_and_the_type_it_names(tmp_path):
    f = tmp_path / "mod.yaml"
    f.write_text("modulator:\n  type: pwm\n  pwm_window: 2.0\n  pwpf_off: 0.2\n")
    with pytest.raises(ConfigError) as e:
        load_config([f])
    assert str(e.value) == (
        f"{f}: modulator.pwpf_off: not a key of modulator type 'pwm' (it belongs to 'pwpf')")


@pytest.mark.parametrize(
    "override, expected",
    [
        ("modulator.type=bang_bang", "--set: modulator.type: must be one of "
         "'wrench_sigma_delta', 'sigma_delta', 'pwpf', 'pwm', or a plug-in "
         "'package.module:Class' / 'path/file.py:Class' (got 'bang_bang')"),
        ("modulator.type=PWM", "did you mean 'pwm'?"),
        ("controller.type=lqr", "--set: controller.type: must be one of "
         "'flatfloor.control.tracker:Tracker', 'flatfloor.control.tvlqr:TVLQR', or a plug-in "
         "'package.module:Class' / 'path/file.py:Class' (got 'lqr')"),
        ("observer.type=kalman", "--set: observer.type: must be "
         "'flatfloor.control.observer:KalmanFilter' or a plug-in"),
        ("observer.type=3", "--set: observer.type: Input should be a valid string (got 3)"),
        ("controller=3", "--set: controller: must be a mapping of keys (got 3)"),
    ],
)
def test_a_type_that_is_neither_built_in_nor_a_plugin_names_the_choices(override, expected):
    assert expected in error([override])


def test_set_type_selects_the_type_and_its_keys():
    cfg = load_config(overrides=["modulator.type=pwpf", "modulator.pwpf_gain=8"])
    assert isinstance(cfg.modulator, PWPFConfig) and cfg.modulator.pwpf_gain == 8.0
    cfg = load_config(overrides=["modulator.pwm_window=3", "modulator.type=pwm"])
    assert isinstance(cfg.modulator, PWMConfig) and cfg.modulator.pwm_window == 3.0
    cfg = load_config(overrides=["controller.rate=20", "controller.q=[1, 1, 1, 1, 1, 1, 1]"])
    assert (cfg.controller.rate, cfg.controller.q) == (20.0, [1.0] * 7)


def test_a_later_layer_that_changes_the_type_drops_the_keys_of_the_previous_one(tmp_path):
    f = tmp_path / "pwm.yaml"
    f.write_text("modulator:\n  type: pwm\n  pwm_window: 2.0\n  min_on: 0.3\n")
    assert load_config([f]).modulator == PWMConfig(pwm_window=2.0, min_on=0.3)
    # --set modulator.type=pwpf over a file written for pwm: the shared keys stay
    cfg = load_config([f], ["modulator.type=pwpf", "modulator.pwpf_gain=8"])
    assert cfg.modulator == PWPFConfig(min_on=0.3, pwpf_gain=8.0)
    # a second file does the same
    g = tmp_path / "pwpf.yaml"
    g.write_text("modulator:\n  type: pwpf\n  pwpf_on: 0.6\n")
    assert load_config([f, g]).modulator == PWPFConfig(min_on=0.3, pwpf_on=0.6)
    # ... but a key of another type given with the new type is still an error
    assert error(["modulator.type=pwpf", "modulator.pwm_window=2"], [f]) == (
        f"{f} / --set: modulator.pwm_window: not a key of modulator type 'pwpf' "
        "(it belongs to 'pwm')")
    # a misspelt key is never dropped
    f.write_text("modulator:\n  type: pwm\n  pwm_widow: 2.0\n")
    assert "unknown key modulator.pwm_widow" in error(["modulator.type=pwpf"], [f])
    # keys given before the type that are keys of the new type stay
    cfg = load_config(overrides=["modulator.pwm_window=3", "modulator.type=pwm"])
    assert cfg.modulator == PWMConfig(pwm_window=3.0)


def test_a_full_config_dump_takes_another_type_by_set():
    """The API runs a config as the dump of its model with ``--set`` on top."""
    base = config_to_dict(load_config(overrides=["controller.q=[1, 1, 1, 1, 1, 1, 1]"]))
    cfg = load_config([], ["controller.type=mypkg:Ctrl", "controller.params={k: 1}",
                           "modulator.type=pwm", "observer.type=obs.py:Blend"], base=base)
    assert cfg.controller == ControllerPluginConfig(type="mypkg:Ctrl", params={"k": 1})
    assert cfg.modulator == PWMConfig()
    assert cfg.observer == ObserverPluginConfig(type="obs.py:Blend")
    back = load_config([], ["controller.type=flatfloor.control.tvlqr:TVLQR"],
                       base=config_to_dict(cfg))
    assert back.controller == TVLQRConfig()
    assert base["controller"]["q"] == [1.0] * 7  # the caller's mapping is left as it was


def test_plugin_params_pass_through_unchecked():
    params = {"gain": 2.5, "names": ["a", "b"], "nested": {"k": [1, 2.0, None]}, "on": True}
    cfg = build_config({
        "controller": {"type": "mypkg.ctrl:Mine", "rate": 20.0, "params": params},
        "modulator": {"type": "plugins/bang.py:Bang", "min_on": 0.3, "params": {"x": 1}},
        "observer": {"type": "obs:Blend", "params": {"position_gain": 0.6}},
    })
    assert isinstance(cfg.controller, ControllerPluginConfig)
    assert (cfg.controller.params, cfg.controller.rate) == (params, 20.0)
    assert isinstance(cfg.modulator, ModulatorPluginConfig)
    assert (cfg.modulator.params, cfg.modulator.min_on, cfg.modulator.min_off) == ({"x": 1}, 0.3,
                                                                                   0.2)
    assert isinstance(cfg.observer, ObserverPluginConfig)
    assert cfg.observer.params == {"position_gain": 0.6}
    assert config_to_dict(cfg)["controller"]["params"] == params
    assert build_config(config_to_dict(cfg)) == cfg


@pytest.mark.parametrize("section, type_name", [*BUILTIN_CASES, *(
    (s, "mypkg:Mine") for s in ROLE_TYPES)])
def test_config_to_dict_round_trips_through_build_config(section, type_name):
    cfg = load_config(overrides=[f"{section}.type={type_name}", "platform.mass=200"])
    data = config_to_dict(cfg)
    assert data[section]["type"] == type_name
    again = build_config(data)
    assert again == cfg and config_to_dict(again) == data
    assert Config.model_validate(cfg.model_dump()) == cfg


def test_section_keys_cover_every_type_for_dispersions():
    from flatfloor.campaign.dispersion import parse_dispersion

    assert section_keys("modulator") == [
        "type", "min_on", "min_off", "firing_cost", "fuel_cost", "body_torque_scale",
        "thruster_torque_scale", "pwpf_gain", "pwpf_time_constant", "pwpf_on", "pwpf_off",
        "pwm_window", "params"]
    assert {"rate", "q", "max_thrust", "params"} <= set(section_keys("controller"))
    assert section_keys("sensors")[0] == "rate"
    for text in ("modulator.min_on=uniform(0.05, 0.2)", "modulator.pwpf_gain=normal(16, 1)",
                 "controller.q[0]=uniform(1, 2)", "observer.soft_gate=uniform(2, 10)"):
        assert parse_dispersion(text).key == text.split("=")[0].split("[")[0]
    with pytest.raises(Exception, match="did you mean modulator.pwm_window"):
        parse_dispersion("modulator.pwm_windw=uniform(1, 2)")


# a valid value of each built-in key (hypothesis), by key
_positive = st.floats(min_value=1e-3, max_value=1e3, allow_nan=False)
_nonneg = st.floats(min_value=0.0, max_value=1e3, allow_nan=False)
_diag = st.none() | st.lists(_nonneg, min_size=1, max_size=9)
_VALUES = {
    "rate": _positive, "q": _diag, "r": _diag, "qf": _diag,
    "max_position_error": _positive, "max_heading_error_deg": _positive,
    "max_velocity_error": _positive, "max_angular_rate_error_deg": _positive,
    "max_wheel_speed_error": _positive, "max_thrust": st.none() | _positive,
    "max_wheel_torque": st.none() | _positive,
    "min_on": _nonneg, "min_off": _nonneg, "pwpf_gain": _positive,
    "pwpf_time_constant": _positive, "pwpf_on": _positive, "pwpf_off": _nonneg,
    "pwm_window": _positive,
    "accel_noise": _nonneg, "angular_accel_noise": _nonneg, "thruster_force_error": _nonneg,
    "wheel_torque_noise": _nonneg,
    "gate_probability": st.floats(min_value=1e-9, max_value=0.5),
    "soft_gate": st.floats(min_value=1.0, max_value=100.0), "history": _positive,
    "max_rejections": st.integers(0, 100),
}
_json = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | _nonneg | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=3),
    max_leaves=8,
)
_plugin_types = st.sampled_from(["mypkg.mod:Mine", "plugins/mine.py:Thing", "m:_C2"])


@st.composite
def role_section(draw, section):
    role = ROLE_TYPES[section]
    names = [n for m in role.builtin for n in role.names_of(m)]
    type_name = draw(st.sampled_from(names) | _plugin_types)
    model = role.models[role.tag(type_name)]
    raw = {"type": type_name}
    for key in model.model_fields:
        if key in _VALUES and draw(st.booleans()):
            raw[key] = draw(_VALUES[key])
    if "params" in model.model_fields and draw(st.booleans()):
        raw["params"] = draw(st.dictionaries(st.text(min_size=1, max_size=8), _json, max_size=4))
    return raw


@settings(suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(st.fixed_dictionaries({s: role_section(s) for s in ROLE_TYPES}),
       st.floats(min_value=1.0, max_value=1e4, allow_nan=False))
def test_valid_role_sections_round_trip(sections, mass):
    raw = {**{s: dict(v) for s, v in sections.items()}, "platform": {"mass": mass}}
    cfg = build_config(raw)
    for section, given_keys in sections.items():
        got = getattr(cfg, section)
        assert got.type == given_keys["type"]
        for key, value in given_keys.items():
            assert getattr(got, key) == value
    data = config_to_dict(cfg)
    again = build_config(data)
    assert again == cfg and config_to_dict(again) == data
    assert Config.model_validate(cfg.model_dump()) == cfg
