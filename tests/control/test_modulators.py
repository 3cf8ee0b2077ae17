"""Modulators: delivered impulse tracks requested impulse; valve limits always respected."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatfloor.config import (
    ROLE_TYPES,
    ModulatorPluginConfig,
    PWMConfig,
    PWPFConfig,
    SigmaDeltaConfig,
    WrenchSigmaDeltaConfig,
    load_config,
)
from flatfloor.control.modulators import (
    MODULATORS,
    PWM,
    PWPF,
    Modulator,
    SigmaDelta,
    WrenchSigmaDelta,
    builtin_modulator,
    make_modulator,
)
from flatfloor.control.roles import resolve, resolve_roles
from flatfloor.errors import ConfigError

H = 0.1
FBAR = np.array([10.0, 10.0, 8.0])
PULSE = FBAR * H
TYPES = ["sigma_delta", "pwpf", "pwm"]


def section(**keys):
    """The ``modulator:`` section of these keys, as the model of the type they name."""
    return ROLE_TYPES["modulator"].validate(keys)


def run(mod, requests):
    """Commands for a (K, n) sequence of requests, one per period t = k h."""
    mod.reset()
    return np.array([mod.step(k * H, r) for k, r in enumerate(requests)])


def runs(column):
    """(value, length) of each run of equal commands."""
    out = []
    for v in column:
        if out and out[-1][0] == v:
            out[-1][1] += 1
        else:
            out.append([bool(v), 1])
    return out


def assert_min_on_off(cmds, min_on, min_off):
    need_on = math.ceil(min_on / H - 1e-9)
    need_off = math.ceil(min_off / H - 1e-9)
    for i in range(cmds.shape[1]):
        r = runs(cmds[:, i])
        for j, (on, length) in enumerate(r[:-1]):  # the last run may be cut by the end
            if on:
                assert length >= need_on, f"thruster {i}: on for {length} periods"
            elif j > 0:  # before the first pulse the valve has been closed "forever"
                assert length >= need_off, f"thruster {i}: off for {length} periods"


@pytest.mark.parametrize(
    "request_of",
    [
        lambda k: np.array([3.7, 0.4, 7.9]),
        lambda k: FBAR * (0.5 + 0.5 * np.sin(2 * math.pi * k * H / np.array([7.0, 19.0, 3.1]))),
    ],
    ids=["constant", "sinusoid"],
)
def test_sigma_delta_delivered_impulse_tracks_requested(request_of):
    mod = SigmaDelta(FBAR, H, SigmaDeltaConfig(min_on=H, min_off=0.0))
    requested = np.zeros(3)
    delivered = np.zeros(3)
    for k in range(3000):
        f = request_of(k)
        cmd = mod.step(k * H, f)
        requested += f * H
        delivered += cmd * PULSE
        assert np.all(np.abs(delivered - requested) <= PULSE + 1e-9), k
        # in fact within half a pulse, and the modulator knows its error
        assert np.all(np.abs(delivered - requested) <= 0.5 * PULSE + 1e-9), k
        np.testing.assert_allclose(mod.error, requested - delivered, atol=1e-9)


def test_sigma_delta_with_default_valve_limits_still_tracks_on_average():
    mod = SigmaDelta(FBAR, H, SigmaDeltaConfig())
    f = np.array([1.3, 5.0, 7.5])
    cmds = run(mod, np.tile(f, (4000, 1)))
    duty = cmds.mean(axis=0)
    np.testing.assert_allclose(duty * FBAR, f, rtol=2e-3)
    assert np.all(np.abs(mod.error) <= 3 * PULSE)  # bounded: no wind-up


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(TYPES),
    min_on=st.sampled_from([0.0, 0.05, 0.1, 0.2, 0.3]),
    min_off=st.sampled_from([0.0, 0.1, 0.2, 0.25, 0.4]),
    seed=st.integers(0, 2**32 - 1),
    style=st.sampled_from(["uniform", "sparse", "steps"]),
)
def test_minimum_on_and_off_times_are_respected(kind, min_on, min_off, seed, style):
    rng = np.random.default_rng(seed)
    k = 300
    if style == "uniform":
        req = rng.uniform(-2.0, 12.0, (k, 3))
    elif style == "sparse":
        req = rng.uniform(0.0, 10.0, (k, 3)) * (rng.random((k, 3)) < 0.2)
    else:
        req = np.repeat(rng.uniform(-1.0, 11.0, (k // 10, 3)), 10, axis=0)
    mod = make_modulator(section(type=kind, min_on=min_on, min_off=min_off), FBAR, H)
    cmds = run(mod, req)
    assert cmds.dtype == bool and cmds.shape == (k, 3)
    assert_min_on_off(cmds, min_on, min_off)


@pytest.mark.parametrize("kind", TYPES)
def test_requests_above_thrust_saturate_at_always_on(kind):
    mod = make_modulator(section(type=kind), FBAR, H)
    cmds = run(mod, np.tile(FBAR * 1.5, (200, 1)))
    assert cmds.all()
    cmds = run(mod, np.tile(FBAR, (200, 1)))
    assert cmds.all()


@pytest.mark.parametrize("kind", TYPES)
def test_zero_or_negative_request_never_fires(kind):
    mod = make_modulator(section(type=kind), FBAR, H)
    assert not run(mod, np.zeros((500, 3))).any()
    assert not run(mod, np.full((500, 3), -4.0)).any()


@pytest.mark.parametrize("kind", TYPES)
def test_reset_gives_the_same_commands_again(kind):
    mod = make_modulator(section(type=kind), FBAR, H)
    req = np.random.default_rng(1).uniform(0.0, 10.0, (200, 3))
    np.testing.assert_array_equal(run(mod, req), run(mod, req))


def test_pwm_duty_cycle_over_its_window():
    mod = PWM(FBAR, H, PWMConfig(pwm_window=1.0, min_on=0.1, min_off=0.2))
    cmds = run(mod, np.tile([3.0, 6.0, 4.0], (100, 1)))
    np.testing.assert_allclose(cmds.mean(axis=0), [0.3, 0.6, 0.5])
    # on first, then off, in every window
    window = cmds[:10, 0]
    np.testing.assert_array_equal(window, [1, 1, 1, 0, 0, 0, 0, 0, 0, 0])
    # 95 % duty would leave a 0.05 s gap, shorter than min_off: rounded to always on
    cmds = run(mod, np.tile([9.5, 9.5, 7.7], (100, 1)))
    assert cmds[:, :2].all()


def test_pwm_is_naturally_sampled():
    """A request that rises within a window widens that window's pulse at once."""
    mod = PWM(FBAR[:1], H, PWMConfig(pwm_window=1.0, min_on=0.1, min_off=0.2))
    req = np.zeros((10, 1))
    req[3:] = 6.0  # 60 % from the fourth period of the first window
    np.testing.assert_array_equal(run(mod, req)[:, 0], [0, 0, 0, 1, 1, 1, 0, 0, 0, 0])


