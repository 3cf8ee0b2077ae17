"""The Kalman filter observer: consistency, dropouts, latency, wrapping, gating, determinism.

The truth is the numpy dynamics (:func:`flatfloor.model.dynamics.xdot`) driven by random binary
thruster commands, with the disturbances the filter's process noise describes (held over each
period: world-frame accelerations, body angular acceleration, thruster force and wheel torque
errors), and measured by the real sensor nodes (:class:`MotionCapture`,
:class:`WheelEncoderSensor`). The filter is thus matched to the truth and its normalised
estimation error squared (NEES) must be chi-square distributed with 7 dof.
"""

import copy
import functools
import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.stats import chi2

from flatfloor.control.observer import KalmanFilter, MeasurementSync, measurement_covariance
from flatfloor.io.config import ObserverConfig, load_config
from flatfloor.model import se2
from flatfloor.model.dynamics import jacobians, rk4_step, xdot
from flatfloor.model.platform import Platform
from flatfloor.runtime.messages import MocapPose, PlatformState, WheelEncoder
from flatfloor.sim.sensors import MotionCapture, WheelEncoderSensor, sensor_rngs, yaw_quaternion

CFG = load_config()
PLATFORM = Platform.from_config(CFG.platform)
H = 0.1  # controller period [s]
SUBSTEPS = 2  # truth RK4 steps per period (the truth is also sampled at the half period)


def make_filter(**observer: object) -> KalmanFilter:
    cfg = ObserverConfig(**observer) if observer else CFG.observer
    return KalmanFilter(PLATFORM, H, CFG.sensors, cfg)


@dataclass
class Run:
    """A simulated run: ``x[k]`` truth at ``t[k] = k H``, ``x_mid[k]`` at ``t[k] + H/2``,
    ``u[k]`` the command sent at ``t[k]`` (held over [t_k, t_{k+1})), ``y[k]`` and
    ``y_mid[k]`` the measurements of ``x[k]`` and ``x_mid[k]``."""

    t: np.ndarray
    x: np.ndarray
    x_mid: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_mid: np.ndarray


def _measure(mocap: MotionCapture, enc: WheelEncoderSensor, x: np.ndarray, t: float) -> np.ndarray:
    stamp = int(round(t * 1e9))
    state = PlatformState(stamp, x.copy())
    y = np.empty(7)
    y[:6] = mocap.measure(state).as_vector()
    y[6] = enc.step(stamp, {"state": state})["speed"].speed
    return y


@functools.lru_cache(maxsize=16)
def simulate(
    n: int,
    seed: int,
    *,
    x0: tuple[float, ...] | None = None,
    fire_probability: float = 0.15,
    process_noise: bool = True,
    mid: bool = False,
) -> Run:
    """n periods of the truth under random binary thrusts (velocities kept bounded); with
    ``mid`` the truth is also measured half-way through each period. Cached: treat the
    result as read-only."""
    rng = np.random.default_rng(seed)
    mocap = MotionCapture(CFG.sensors, sensor_rngs(seed)[0])
    enc = WheelEncoderSensor(CFG.sensors, sensor_rngs(seed)[1])
    obs = CFG.observer
    forces = PLATFORM.forces
    torque_arm = PLATFORM.wrench_matrix[2, 1:]
    body_dirs = PLATFORM.wrench_matrix[:2, 1:]
    x = np.zeros(7) if x0 is None else np.array(x0, dtype=float)
    xs, mids, us, ys, ymids = [], [], [], [], []
    for k in range(n):
        t = k * H
        on = rng.random(PLATFORM.n_thrusters) < fire_probability
        # never push further a speed or spin that is already large
        if abs(x[5]) > 0.2:
            on &= torque_arm * x[5] <= 0
        c, s = math.cos(x[2]), math.sin(x[2])
        world = np.array([[c, -s], [s, c]]) @ body_dirs
        if math.hypot(x[3], x[4]) > 0.15:
            on &= x[3:5] @ world <= 0
        u = np.empty(PLATFORM.nu)
        u[0] = rng.uniform(-0.05, 0.05) - 0.01 * x[6]
        u[1:] = forces * on
        u_true, ext = u.copy(), (0.0, 0.0, 0.0, 0.0)
        if process_noise:
            u_true[0] += obs.wheel_torque_noise * rng.standard_normal()
            u_true[1:] *= 1.0 + obs.thruster_force_error * rng.standard_normal(len(forces))
            a = obs.accel_noise * rng.standard_normal(2)
            alpha = obs.angular_accel_noise * rng.standard_normal()
            ext = (PLATFORM.mass * a[0], PLATFORM.mass * a[1], PLATFORM.inertia * alpha, 0.0)
        xs.append(x.copy())
        ys.append(_measure(mocap, enc, x, t))
        us.append(u)
        dt = H / SUBSTEPS
        for j in range(SUBSTEPS):
            k1 = xdot(x, u_true, PLATFORM, ext)
            k2 = xdot(x + 0.5 * dt * k1, u_true, PLATFORM, ext)
            k3 = xdot(x + 0.5 * dt * k2, u_true, PLATFORM, ext)
            k4 = xdot(x + dt * k3, u_true, PLATFORM, ext)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            if mid and j == SUBSTEPS // 2 - 1:
                mids.append(x.copy())
                ymids.append(_measure(mocap, enc, x, t + H / 2))
    return Run(
        np.arange(n) * H, np.array(xs), np.array(mids), np.array(us), np.array(ys),
        np.array(ymids),
    )


