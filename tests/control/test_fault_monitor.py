"""The fault monitor's test of each thruster's pulses on the measured velocity
(flatfloor.control.faults.PulseTest): its fit against plain least squares, a failed
thruster found from its first pulses, no alarm on healthy pulses, a valve sticking open or
a wheel at its speed limit not taken for a failure, and in closed loop on the
hardware-like plant."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatfloor.config import load_config
from flatfloor.control import faults
from flatfloor.control.faults import PulseTest, ThrusterMonitor, _pulse_fit

P = load_config().platform.to_platform()
H = 0.1
N = P.n_thrusters
M_INV = 1.0 / np.array([P.mass, P.mass, P.inertia])
PUSH = np.asarray(P.wrench_matrix[:, 1:] * P.forces, dtype=float)  # body wrench when open
SIGMA = np.array([0.005, 0.005, math.radians(0.5)])  # the motion capture's default noise
CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def world(theta, body):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c * body[0] - s * body[1], s * body[0] + c * body[1], body[2]])


class Flight:
    """A platform's velocity under random pulses, measured at the end of each period: the
    truth the test is fed with (thrusters that give ``gives`` of their thrust, a valve
    ``stuck`` open, a constant push ``drift`` [N, N, N m] standing for the floor)."""

    def __init__(self, seed, duty=0.08, drift=(0.3, -0.2, 0.05)):
        self.rng = np.random.default_rng(seed)
        self.duty = duty
        self.drift = np.asarray(drift)
        self.gives = np.ones(N)
        self.stuck = np.zeros(N, dtype=bool)
        self.v = np.zeros(3)
        self.theta = 0.4
        self.t = 0.0

    def step(self, test, on=None, tau=0.0):
        on = self.rng.random(N) < self.duty if on is None else on
        test.command(self.t, on, tau, self.theta)
        given = np.where(self.stuck, 1.0, on * self.gives)
        body = PUSH @ given
        body[2] -= tau
        self.v = self.v + M_INV * world(self.theta, body + self.drift) * H
        self.t += H
        test.measure(self.t, self.v + self.rng.normal(0.0, SIGMA))
        return on


def test_the_fit_is_least_squares_off_the_lines():
    """_pulse_fit's projected residual, and the joint estimate and statistic built on it,
    against a direct weighted least-squares fit of e ≈ a + b s (each channel) − Σ δ_i g_i:
    δ̂ the fit's, and s_i the rise of the residual sum of squares when thruster i leaves it."""
    rng = np.random.default_rng(5)
    n_s, n_k = 20, 22
    s = np.sort(rng.uniform(0.0, 2.0, n_s))
    tk = np.sort(rng.uniform(-0.2, 2.0, n_k))
    dk = rng.normal(0.0, 1e-3, (n_k, 3, N + 1))
    nu = rng.normal(0.0, 1e-2, (n_s, 3))
    variance = np.array([2e-5, 3e-5, 1e-4])
    pe, pg, centred, v, gram, cross = _pulse_fit(s, nu, tk, dk, H, variance)
    share = np.clip((s[:, None] - tk[None, :]) / H, 0.0, 1.0)
    g = np.einsum("jk,kci->jci", share, dk)
    e = nu - g.sum(axis=2)
    basis = np.column_stack((np.ones(n_s), s))
    for c in range(3):
        fit = np.linalg.lstsq(basis, e[:, c], rcond=None)[0]
        np.testing.assert_allclose(pe[:, c], e[:, c] - basis @ fit, atol=1e-12)
    np.testing.assert_allclose(v, np.sum(pe**2, axis=0) / (n_s - 2), rtol=1e-12)
    np.testing.assert_allclose(centred, s - s.mean(), atol=1e-15)
    np.testing.assert_allclose(gram, gram.T, rtol=0, atol=0)

    def rss(columns):  # weighted residual sum of squares with the lines and these g_i
        a = np.zeros((3 * n_s, 6 + len(columns)))
        for c in range(3):
            rows = slice(c * n_s, (c + 1) * n_s)
            a[rows, 2 * c] = 1.0 / math.sqrt(variance[c])
            a[rows, 2 * c + 1] = s / math.sqrt(variance[c])
            for k, i in enumerate(columns):
                a[rows, 6 + k] = -g[:, c, i] / math.sqrt(variance[c])
        y = (e / np.sqrt(variance)).T.reshape(-1)
        sol = np.linalg.lstsq(a, y, rcond=None)[0]
        return float(np.sum((y - a @ sol) ** 2)), sol[6:]

    total, delta = rss(list(range(N)))
    np.testing.assert_allclose(np.linalg.solve(gram, -cross), delta, rtol=1e-8)
    cov = np.linalg.inv(gram)
    for i in range(N):
        without = rss([k for k in range(N) if k != i])[0]
        assert delta[i] ** 2 / cov[i, i] == pytest.approx(without - total, rel=1e-6)


