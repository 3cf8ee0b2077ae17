"""Replaceable modules: resolving ``module:Class`` names for each role, and the one-line
errors for names and classes that do not fit."""

import json
import textwrap

import numpy as np
import pytest

from flatfloor.cli import main
from flatfloor.config import load_config
from flatfloor.control.modulators import SigmaDelta, WrenchSigmaDelta
from flatfloor.control.observer import KalmanFilter
from flatfloor.control.roles import resolve, resolve_roles
from flatfloor.control.tracker import Tracker
from flatfloor.control.tvlqr import TVLQR
from flatfloor.control.waypoints import circle_states
from flatfloor.errors import ConfigError


def test_the_defaults_resolve_to_the_built_in_classes():
    roles = resolve_roles(load_config())
    assert roles.controller is Tracker
    assert roles.observer is KalmanFilter
    assert roles.modulator is WrenchSigmaDelta


@pytest.fixture
def plugin_file(tmp_path, monkeypatch):
    """A module of plug-ins in the current directory (as a user's own file would be)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "myctrl.py").write_text(textwrap.dedent("""
        import numpy as np

        class Zero:
            '''Built by from_config; always asks for nothing.'''
            def __init__(self, nu):
                self.nu = nu
            @classmethod
            def from_config(cls, trajectory, platform, cfg, period_s):
                if cfg.params.get("fail"):
                    raise ValueError("gain must be positive")
                return cls(platform.nu)
            def step(self, t, x_hat):
                return np.zeros(self.nu)

        class ByConstructor:
            def __init__(self, trajectory, platform, cfg, period_s):
                self.nu = platform.nu
            def step(self, t, x_hat):
                return np.zeros(self.nu)

        class NoStep:
            def __init__(self, trajectory, platform, cfg, period_s):
                pass

        class WrongStep:
            def __init__(self, trajectory, platform, cfg, period_s):
                pass
            def step(self, t):
                return 0

        class WrongBuild:
            def __init__(self, gain):
                pass
            def step(self, t, x_hat):
                return 0

        class NoEstimate:
            def __init__(self, platform, period_s, sensors_cfg, cfg):
                pass
            def reset(self, x0, P0=None, t0=0.0):
                pass
            def step(self, t, y, y_time, u_sent):
                return np.zeros(7)

        NOT_A_CLASS = 3
    """))
    return tmp_path


def error_of(role, name):
    with pytest.raises(ConfigError) as e:
        resolve(role, name)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{role}.type: ")
    return msg


def test_a_module_from_the_current_directory_and_a_file_path_both_resolve(plugin_file):
    assert resolve("controller", "myctrl:Zero").__name__ == "Zero"
    assert resolve("controller", "myctrl.py:ByConstructor").__name__ == "ByConstructor"
    assert resolve("controller", str(plugin_file / "myctrl.py") + ":Zero").__name__ == "Zero"


@pytest.mark.parametrize(
    "role, name, expected",
    [
        ("controller", "mypkg.ctrl:MyController", "no module named 'mypkg'"),
        ("controller", "myctrl:Missing", "myctrl has no class 'Missing'"),
        ("controller", "myctrl:NOT_A_CLASS", "myctrl:NOT_A_CLASS is not a class"),
        ("controller", "myctrl:NoStep", "NoStep has no step(t, x_hat)"),
        ("controller", "myctrl:WrongStep", "WrongStep.step does not take (t, x_hat)"),
        ("controller", "myctrl:WrongBuild",
         "WrongBuild cannot be built from (trajectory, platform, cfg, period_s)"),
        ("controller", "tvlqr", "'tvlqr' is not 'package.module:Class'"),
        ("controller", "missing.py:X", "no such file 'missing.py'"),
        ("observer", "myctrl:Zero", "Zero has no reset(x0, P0, t0)"),
        ("modulator", "bang_bang",
         "'bang_bang' is not one of wrench_sigma_delta, sigma_delta, pwpf, pwm"),
        ("modulator", "myctrl:Zero", "Zero has no reset()"),
    ],
)
def test_a_wrong_name_or_a_class_that_does_not_fit_is_a_one_line_error(
    plugin_file, role, name, expected
):
    assert expected in error_of(role, name)


def test_an_observer_without_its_estimate_is_caught_when_built(plugin_file):
    roles = resolve_roles(load_config(overrides=["observer.type=myctrl:NoEstimate"]))
    cfg = load_config()
    with pytest.raises(ConfigError, match="observer.type: NoEstimate has no attribute 'x'"):
        roles.make_observer(cfg.platform.to_platform(), 0.1, cfg.sensors, cfg.observer)


def test_a_plugin_that_refuses_its_params_is_a_one_line_error(plugin_file):
    cfg = load_config(overrides=["controller.type=myctrl:Zero", "controller.params={fail: 1}"])
    roles = resolve_roles(cfg)
    model = cfg.platform.to_platform()
    from flatfloor.control.trajectory import Trajectory

    x = circle_states((0.5, 2.0), 0.5, 4, 20.0)[:2]
    traj = Trajectory.from_knots(np.array([0.0, 5.0]), x, np.zeros((2, model.nu)), model)
    with pytest.raises(ConfigError, match="controller: Zero could not be built: ValueError: "
                       "gain must be positive"):
        roles.make_controller(traj, model, cfg.controller, 0.1)


def test_the_cli_reports_a_bad_type_in_one_line_and_writes_nothing(plugin_file, capsys):
    out = plugin_file / "out"
    status = main(["run", "circle", "--set", "controller.type=mypkg.ctrl:MyController",
                   "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2
    assert err == "flatfloor: error: --set: controller.type: no module named 'mypkg'\n" or (
        err.count("\n") == 1 and "controller.type: no module named 'mypkg'" in err
    )
    assert not out.exists()


@pytest.mark.parametrize("returned, why", [
    ("np.zeros(3)", "controller.type: Bad.step returned shape (3,), expected (9,)"),
    ("np.full(9, np.nan) if t > 0.5 else np.zeros(9)",
     "controller.type: Bad.step returned a non-finite value"),
    ("'nine'", "controller.type: Bad.step returned str, not numbers"),
])
def test_a_plugin_fault_ends_the_run_naming_the_module_and_keeps_what_ran(
    plugin_file, capsys, returned, why
):
    (plugin_file / "bad.py").write_text(textwrap.dedent(f"""
        import numpy as np
        class Bad:
            def __init__(self, trajectory, platform, cfg, period_s):
                pass
            def step(self, t, x_hat):
                return {returned}
    """))
    out = plugin_file / "o"
    status = main(["run", "circle", "--set", "controller.type=bad.py:Bad",
                   "--set", "scenario.states=4", "--set", "scenario.duration=1",
                   "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.splitlines()
    assert status == 1 and len(err) == 2, err
    assert err[0] == f"flatfloor: what ran is in {out}.partial/"
    assert err[1].startswith("flatfloor: error: controller failed at t = ") and why in err[1]
    assert not out.exists()
    kept = plugin_file / "o.partial"
    assert {"log.partial.mcap", "timeseries.csv", "metrics.json", "events.json"} <= {
        p.name for p in kept.iterdir()}
    rows = (kept / "timeseries.csv").read_text().splitlines()
    assert rows[0].endswith(",tau," + ",".join(f"f{i}" for i in range(8)))
    late = "t > 0.5" in returned  # at 10 Hz: fails at t = 0.6 s, after 6 ticks
    assert len(rows) - 1 == (6 if late else 0)
    assert f"at t = {0.6 if late else 0.0:.3f} s" in err[1]
    assert main(["report", str(kept / "log.partial.mcap"), "--out", str(plugin_file / "r"),
                 "--quiet"]) == 0


@pytest.fixture
def derived_file(tmp_path, monkeypatch):
    """Plug-ins derived from the built-in controller and observer."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "derived.py").write_text(textwrap.dedent("""
        from flatfloor.control.observer import KalmanFilter
        from flatfloor.control.tvlqr import TVLQR, tvlqr

        class SeenConfig:
            '''Records the section it is built from.'''
            seen = []
            def __init__(self, trajectory, platform, cfg, period_s):
                SeenConfig.seen.append(cfg)
                self.nu = platform.nu
            def step(self, t, x_hat):
                import numpy as np
                return np.zeros(self.nu)

        class MyTVLQR(TVLQR):
            @classmethod
            def from_config(cls, trajectory, platform, cfg, period_s):
                return tvlqr(trajectory, platform, cfg, period_s)

        class MyKalman(KalmanFilter):
            pass
    """))
    return tmp_path


def _trajectory(model):
    from flatfloor.control.trajectory import Trajectory

    x = circle_states((0.5, 2.0), 0.5, 4, 20.0)[:2]
    return Trajectory.from_knots(np.array([0.0, 5.0]), x, np.zeros((2, model.nu)), model)


def test_a_plugin_gets_its_params_and_the_shared_keys(derived_file):
    seen_config = resolve("controller", "derived:SeenConfig")
    params = {"gain": 2.0, "axes": ["x", "y"], "nested": {"a": None}}
    cfg = load_config(overrides=["controller.type=derived:SeenConfig", "controller.rate=20",
                                 "controller.params=" + json.dumps(params)])
    model = cfg.platform.to_platform()
    resolve_roles(cfg).make_controller(_trajectory(model), model, cfg.controller, 0.05)
    seen = seen_config.seen[-1]
    assert (seen.type, seen.rate, seen.params) == ("derived:SeenConfig", 20.0, params)
    assert not hasattr(seen, "q")  # the built-in controller's keys are not a plug-in's


def test_a_plugin_given_a_built_in_key_is_a_config_error_naming_the_type():
    with pytest.raises(ConfigError) as e:
        load_config(overrides=["controller.type=derived:SeenConfig", "controller.q=[1]"])
    assert str(e.value) == ("--set: controller.q: not a key of controller type "
                            "'derived:SeenConfig' (it belongs to "
                            "'flatfloor.control.tracker:Tracker' and "
                            "'flatfloor.control.tvlqr:TVLQR')")


def test_a_plugin_derived_from_a_built_in_reads_its_keys_from_params(derived_file):
    from flatfloor.config import KalmanConfig, TVLQRConfig
    from flatfloor.control.tvlqr import lqr_weights

    cfg = load_config(overrides=[
        "controller.type=derived:MyTVLQR", "controller.params={max_position_error: 0.05}",
        "observer.type=derived.py:MyKalman", "observer.params={soft_gate: 3.0}",
    ])
    roles = resolve_roles(cfg)
    model = cfg.platform.to_platform()
    ctrl = roles.make_controller(_trajectory(model), model, cfg.controller, 0.1)
    assert type(ctrl).__name__ == "TVLQR"  # tvlqr() designs the built-in class
    expected = tvlqr_gain(model, TVLQRConfig(max_position_error=0.05))
    np.testing.assert_array_equal(ctrl.reference(0.0)[2], expected)
    assert lqr_weights(model, TVLQRConfig(max_position_error=0.05)).q[0] == 1 / 0.05**2
    obs = roles.make_observer(model, 0.1, cfg.sensors, cfg.observer)
    assert obs.cfg == KalmanConfig(soft_gate=3.0)
    bad = load_config(overrides=["observer.type=derived.py:MyKalman",
                                 "observer.params={soft_gat: 3.0}"])
    with pytest.raises(ConfigError, match="observer: MyKalman could not be built: soft_gat"):
        resolve_roles(bad).make_observer(model, 0.1, bad.sensors, bad.observer)


def tvlqr_gain(model, cfg):
    from flatfloor.control.tvlqr import tvlqr

    return tvlqr(_trajectory(model), model, cfg, 0.1).reference(0.0)[2]


def test_each_built_in_type_resolves_to_its_class_and_takes_its_own_section():
    from flatfloor.config import ROLE_TYPES, KalmanConfig, TrackerConfig, TVLQRConfig
    from flatfloor.control.modulators import PWM, PWPF

    classes = {"controller": {"flatfloor.control.tvlqr:TVLQR": (TVLQR, TVLQRConfig),
                              "flatfloor.control.tracker:Tracker": (Tracker, TrackerConfig)},
               "observer": {"flatfloor.control.observer:KalmanFilter":
                            (KalmanFilter, KalmanConfig)},
               "modulator": {"wrench_sigma_delta": (WrenchSigmaDelta, None),
                             "sigma_delta": (SigmaDelta, None), "pwpf": (PWPF, None),
                             "pwm": (PWM, None)}}
    for section, role in ROLE_TYPES.items():
        assert set(role.names) == set(classes[section])
        for name in role.names:
            cls, model = classes[section][name]
            cfg = load_config(overrides=[f"{section}.type={name}"])
            assert resolve_roles(cfg).cls(section) is cls
            assert isinstance(getattr(cfg, section), model or cls.settings)
