"""Faults during a run are survived, logged, and degrade the tracking as little as possible."""

import json

import numpy as np
import pytest

from flatfloor.cli import main
from flatfloor.config import load_config
from flatfloor.errors import ConfigError
from flatfloor.messages.types import PlatformState, ThrusterCommand
from flatfloor.runtime.node import seconds_to_ns
from flatfloor.sim.floor import FloorMap
from flatfloor.sim.plant import Plant
from flatfloor.sim.sensors import MotionCapture

SHORT = ["--set", "scenario.states=8", "--floor", "default"]  # a 40 s lap


def run(tmp_path, *args) -> tuple[dict, list]:
    out = tmp_path / "run"
    assert main(["run", "circle", "--out", str(out), "--overwrite", *SHORT, *args]) == 0
    return (json.loads((out / "metrics.json").read_text()),
            json.loads((out / "events.json").read_text()))


def test_thruster_fault_schedule_applies_at_its_time():
    cfg = load_config(overrides=[
        "plant.fault_schedule=[{at: 0.25, thruster: 0, fault: failed},"
        " {at: 0.55, thruster: 0, fault: recovered}]"
    ])
    pl = Plant.from_config(cfg, FloorMap.flat_floor(), seconds_to_ns(0.1))
    pl.reset(0)
    on = np.zeros(8, bool)
    on[0] = True
    for k in range(10):
        pl.step(k * pl.period_ns, {"thrusters": ThrusterCommand(0, on), "wheel": None})
    # applied at the start of the periods holding 0.25 s and 0.55 s: off over [0.2, 0.5)
    assert pl.stats.valve_open_s == pytest.approx(0.7)
    assert [e["event"] for e in pl.events] == ["thruster 0 failed", "thruster 0 recovered"]
    pl.reset(0)  # a reset restores the healthy valve
    assert not pl.valves.failed.any() and pl.events == []


def test_sensor_faults_corrupt_drop_and_delay_samples():
    cfg = load_config(overrides=[
        "sensors.fault_schedule=[{start: 0.2, fault: nan}, {start: 0.4, end: 0.6, fault: dropout},"
        " {start: 0.8, fault: outlier, magnitude: 2.0},"
        " {start: 1.0, end: 1.3, fault: latency, magnitude: 0.2}]"
    ]).sensors
    mocap = MotionCapture(cfg, np.random.default_rng(0))
    mocap.reset(0)
    got = {}
    for k in range(16):
        t = seconds_to_ns(0.1 * k)
        out = mocap.step(t, {"state": PlatformState(t, np.zeros(7))})
        if "pose" in out:
            got[k] = out["pose"]
    assert np.isnan(got[2].position).all()
    assert 4 not in got and 5 not in got and 6 not in got and mocap.dropped == 3
    assert got[8].position[0] == pytest.approx(2.0, abs=0.05)
    # samples taken in [1.0, 1.3] arrive 0.2 s late
    assert 10 not in got and 11 not in got
    assert [got[k].stamp_ns for k in (12, 13, 14, 15)] == [
        seconds_to_ns(v) for v in (1.0, 1.1, 1.4, 1.5)
    ]
    assert len(mocap.events) == 4


def test_run_survives_every_fault_and_lists_them(tmp_path):
    nominal, none = run(tmp_path)
    faulty, events = run(
        tmp_path,
        "--set", "plant.fault_schedule=[{at: 10, thruster: 2, fault: failed}]",
        "--set", "sensors.fault_schedule=[{start: 5, end: 6, fault: dropout},"
        " {start: 8, fault: nan}, {start: 9, fault: outlier, magnitude: 1.0},"
        " {start: 12, end: 13, fault: latency, magnitude: 0.3}]",
    )
    assert none == []
    text = [f"{e['source']}: {e['event']}" for e in events]
    for expected in ("mocap: dropout", "mocap: NaN", "mocap: outlier", "plant: thruster 2 failed",
                     "mocap: latency spike", "observer: measurement rejected"):
        assert any(t.startswith(expected) for t in text), (expected, text)
    # the report lists each fault, from the run and from its log
    out = tmp_path / "run"
    assert "thruster 2 failed" in (out / "report.html").read_text()
    assert main(["report", str(out / "log.mcap"), "--out", str(tmp_path / "rep")]) == 0
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "outlier of 1 m" in page and "thruster 2 failed" in page
    # degraded, but still tracking at the centimetre level
    assert faulty["e_xy_m"] < max(4 * nominal["e_xy_m"], 0.02)
    assert faulty["e_theta_deg"] < 5.0


def test_one_failed_thruster_degrades_gracefully(tmp_path):
    nominal, _ = run(tmp_path)
    failed, _ = run(tmp_path, "--set", "plant.failed_thrusters=[0]")
    assert failed["e_xy_m"] < 3 * nominal["e_xy_m"] + 0.005


def test_leaving_the_floor_stops_the_run_and_says_so(tmp_path):
    out = tmp_path / "off"
    # a coast heading for the wall at 0.5 m/s
    assert main(["run", "coast", "--floor", "flat", "--out", str(out),
                 "--set", "scenario.initial_state=[0, 3.5, 0, 0, 0.5, 0, 0]",
                 "--set", "scenario.duration=60"]) == 0
    events = json.loads((out / "events.json").read_text())
    assert "left the floor" in events[-1]["event"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["duration_s"] < 2.0


def test_fault_schedule_is_validated():
    with pytest.raises(ConfigError, match="plant.fault_schedule.0.thruster: no thruster 8"):
        load_config(overrides=["plant.fault_schedule=[{at: 1, thruster: 8, fault: failed}]"])
    with pytest.raises(ConfigError, match="fault"):
        load_config(overrides=["sensors.fault_schedule=[{start: 1, fault: gremlins}]"])
    with pytest.raises(ConfigError, match="end is before start"):
        load_config(overrides=["sensors.fault_schedule=[{start: 2, end: 1, fault: dropout}]"])
    assert load_config().plant.to_platform().n_thrusters == 8