@pytest.mark.parametrize("failed", range(N))
def test_a_failed_thruster_is_found_from_its_first_pulses(failed):
    """Every thruster in turn gives nothing from t = 20 s: found within 2 s of its first
    pulse after that, as missing nearly all its thrust, and nothing is reported before.
    It is asked for as a tracker asks for the thruster it needs, a pulse every 0.4 s on
    average (the others now and then)."""
    flight = Flight(seed=failed, duty=np.where(np.arange(N) == failed, 0.25, 0.02))
    test = PulseTest(P, H)
    first, found = None, None
    while flight.t < 40.0:
        if flight.t >= 20.0 - 1e-9:
            flight.gives[failed] = 0.0
        on = flight.step(test)
        if flight.t > 20.0 and on[failed] and first is None:
            first = flight.t - H
        hit = test.test(np.ones(N, dtype=bool))
        if hit is not None:
            found = (flight.t, *hit)
            break
    assert found is not None and first is not None
    t, index, deficit = found
    assert index == failed
    assert t >= 20.0 and t - first <= 2.0 + 1e-9
    assert 0.5 < deficit < 1.5


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), duty=st.floats(0.02, 0.3))
def test_no_alarm_on_healthy_pulses(seed, duty):
    """60 s of random pulses at any duty, all thrusters healthy: nothing is reported."""
    flight = Flight(seed, duty=duty)
    test = PulseTest(P, H)
    usable = np.ones(N, dtype=bool)
    while flight.t < 60.0:
        flight.step(test)
        assert test.test(usable) is None


def test_a_valve_sticking_open_is_not_a_failure_of_those_fighting_it():
    """Thruster 3 sticks open at t = 10 s and the one against it fires to hold the platform:
    the steps of that one's pulses are in the velocity, and the bend is the stuck valve's,
    so neither is reported failed."""
    against = int(np.argmin(PUSH.T @ PUSH[:, 3] / np.linalg.norm(PUSH, axis=0)))
    flight = Flight(seed=7, duty=0.0)
    test = PulseTest(P, H)
    usable = np.ones(N, dtype=bool)
    while flight.t < 20.0:
        if flight.t >= 10.0 - 1e-9:
            flight.stuck[3] = True
        on = np.zeros(N, dtype=bool)
        on[against] = flight.t > 10.2 and flight.rng.random() < 0.8
        flight.step(test, on)
        assert test.test(usable) is None


def test_a_wheel_at_its_speed_limit_stops_the_test():
    """A command that asks the wheel beyond its speed limit (which the wheel may not give)
    keeps every window that holds it from being tested."""
    flight = Flight(seed=1)
    test = PulseTest(P, H)
    usable = np.ones(N, dtype=bool)
    while flight.t < 5.0:
        flight.step(test)
    test.test(usable)
    assert test.score.any()  # tested
    limit = P.wheel_speed_limit
    test.command(flight.t, np.zeros(N, dtype=bool), 0.5, flight.theta, wheel_speed=limit)
    flight.t += H
    test.measure(flight.t, flight.v)
    for _ in range(18):  # the window still holds that command
        flight.step(test)
        assert test.test(usable) is None and not test.score.any()
    for _ in range(3):
        flight.step(test)
    test.test(usable)
    assert test.score.any()


def test_the_encoder_takes_the_wheel_out():
    """The wheel at its speed limit gives none of the torque it is asked for: with the
    encoder's readings the test goes on (the body's share of the angular momentum does not
    see the wheel) and finds nothing; a thruster failing then is still found."""
    flight = Flight(seed=4, duty=np.where(np.arange(N) == 2, 0.25, 0.05))
    test = PulseTest(P, H)
    usable = np.ones(N, dtype=bool)
    speed, limit = 0.0, P.wheel_speed_limit
    found = None
    while flight.t < 30.0:
        if flight.t >= 20.0 - 1e-9:
            flight.gives[2] = 0.0
        on = flight.rng.random(N) < np.where(np.arange(N) == 2, 0.25, 0.05)
        # the wheel held at its limit: asked for 1 N m, it gives nothing
        test.command(flight.t, on, 1.0, flight.theta, wheel_speed=limit)
        given = on * flight.gives
        body = PUSH @ given
        flight.v = flight.v + M_INV * world(flight.theta, body + flight.drift) * H
        flight.t += H
        test.wheel(flight.t, speed + flight.rng.normal(0.0, 0.1))
        test.measure(flight.t, flight.v + flight.rng.normal(0.0, SIGMA))
        hit = test.test(usable)
        if flight.t < 20.0:
            assert hit is None
        elif hit is not None:
            found = (flight.t, hit[0])
            break
    assert found is not None and found[1] == 2 and found[0] < 24.0