def initial_estimate(run: Run, seed: int) -> np.ndarray:
    """The first truth state plus an error drawn from the default P0 = R."""
    r = measurement_covariance(CFG.sensors)
    return run.x[0] + np.random.default_rng(1000 + seed).multivariate_normal(np.zeros(7), r)


def filter_run(
    run: Run,
    kf: KalmanFilter | None = None,
    *,
    delay: int = 0,
    compensate: bool = True,
    measured: np.ndarray | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Estimates (N, 7) and covariances (N, 7, 7) at every tick; the measurement of tick k is
    available at tick k + delay (and stamped k unless not ``compensate``)."""
    kf = kf or make_filter()
    kf.reset(initial_estimate(run, seed), t0=0.0)
    n = len(run.t)
    est, cov = np.empty((n, 7)), np.empty((n, 7, 7))
    for k in range(n):
        j = k - delay
        have = j >= 0 and (measured is None or measured[j])
        y = run.y[j] if have else None
        y_time = (run.t[j] if compensate else run.t[k]) if have else None
        u_prev = run.u[k - 1] if k else np.zeros(PLATFORM.nu)
        est[k] = kf.step(run.t[k], y, y_time, u_prev)
        cov[k] = kf.P
    return est, cov


def nees(est: np.ndarray, cov: np.ndarray, truth: np.ndarray) -> np.ndarray:
    e = se2.diff(est, truth)
    return np.einsum("ki,kij,kj->k", e, np.linalg.inv(cov), e)


# ----------------------------------------------------------------------------- the model


@pytest.mark.parametrize("seed", range(3))
def test_prediction_agrees_with_the_one_dynamics_definition(seed):
    rng = np.random.default_rng(seed)
    kf = make_filter()
    for _ in range(20):
        x = np.r_[rng.normal(size=2), rng.uniform(-np.pi, np.pi), rng.uniform(-0.5, 0.5, 2),
                  rng.uniform(-0.52, 0.52), rng.uniform(-30, 30)]
        u = np.r_[rng.uniform(-1, 1), PLATFORM.forces * (rng.random(8) < 0.5)]
        kf.reset(x)
        pred = kf.step(H, None, None, u)
        ref = x.copy()
        for _ in range(50):
            ref = rk4_step(ref, u, PLATFORM, H / 50)
        err = np.abs(se2.diff(pred, ref))
        assert err[[0, 1, 2, 5, 6]].max() < 1e-7
        assert err[[3, 4]].max() < 1e-5  # rotation during the period, to second order


def test_transition_matrix_is_the_exact_exponential_of_the_jacobian():
    kf = make_filter()
    x = np.array([0.3, -0.2, 2.9, 0.1, -0.05, 0.4, 5.0])
    u = np.r_[0.2, PLATFORM.forces * np.array([1, 0, 0, 1, 1, 0, 0, 0])]
    kf.reset(x)
    kf.step(H, None, None, u)
    f = kf._nodes[0].f
    a, _ = jacobians(x, u, PLATFORM)
    np.testing.assert_allclose(f, expm(a * H), atol=1e-14)
    # and close to the finite-difference Jacobian of the flow over the period
    fd = np.empty((7, 7))
    for i in range(7):
        d = np.zeros(7)
        d[i] = 1e-6
        fd[:, i] = (rk4_step(x + d, u, PLATFORM, H) - rk4_step(x - d, u, PLATFORM, H)) / 2e-6
    np.testing.assert_allclose(f, fd, atol=2e-5)


def test_u_sent_is_the_command_held_over_the_interval_ending_at_t():
    kf = make_filter(accel_noise=0.0)
    kf.reset(np.zeros(7), t0=5.0)
    fire = np.zeros(PLATFORM.nu)
    fire[1] = PLATFORM.forces[0]  # thruster 0: +y body force, +r f torque
    # the first call at t0: the interval is empty, its command is not used
    np.testing.assert_array_equal(kf.step(5.0, None, None, fire), np.zeros(7))
    x = kf.step(5.0 + H, None, None, fire)
    assert x[4] == pytest.approx(PLATFORM.forces[0] / PLATFORM.mass * H, rel=1e-2)
    assert x[5] == pytest.approx(PLATFORM.forces[0] * 0.35 / PLATFORM.inertia * H, rel=1e-9)
    assert kf.t == pytest.approx(5.0 + H)


def test_bad_calls_are_errors():
    kf = make_filter()
    kf.reset(np.zeros(7), t0=1.0)
    with pytest.raises(ValueError, match="backwards"):
        kf.step(0.5, None, None, np.zeros(9))
    with pytest.raises(ValueError, match="shape"):
        kf.step(1.1, None, None, np.zeros(3))
    with pytest.raises(ValueError, match="after t"):
        kf.step(1.1, np.zeros(7), 1.3, np.zeros(9))
    with pytest.raises(ValueError, match="finite"):
        kf.step(1.2, None, None, np.full(9, np.nan))


def test_saturated_wheel_is_not_predicted_past_its_speed_limit():
    kf = make_filter()
    limit = PLATFORM.wheel_speed_limit
    kf.reset(np.r_[np.zeros(6), limit - 0.5])
    x = kf.step(H, None, None, np.r_[5.0, np.zeros(8)])  # above the torque limit too
    assert x[6] == pytest.approx(limit)
    # the body feels only the reaction of the torque that was delivered
    delivered = 0.5 * PLATFORM.wheel_inertia / H
    assert x[5] == pytest.approx(-delivered / PLATFORM.inertia * H)


# ----------------------------------------------------------------------------- (1) consistency


def test_filter_is_consistent_nees_within_chi_square_bounds():
    """Time-averaged NEES over several matched runs within its 95 % chi-square bounds.

    Consecutive NEES values of one run are correlated (the filter has memory of a few
    periods), so the bound chi2.ppf(…, 7N)/N, which assumes N independent samples, is
    applied to samples taken every 10th tick of 4 independent runs; the mean over all ticks
    is reported beside it and held to the same interval.
    """
    values = []
    for seed in range(4):
        run = simulate(2000, seed)
        est, cov = filter_run(run, seed=seed)
        values.append(nees(est, cov, run.x))
    values = np.array(values)
    thinned = values[:, ::10].ravel()
    lo, hi = chi2.ppf([0.025, 0.975], 7 * thinned.size) / thinned.size
    print(f"NEES thinned {thinned.mean():.3f} in [{lo:.3f}, {hi:.3f}]; all {values.mean():.3f}")
    assert lo <= thinned.mean() <= hi
    assert lo <= values.mean() <= hi
    # per run too, with the bound of its thinned samples
    n = values[0, ::10].size
    lo1, hi1 = chi2.ppf([0.005, 0.995], 7 * n) / n
    assert np.all((values[:, ::10].mean(axis=1) > lo1) & (values[:, ::10].mean(axis=1) < hi1))
