"""The IMU: readings against analytic motion, its noise and bias, its ROS 2 message in the
log, and an observer that fuses it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from flatfloor.cli import main
from flatfloor.config import ImuConfig, load_config
from flatfloor.io.outputs import read_timeseries
from flatfloor.messages import ros
from flatfloor.messages.types import ImuSample, PlatformState
from flatfloor.running.description import describe
from flatfloor.running.nodes import node_names
from flatfloor.runtime.node import check_node
from flatfloor.sim.imu import Imu

ROOT = Path(__file__).resolve().parents[2]
QUIET = ImuConfig(enabled=True, sigma_gyro=0.0, sigma_accel=0.0)


def _state(t_ns: int, x: list[float]) -> PlatformState:
    return PlatformState(t_ns, np.array(x, dtype=float))


@settings(max_examples=50, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), ax=st.floats(-1, 1), ay=st.floats(-1, 1),
       w=st.floats(-1, 1))
def test_readings_are_the_body_frame_acceleration_and_the_yaw_rate(theta, ax, ay, w):
    """Uniform world acceleration (ax, ay) for 10 ms: the accelerometer reads it rotated
    into the body frame at the heading; the gyro the yaw rate."""
    imu = Imu(QUIET, np.random.default_rng(0))
    imu.reset(0)
    assert imu.step(0, {"state": _state(0, [0, 0, theta, 0.1, -0.2, w, 0])})
    dt = 0.01
    out = imu.step(10_000_000, {"state": _state(
        10_000_000, [0, 0, theta, 0.1 + ax * dt, -0.2 + ay * dt, w, 0])})["imu"]
    c, s = math.cos(theta), math.sin(theta)
    assert out.linear_acceleration == pytest.approx([c * ax + s * ay, -s * ax + c * ay],
                                                    abs=1e-9)
    assert out.angular_velocity == w and out.stamp_ns == 10_000_000


def test_bias_and_noise_have_their_configured_size():
    cfg = ImuConfig(enabled=True, sigma_gyro=0.002, sigma_accel=0.05, gyro_bias=0.01,
                    accel_bias=(0.1, -0.2))
    imu = Imu(cfg, np.random.default_rng(5))
    imu.reset(0)
    g, a = [], []
    for k in range(20_000):
        t = k * 10_000_000
        out = imu.step(t, {"state": _state(t, [0, 0, 0.3, 0, 0, 0.5, 0])})["imu"]
        g.append(out.angular_velocity)
        a.append(out.linear_acceleration)
    g, a = np.array(g) - 0.5, np.array(a)[1:]
    assert g.mean() == pytest.approx(0.01, abs=1e-4) and g.std() == pytest.approx(0.002, rel=0.03)
    assert a.mean(axis=0) == pytest.approx([0.1, -0.2], abs=2e-3)
    assert a.std(axis=0) == pytest.approx([0.05, 0.05], rel=0.03)


def test_bias_random_walk_grows_with_the_square_root_of_time():
    cfg = ImuConfig(enabled=True, sigma_gyro=0.0, sigma_accel=0.0, gyro_bias_walk=0.01)
    ends = []
    for seed in range(400):
        imu = Imu(cfg, np.random.default_rng(seed))
        imu.reset(0)
        for k in range(101):  # 1 s at 100 Hz
            t = k * 10_000_000
            out = imu.step(t, {"state": _state(t, [0, 0, 0, 0, 0, 0, 0])})
        ends.append(out["imu"].angular_velocity)
    assert np.std(ends) == pytest.approx(0.01, rel=0.1)  # σ √t with t = 1 s


def test_the_imu_passes_the_node_check():
    check_node(Imu(ImuConfig(enabled=True), np.random.default_rng(1)),
               {"state": _state(0, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7])})


def test_the_message_round_trips_and_is_a_standard_imu():
    msg = ImuSample(1_500_000_123, -0.25, np.array([0.125, 3.5]))
    back = ros.decode(ImuSample, ros.encode(msg))
    assert back.stamp_ns == msg.stamp_ns and back.angular_velocity == msg.angular_velocity
    assert np.array_equal(back.linear_acceleration, msg.linear_acceleration)
    assert ros.ros_type(ImuSample) == "sensor_msgs/Imu"


def test_off_by_default_on_when_asked():
    assert "imu" not in node_names(describe("line", load_config()))
    on = describe("line", load_config(overrides=["sensors.imu.enabled=true"]))
    assert "imu" in node_names(on)
    assert on.plant_period_ns == 10_000_000  # the plant samples for the 100 Hz IMU


def _imu_messages(log: Path) -> list:
    decoder = DecoderFactory()
    out = []
    with log.open("rb") as f:
        for schema, channel, m in make_reader(f).iter_messages(topics=["/imu/data"]):
            assert schema.name == "sensor_msgs/Imu" and channel.message_encoding == "cdr"
            out.append(decoder.decoder_for("cdr", schema)(m.data))
    return out


def test_a_run_logs_the_imu_as_sensor_msgs_imu(tmp_path):
    out = tmp_path / "imu"
    assert main(["run", "line", "--quiet", "--out", str(out), "--set", "sensors.imu.enabled=true",
                 "--set", "scenario.line_duration=10", "--set", "scenario.hold=2"]) == 0
    msgs = _imu_messages(out / "log.mcap")
    assert len(msgs) == 1201  # 12 s at 100 Hz, both ends
    ts = read_timeseries(out / "timeseries.csv")
    gyro = np.array([m.angular_velocity.z for m in msgs])[::10]
    assert np.abs(gyro - ts["omega"]).max() < 6 * ImuConfig().sigma_gyro
    assert all(m.linear_acceleration.z == pytest.approx(9.80665) for m in msgs)
    assert all(m.orientation_covariance[0] == -1.0 for m in msgs)


def test_an_observer_fuses_the_imu(tmp_path, monkeypatch):
    """The example observer takes the gyro's rate: its θ̇ estimate is better than the
    built-in filter's from the motion capture alone."""
    monkeypatch.chdir(ROOT)  # the example names its file relative to the repository
    common = ["--quiet", "--seed", "2", "--set", "scenario.line_duration=20",
              "--set", "scenario.hold=5"]
    assert main(["run", "line", "--out", str(tmp_path / "kf"), *common]) == 0
    assert main(["run", "line", "--out", str(tmp_path / "imu"), "--config", "examples/imu.yaml",
                 *common]) == 0
    err = {}
    for name in ("kf", "imu"):
        ts = read_timeseries(tmp_path / name / "timeseries.csv")
        err[name] = float(np.sqrt(np.mean((ts["est_omega"] - ts["omega"]) ** 2)))
    assert err["imu"] < 0.7 * err["kf"]  # measured: 0.50×
    m = json.loads((tmp_path / "imu" / "metrics.json").read_text())
    assert m["e_xy_m"] < 0.05
