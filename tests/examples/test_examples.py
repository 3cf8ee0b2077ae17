"""The examples run: a user's own controller and observer, plugged in through the config."""

import json
from pathlib import Path

import numpy as np
import pytest

from flatfloor.cli import main
from flatfloor.config import load_config
from flatfloor.control.roles import resolve_roles
from flatfloor.io.outputs import read_timeseries

ROOT = Path(__file__).resolve().parents[2]
PLUGINS = "examples/plugins.yaml"


@pytest.fixture
def in_repo(monkeypatch):
    monkeypatch.chdir(ROOT)  # the example names its files relative to the repository


def test_the_plugins_config_names_the_users_classes(in_repo):
    roles = resolve_roles(load_config([PLUGINS]))
    assert roles.controller.__name__ == "PDController"
    assert roles.observer.__name__ == "BlendingObserver"
    assert roles.modulator.__name__ == "WrenchSigmaDelta"  # not replaced: the built-in


def test_the_plugin_example_tracks_the_circle_through_the_cli(in_repo, tmp_path):
    out = tmp_path / "plugins"
    assert main(["run", "circle", "--config", PLUGINS, "--set", "scenario.states=6",
                 "--set", "scenario.duration=15", "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["e_xy_m"] < 0.02 and m["e_theta_deg"] < 2.0
    ts = read_timeseries(out / "timeseries.csv")
    assert len(ts["t"]) == 151


def test_a_misspelt_plugin_param_is_a_one_line_error(in_repo, tmp_path, capsys):
    status = main(["run", "circle", "--config", PLUGINS, "--set",
                   "controller.params.position_frequncy=1.0", "--set", "scenario.states=4",
                   "--set", "scenario.duration=1", "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert "PDController could not be built: position_frequncy: Extra inputs" in err


def test_the_modulator_example_flies_the_line_and_honours_min_times(in_repo, tmp_path):
    cfg = load_config(["examples/modulator.yaml"])
    assert resolve_roles(cfg).modulator.__name__ == "RelayModulator"
    out = tmp_path / "relay"
    assert main(["run", "line", "--config", "examples/modulator.yaml", "--quiet",
                 "--set", "scenario.line_duration=20", "--set", "scenario.hold=5",
                 "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["e_xy_m"] < 0.1 and m["impulse_Ns"] > 0
    valves = [c for c in read_timeseries(out / "timeseries.csv") if c[0] == "f" and
              c[1:].isdigit()]
    ts = read_timeseries(out / "timeseries.csv")
    for c in valves:  # runs of open and closed samples at least min_on / min_off long
        f = ts[c].astype(bool)
        edges = np.flatnonzero(np.diff(f.astype(int))) + 1
        runs = np.diff(np.concatenate([[0], edges, [len(f)]]))
        states = f[np.concatenate([[0], edges])]
        inner = slice(1, -1)  # the first and the last run may be cut by the run's ends
        assert (runs[inner][states[inner]] >= 1).all()  # min_on 0.1 s = one 10 Hz period
        assert (runs[inner][~states[inner]] >= 2).all()  # min_off 0.2 s = two periods
