"""Sensor noise statistics, orientation noise on the circle, latency and dropouts."""

import math

import numpy as np
import pytest

from flatfloor.config import load_config
from flatfloor.messages.types import PlatformState
from flatfloor.model.se2 import quaternion_multiply, quaternion_yaw, wrap, yaw_quaternion
from flatfloor.runtime.node import check_node, seconds_to_ns
from flatfloor.sim.sensors import MotionCapture, WheelEncoderSensor, sensor_rngs

CFG = load_config()
N = 100_000


def test_noise_standard_deviations_match_sigma():
    s = CFG.sensors
    mocap = MotionCapture(s, np.random.default_rng(0))
    truth = np.array([0.3, -1.2, 0.4, 0.05, -0.02, 0.01, 5.0])
    msg = PlatformState(0, truth)
    samples = np.array([mocap.measure(msg).as_vector() for _ in range(N)])
    err = samples - truth[:6]
    err[:, 2] = wrap(err[:, 2])
    sigmas = [
        s.sigma_position, s.sigma_position, math.radians(s.sigma_angle_deg),
        s.sigma_velocity, s.sigma_velocity, s.sigma_angular_velocity,
    ]
    for i, sigma in enumerate(sigmas):
        assert np.std(err[:, i]) == pytest.approx(sigma, rel=0.03), i
        assert abs(np.mean(err[:, i])) < 4 * sigma / math.sqrt(N)
    enc = WheelEncoderSensor(s, np.random.default_rng(1))
    speeds = np.array([enc.step(0, {"state": msg})["speed"].speed for _ in range(N)])
    assert np.std(speeds - 5.0) == pytest.approx(s.sigma_wheel, rel=0.03)


@pytest.mark.parametrize("theta", [math.pi - 1e-3, -math.pi + 1e-3, math.pi])
def test_orientation_noise_wraps_across_pi(theta):
    cfg = load_config(overrides=["sensors.sigma_angle_deg=2.0"]).sensors
    mocap = MotionCapture(cfg, np.random.default_rng(2))
    msg = PlatformState(0, np.array([0, 0, theta, 0, 0, 0, 0]))
    meas = np.array([mocap.measure(msg).theta for _ in range(20_000)])
    assert np.all(meas >= -math.pi) and np.all(meas < math.pi)
    err = wrap(meas - theta)
    assert np.std(err) == pytest.approx(math.radians(2.0), rel=0.03)
    assert np.max(np.abs(err)) < math.radians(12)
    # both sides of ±π are reached
    assert np.any(meas > 3.0) and np.any(meas < -3.0)


def test_quaternion_product_composes_rotations():
    q = quaternion_multiply(yaw_quaternion(2.5), yaw_quaternion(1.0))
    assert quaternion_yaw(q) == pytest.approx(wrap(3.5))
    assert np.linalg.norm(q) == pytest.approx(1.0)


def test_latency_delivers_samples_late_with_their_stamp():
    cfg = load_config(overrides=["sensors.latency=0.25", "sensors.rate=10"]).sensors
    mocap = MotionCapture(cfg, np.random.default_rng(0))
    mocap.reset(0)
    period = mocap.period_ns
    delivered = []
    for k in range(10):
        t = k * period
        out = mocap.step(t, {"state": PlatformState(t, np.zeros(7))})
        delivered.append(out["pose"].stamp_ns if out else None)
    # a sample taken at t arrives at the first tick at or after t + 0.25 s
    assert delivered[:3] == [None, None, None]
    assert delivered[3] == 0
    assert delivered[9] == 6 * period


def test_dropouts_lose_samples_at_the_configured_rate():
    cfg = load_config(overrides=["sensors.dropout_probability=0.2"]).sensors
    mocap = MotionCapture(cfg, np.random.default_rng(4))
    mocap.reset(0)
    got = 0
    for k in range(20_000):
        t = k * mocap.period_ns
        got += bool(mocap.step(t, {"state": PlatformState(t, np.zeros(7))}))
    assert mocap.dropped + got == 20_000
    assert mocap.dropped / 20_000 == pytest.approx(0.2, abs=0.01)


def test_sensors_are_seeded_conforming_nodes():
    state = {"state": PlatformState(0, np.ones(7))}
    a, b = sensor_rngs(7)
    check_node(MotionCapture(CFG.sensors, a), state)
    check_node(WheelEncoderSensor(CFG.sensors, b), state)
    m1 = MotionCapture(CFG.sensors, sensor_rngs(7)[0])
    m2 = MotionCapture(CFG.sensors, sensor_rngs(7)[0])
    assert m1.measure(state["state"]).as_vector().tolist() == (
        m2.measure(state["state"]).as_vector().tolist()
    )
    assert seconds_to_ns(0.1) == m1.period_ns


@pytest.mark.parametrize("dropout", [0.0, 0.3])
def test_noise_is_one_draw_per_sample_in_order(dropout):
    """The sensors draw their noise in batches (without dropouts): the numbers, in order,
    are those of one draw per sample, and a reset starts them again."""
    cfg = load_config(overrides=[
        f"sensors.dropout_probability={dropout}", "sensors.sigma_position=1.0",
        "sensors.sigma_velocity=1.0", "sensors.sigma_angular_velocity=1.0",
        "sensors.sigma_wheel=1.0"]).sensors
    mocap = MotionCapture(cfg, np.random.default_rng(5))
    enc = WheelEncoderSensor(cfg, np.random.default_rng(6))
    ref_m, ref_e = np.random.default_rng(5), np.random.default_rng(6)
    for _ in range(2):
        mocap.reset(0)
        enc.reset(0)
        ref_m.bit_generator.state = np.random.default_rng(5).bit_generator.state
        ref_e.bit_generator.state = np.random.default_rng(6).bit_generator.state
        for k in range(700):  # more than a batch
            t = k * mocap.period_ns
            state = PlatformState(t, np.zeros(7))
            out = mocap.step(t, {"state": state})
            n = ref_m.standard_normal(6)
            kept = dropout == 0 or not ref_m.random() < dropout
            assert bool(out) == kept
            if kept:
                pose = out["pose"]
                assert pose.position.tolist() == n[:2].tolist()
                assert pose.velocity.tolist() == n[3:5].tolist()
                assert pose.angular_velocity == n[5]
            speed = enc.step(t, {"state": state})["speed"].speed
            assert speed == ref_e.standard_normal()
