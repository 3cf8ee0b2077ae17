"""Every tracking scenario end to end through the CLI, on short variants."""

import json

import numpy as np
import pytest

from flatfloor.cli import main
from flatfloor.io.outputs import read_timeseries

FIGURES = {"ground_track.png", "coordinates.png", "velocities.png", "wheel.png", "thrusters.png"}


@pytest.mark.parametrize(
    "scenario, args, planned",
    [
        # 12 states of 5 s: a 60 s lap
        ("circle", ["--set", "scenario.states=12", "--floor", "default"], 60.0),
        ("semicircle", ["--set", "scenario.states=12", "--floor", "default"], 30.0),
        ("line", ["--set", "scenario.line_duration=20", "--set", "scenario.hold=5",
                  "--floor", "flat"], 25.0),
    ],
)
def test_scenario_runs_tracks_and_writes_outputs(tmp_path, scenario, args, planned):
    out = tmp_path / scenario
    assert main(["run", scenario, "--out", str(out), "--seed", "1", "--figures", *args]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["duration_s"] == pytest.approx(planned)
    # the tracker follows the plan: centimetre-level errors, a few degrees at most
    assert m["e_xy_m"] < 0.03 and m["e_theta_deg"] < 3.0
    assert m["plan_time_s"] > 0 and m["firings_per_s"] > 0 and m["impulse_Ns"] > 0
    ts = read_timeseries(out / "timeseries.csv")
    assert len(ts["t"]) == round(planned * 10) + 1
    assert np.isfinite(ts["ref_x"]).all() and np.isfinite(ts["est_x"]).all()
    assert set(np.unique(ts["f0"])) <= {0.0, 1.0}
    figs = {p.name for p in (out / "figures").iterdir()}
    assert FIGURES <= figs
    for name in FIGURES:
        assert (out / "figures" / name).stat().st_size > 10_000


def test_circle_starts_on_the_plan_and_stops_at_duration(tmp_path):
    out = tmp_path / "c"
    assert main(["run", "circle", "--floor", "flat", "--out", str(out),
                 "--set", "scenario.states=8", "--set", "scenario.duration=12"]) == 0
    ts = read_timeseries(out / "timeseries.csv")
    assert ts["t"][-1] == pytest.approx(12.0)
    assert ts["x"][0] == pytest.approx(ts["ref_x"][0]) and ts["vy"][0] == pytest.approx(
        ts["ref_vy"][0]
    )


def test_hardware_like_config_runs(tmp_path):
    out = tmp_path / "hw"
    assert main(["run", "line", "--config", "configs/hardware_like.yaml", "--out", str(out),
                 "--set", "scenario.line_duration=20", "--set", "scenario.hold=0"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["e_xy_m"] < 0.05