def test_warm_up_loads_every_kernel_a_flight_uses_and_leaves_the_test_alone():
    """After warm_up, a flight with and without the encoder (and a failure found) needs no
    kernel compiled or loaded for another signature, and the test itself saw nothing."""
    kernels = (faults._increments, faults._window_test)  # those called from Python
    test = PulseTest(P, H)
    test.warm_up()
    loaded = [len(k.signatures) for k in kernels]
    assert min(loaded) >= 1
    assert len(test._commands) == len(test._samples) == len(test._wheel) == 0
    assert test._variance is None
    flight = Flight(seed=7, duty=np.where(np.arange(N) == 1, 0.25, 0.05))
    found = None
    while flight.t < 30.0 and found is None:
        if flight.t >= 20.0 - 1e-9:
            flight.gives[1] = 0.0
        flight.step(test, tau=0.01)
        if flight.t > 10.0:
            test.wheel(flight.t, 0.0)
        found = test.test(np.ones(N, dtype=bool))
    assert found is not None and found[0] == 1
    assert [len(k.signatures) for k in kernels] == loaded


def test_samples_without_a_velocity_leave_the_monitor_on_its_regression():
    """A capture that gives only the pose (NaN velocity) never readies the pulse test, and
    the monitor judges on the estimate's residuals as before."""
    monitor = ThrusterMonitor(P, H)
    for k in range(40):
        monitor.command(k * H, np.ones(N, dtype=bool), 0.0, 0.0)
        monitor.measure((k + 1) * H, np.full(3, np.nan))
    assert not monitor.pulses.ready
    rng = np.random.default_rng(11)
    usable = np.ones(N, dtype=bool)
    found = None
    for _ in range(60):
        on = rng.random(N) < 0.2
        on[6] = rng.random() < 0.4
        residual = rng.normal(0.0, 0.5, 3) - (PUSH[:, 6] if on[6] else 0.0)
        found = monitor.update(residual, on, usable) or found
    assert found == (6, "failed")


def test_closed_loop_failure_found_within_two_seconds(tmp_path):
    """The semicircle on the hardware-like plant with thruster 7 (the one it needs most then)
    failing at t = 30 s, through the command line: the controller finds it within 2 s from
    the motion capture's samples, isolates it, and the track holds within 5 cm."""
    out = tmp_path / "run"
    subprocess.run(
        [sys.executable, "-m", "flatfloor.cli", "run", "semicircle", "--config",
         str(CONFIGS / "paper_hardware.yaml"), "--set",
         "plant.fault_schedule=[{thruster: 7, at: 30, fault: failed}]", "--seed", "0",
         "--out", str(out), "--quiet"], check=True)
    events = json.loads((out / "events.json").read_text())
    found = [e for e in events if e["source"] == "controller"]
    assert len(found) == 1 and "thruster 7 found failed" in found[0]["event"]
    assert 30.0 < found[0]["t"] <= 32.0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["e_xy_paper_m"] <= 0.05


@settings(max_examples=20, deadline=None)
@given(n=st.integers(1, 900), cut=st.floats(0.0, 1000.0))
def test_the_window_buffer_keeps_the_newest_rows(n, cut):
    """_Rows: after n appends (past its capacity, it forgets the oldest half) and a drop,
    it holds exactly the newest rows stamped at or after the cut, in order, with their
    values."""
    from flatfloor.control.faults import _Rows

    rows = _Rows((2,), capacity=64)
    for k in range(n):
        rows.append(float(k), np.array([k, -k]))
    rows.drop_before(cut)
    kept = rows.times
    assert np.all(np.diff(kept) > 0)
    assert len(kept) == 0 or kept[0] >= min(cut, kept[-1])
    assert len(kept) == 0 or kept[-1] == n - 1
    assert len(kept) <= 64 and (len(kept) > 0 or cut > n - 1)
    np.testing.assert_array_equal(rows.values[:, 0], kept)
    np.testing.assert_array_equal(rows.values[:, 1], -kept)