def test_pwpf_duty_grows_with_the_request_and_has_a_small_dead_zone():
    duties = []
    for d in (0.02, 0.1, 0.3, 0.6, 0.9):
        mod = PWPF(np.array([10.0]), H, PWPFConfig())
        duties.append(run(mod, np.full((2000, 1), 10.0 * d)).mean())
    assert duties[0] == 0.0
    assert all(b > a for a, b in zip(duties, duties[1:], strict=False))
    # near-linear, a little short at high requests (the off phase lasts at least min_off)
    np.testing.assert_allclose(duties[1:], [0.1, 0.3, 0.6, 0.9], atol=0.08)


def test_pwpf_thresholds_are_checked():
    with pytest.raises(ConfigError, match="pwpf_off"):
        PWPF(FBAR, H, PWPFConfig(pwpf_on=0.2, pwpf_off=0.3))


def test_factory_names_the_key_and_takes_a_class_path():
    assert isinstance(make_modulator(SigmaDeltaConfig(), FBAR, H), SigmaDelta)
    assert isinstance(make_modulator(PWPFConfig(), FBAR, H), PWPF)
    assert isinstance(make_modulator(PWMConfig(), FBAR, H), PWM)
    for path, cls in [("flatfloor.control.modulators:SigmaDelta", SigmaDelta),
                      ("flatfloor.control.modulators:PWPF", PWPF),
                      ("flatfloor.control.modulators:PWM", PWM)]:
        assert type(make_modulator(section(type=path), FBAR, H)) is cls
    with pytest.raises(ConfigError, match="modulator.type: unknown modulator 'numpy:ndarray'"):
        make_modulator(ModulatorPluginConfig(type="numpy:ndarray"), FBAR, H)
    with pytest.raises(ConfigError, match="modulator.type: must be one of "
                       "'wrench_sigma_delta', 'sigma_delta', 'pwpf', 'pwm', or a plug-in "
                       ".*did you mean 'sigma_delta'"):
        load_config(overrides=["modulator.type=sigma-delta"])


def test_the_built_in_names_are_the_config_types_of_the_built_in_modulators():
    role = ROLE_TYPES["modulator"]
    assert list(MODULATORS) == role.names
    assert role.default == "wrench_sigma_delta"
    models = {WrenchSigmaDelta: WrenchSigmaDeltaConfig, SigmaDelta: SigmaDeltaConfig,
              PWPF: PWPFConfig, PWM: PWMConfig}
    for model in role.builtin:
        for name in role.names_of(model):  # the short name and the class path
            cls = builtin_modulator(name)
            assert cls is resolve("modulator", name)
            assert models[cls] is model and cls.settings is model
            assert isinstance(role.validate({"type": name}), model)


def test_each_modulator_type_keeps_its_defaults():
    shared = {"min_on": 0.1, "min_off": 0.2}
    assert SigmaDeltaConfig().model_dump() == {"type": "sigma_delta", **shared}
    assert PWPFConfig().model_dump() == {
        "type": "pwpf", **shared, "pwpf_gain": 16.0, "pwpf_time_constant": 1.0,
        "pwpf_on": 0.5, "pwpf_off": 0.1,
    }
    assert PWMConfig().model_dump() == {"type": "pwm", **shared, "pwm_window": 1.0}
    assert ModulatorPluginConfig(type="m:M").model_dump() == {"type": "m:M", **shared,
                                                              "params": {}}
    assert WrenchSigmaDeltaConfig().model_dump() == {
        "type": "wrench_sigma_delta", **shared, "firing_cost": 1.5, "fuel_cost": 0.0,
        "body_torque_scale": 1.0, "thruster_torque_scale": 1.0,
    }
    assert load_config().modulator == WrenchSigmaDeltaConfig()


def test_set_type_selects_the_modulator_and_its_own_keys():
    cfg = load_config(overrides=["modulator.type=pwpf", "modulator.pwpf_gain=8",
                                 "modulator.min_off=0.3"])
    assert isinstance(cfg.modulator, PWPFConfig)
    mod = resolve_roles(cfg).make_modulator(FBAR, H, cfg.modulator)
    assert isinstance(mod, PWPF)
    assert (mod.gain, mod.min_on, mod.min_off) == (8.0, 0.1, 0.3)
    cfg = load_config(overrides=["modulator.type=pwm", "modulator.pwm_window=2"])
    mod = resolve_roles(cfg).make_modulator(FBAR, H, cfg.modulator)
    assert isinstance(mod, PWM) and mod.window_periods == 20
    with pytest.raises(ConfigError, match="modulator.pwm_window: not a key of modulator type "
                       "'pwpf' \\(it belongs to 'pwm'\\)"):
        load_config(overrides=["modulator.type=pwpf", "modulator.pwm_window=2"])


class GentlePWPF(PWPF):
    """A class of one's own derived from a built-in modulator."""


def test_a_plug_in_derived_from_a_built_in_takes_its_keys_from_params():
    cfg = ModulatorPluginConfig(type="mine:GentlePWPF", min_on=0.3, params={"pwpf_gain": 4.0})
    mod = GentlePWPF(FBAR, H, cfg)
    assert (mod.gain, mod.min_on, mod.u_on) == (4.0, 0.3, 0.5)
    assert mod.cfg == PWPFConfig(min_on=0.3, pwpf_gain=4.0)
    with pytest.raises(ValueError, match="pwpf_gian"):
        GentlePWPF(FBAR, H, ModulatorPluginConfig(type="mine:GentlePWPF",
                                                  params={"pwpf_gian": 4.0}))
    with pytest.raises(TypeError, match="PWPFConfig"):
        PWPF(FBAR, H, PWMConfig())


def test_step_checks_its_input():
    mod: Modulator = SigmaDelta(FBAR, H)
    with pytest.raises(ValueError, match="shape"):
        mod.step(0.0, np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        mod.step(0.0, np.array([1.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="positive"):
        SigmaDelta(np.array([10.0, 0.0]), H)
    with pytest.raises(ValueError, match="period"):
        SigmaDelta(FBAR, 0.0)
