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

from flatfloor.config import ObserverConfig, load_config
from flatfloor.control.nodes import ObserverNode
from flatfloor.control.observer import (
    KalmanFilter,
    MeasurementSync,
    _update_kernel,
    _update_partial_kernel,
    measurement_covariance,
)
from flatfloor.messages.types import MocapPose, PlatformState, WheelEncoder
from flatfloor.model import se2
from flatfloor.model.dynamics import jacobians, rk4_step, xdot
from flatfloor.model.se2 import yaw_quaternion
from flatfloor.sim.sensors import MotionCapture, WheelEncoderSensor, sensor_rngs

CFG = load_config()
PLATFORM = CFG.platform.to_platform()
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
    # and close to the finite-difference Jacobian of the flow over the period (it differs by
    # the rotation of ∂a/∂θ during the period: ~θ̇ h of a 1e-3 entry)
    fd = np.empty((7, 7))
    for i in range(7):
        d = np.zeros(7)
        d[i] = 1e-6
        fd[:, i] = (rk4_step(x + d, u, PLATFORM, H) - rk4_step(x - d, u, PLATFORM, H)) / 2e-6
    np.testing.assert_allclose(f, fd, atol=1e-4)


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


NEES_SEEDS = range(4)
NEES_STEPS = 2000
NEES_THIN = 20  # ticks between samples taken as independent (autocorrelation < 0.05)


def test_filter_is_consistent_nees_within_chi_square_bounds():
    """Time-averaged NEES of matched runs within its 95 % chi-square bounds (7 dof).

    The bound chi2.ppf([0.025, 0.975], 7N)/N holds for N *independent* samples. Consecutive
    NEES values of one run are not: the filter remembers a few periods (autocorrelation 0.8
    at one tick, 0.3 at 5, 0.1 at 10, 0.02 at 20), and the spread of a run's 2000-tick mean
    is about three times the independent-sample value. So the bound is applied to every 20th
    tick of 4 independent runs (N = 400); the mean over all ticks is printed beside it.
    """
    runs, ratios = [], []
    for seed in NEES_SEEDS:
        run = simulate(NEES_STEPS, seed)
        est, cov = filter_run(run, seed=seed)
        runs.append(nees(est, cov, run.x))
        ratios.append(se2.diff(est, run.x) ** 2 / np.einsum("kii->ki", cov))
    values = np.array(runs)
    thinned = values[:, ::NEES_THIN]
    n = thinned.size
    lo, hi = chi2.ppf([0.025, 0.975], 7 * n) / n
    print(
        f"NEES every {NEES_THIN}th tick: {thinned.mean():.3f} in [{lo:.3f}, {hi:.3f}] "
        f"(N = {n}); all ticks {values.mean():.3f}; per run {values.mean(axis=1).round(3)}"
    )
    assert lo <= thinned.mean() <= hi
    # no run is off on its own (99 % bounds of one run's thinned samples)
    n1 = thinned.shape[1]
    lo1, hi1 = chi2.ppf([0.005, 0.995], 7 * n1) / n1
    assert np.all((thinned.mean(axis=1) > lo1) & (thinned.mean(axis=1) < hi1))
    # and each state's normalised error squared is near 1 (no component over- or
    # under-confident)
    ratio = np.concatenate(ratios)[::NEES_THIN].mean(axis=0)
    print(f"per-state e_i^2 / P_ii: {ratio.round(3)}")
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio


# ----------------------------------------------------------------------------- (2) dropouts


def test_missing_measurements_are_prediction_only_and_a_dropout_burst_recovers():
    run = simulate(NEES_STEPS, 0)
    n_meas = np.ones(len(run.t), dtype=bool)
    start, burst = 500, 10  # 1 s without measurements
    n_meas[start : start + burst] = False
    kf = make_filter()
    est, cov = filter_run(run, kf, measured=n_meas)
    ref_est, ref_cov = filter_run(run)
    np.testing.assert_array_equal(est[:start], ref_est[:start])
    # during the burst: covariance grows at every tick, the estimate follows the model
    traces = np.trace(cov[start - 1 : start + burst], axis1=1, axis2=2)
    assert np.all(np.diff(traces) > 0)
    x = est[start - 1].copy()
    for k in range(start, start + burst):
        for _ in range(10):
            x = rk4_step(x, run.u[k - 1], PLATFORM, H / 10)
        x[2] = se2.wrap(x[2])
        np.testing.assert_allclose(se2.diff(est[k], x), 0.0, atol=1e-6)
    # ... and the truth stays within the grown covariance
    err = np.abs(se2.diff(est, run.x))[start : start + burst]
    sig = np.sqrt(np.einsum("kii->ki", cov[start : start + burst]))
    assert np.all(err < 4 * sig)
    # after it: the first measurement is accepted and the filter is back to normal in 2 s
    assert kf.rejected == 0
    after = start + burst + 20
    np.testing.assert_allclose(np.diag(cov[after]), np.diag(ref_cov[after]), rtol=0.05)
    assert np.abs(se2.diff(est[after:], ref_est[after:])).max(axis=0)[:3].max() < 2e-3


# ----------------------------------------------------------------------------- (3) latency


def _latency_run(latency: float, compensate: bool) -> float:
    """RMS position error [m] of a filter whose mocap samples arrive ``latency`` late."""
    run = simulate(1200, 7, mid=True)
    kf = make_filter()
    kf.reset(initial_estimate(run, 7))
    steps = int(math.floor(latency / H + 1e-9))
    half = abs(latency / H - steps - 0.5) < 1e-9  # sampled half-way through a period
    err = []
    for k in range(len(run.t)):
        j = k - steps - (1 if half else 0)
        y = y_time = None
        if j >= 0:
            y = run.y_mid[j] if half else run.y[j]
            taken = run.t[j] + (H / 2 if half else 0.0)
            y_time = taken if compensate else run.t[k]
        x = kf.step(run.t[k], y, y_time, run.u[k - 1] if k else np.zeros(9))
        if k >= 100:
            err.append(np.hypot(*(x[:2] - run.x[k, :2])))
    return float(np.sqrt(np.mean(np.square(err))))


@pytest.mark.parametrize(("latency", "max_ratio"), [(0.05, 0.5), (0.1, 0.3), (0.2, 0.2)])
def test_latency_compensation_beats_treating_late_measurements_as_current(latency, max_ratio):
    """The 0.05 s case is sampled half-way through a period (a node is inserted there)."""
    on_time = _latency_run(0.0, True)
    compensated = _latency_run(latency, True)
    naive = _latency_run(latency, False)
    print(f"latency {latency}: rms position error on time {on_time * 1e3:.2f} mm, "
          f"compensated {compensated * 1e3:.2f} mm, uncompensated {naive * 1e3:.2f} mm")
    assert compensated < max_ratio * naive
    assert compensated < 1.6 * on_time


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_a_late_measurement_gives_the_estimate_it_would_have_given_on_time(delay):
    """Rolling back is exact: the filter at tick k with measurements up to k − delay equals a
    filter that got them on time and then predicted to k with the same commands.

    Exact for the linear model; here to first order in the correction, because the stored
    intervals are carried linearised about the state first predicted (the difference is
    ~1e-4 of a standard deviation, in the estimate and in the covariance).
    """
    run = simulate(NEES_STEPS, 1)
    late, on_time = make_filter(), make_filter()
    x0 = initial_estimate(run, 1)
    late.reset(x0)
    on_time.reset(x0)
    worst_x = worst_p = 0.0
    snapshots: dict[int, KalmanFilter] = {}  # the on-time filter at each recent tick
    for k in range(300):
        u = run.u[k - 1] if k else np.zeros(9)
        j = k - delay
        x_late = late.step(run.t[k], run.y[j] if j >= 0 else None, run.t[j], u)
        on_time.step(run.t[k], run.y[k], run.t[k], u)
        if j >= 0 and k >= 20:
            ref = copy.deepcopy(snapshots[j])
            for i in range(j + 1, k + 1):
                ref.step(run.t[i], None, None, run.u[i - 1])
            sig = np.sqrt(np.diag(ref.P))
            worst_x = max(worst_x, np.abs(se2.diff(x_late, ref.x) / sig).max())
            worst_p = max(worst_p, np.abs((late.P - ref.P) / np.outer(sig, sig)).max())
        snapshots[k] = copy.deepcopy(on_time)
        snapshots.pop(k - delay - 1, None)
    assert worst_x < 1e-3
    assert worst_p < 1e-3


def test_measurements_out_of_order_and_off_the_tick_grid_are_fused_at_their_time():
    run = simulate(400, 2, mid=True)
    ordered, shuffled = make_filter(), make_filter()
    for kf in (ordered, shuffled):
        kf.reset(initial_estimate(run, 2))
    for k in range(300):
        u = run.u[k - 1] if k else np.zeros(9)
        ordered.step(run.t[k], None, None, u)
        shuffled.step(run.t[k], None, None, u)
        if k >= 3:
            # two samples half a period apart, delivered newest first to one of the filters
            pair = [(run.y_mid[k - 3], run.t[k - 3] + H / 2), (run.y[k - 2], run.t[k - 2])]
            for y, tau in pair:
                ordered.step(run.t[k], y, tau, u)
            for y, tau in pair[::-1]:
                shuffled.step(run.t[k], y, tau, u)
    np.testing.assert_allclose(se2.diff(ordered.x, shuffled.x), 0.0, atol=1e-9)
    np.testing.assert_allclose(ordered.P, shuffled.P, rtol=1e-6)
    assert ordered.rejected == shuffled.rejected == 0
    assert np.abs(se2.diff(ordered.x, run.x[299]))[:2].max() < 0.02


def test_measurements_older_than_the_history_are_ignored_and_counted():
    kf = make_filter(history=0.5)
    kf.reset(np.zeros(7))
    for k in range(1, 11):
        kf.step(k * H, None, None, np.zeros(9))
    p = kf.P
    kf.step(1.1, np.ones(7), 0.3, np.zeros(9))  # 0.8 s old
    assert kf.stale == 1 and kf.rejected == 0
    np.testing.assert_array_equal(kf.x, np.zeros(7))
    kf.step(1.2, np.zeros(7), 0.75, np.zeros(9))  # 0.45 s old: fused
    assert kf.stale == 1 and kf.rejected == 0
    assert np.trace(kf.P) < np.trace(p)


# ----------------------------------------------------------------------------- (4) wrapping


def test_steady_rotation_through_pi_is_tracked_without_a_jump():
    omega = 0.5  # [rad/s]: through ±π every 12.6 s
    run = simulate(600, 3, x0=(0.0, 0.0, 2.5, 0.0, 0.0, omega, 0.0), fire_probability=0.0)
    est, cov = filter_run(run, seed=3)
    assert np.all((est[:, 2] >= -np.pi) & (est[:, 2] < np.pi))
    crossings = np.flatnonzero(np.abs(np.diff(run.x[:, 2])) > np.pi)
    assert crossings.size == 0  # the truth heading is unwrapped; the estimate wraps
    wraps = np.flatnonzero(np.abs(np.diff(est[:, 2])) > np.pi)
    assert wraps.size >= 3
    step = se2.wrap(np.diff(est[:, 2]))
    assert np.abs(step - omega * H).max() < 0.02
    err = se2.diff(est, run.x)
    assert np.abs(err[:, 2]).max() < 5 * math.radians(CFG.sensors.sigma_angle_deg)
    values = nees(est, cov, run.x)
    assert values.max() < chi2.isf(1e-4, 7)
    near = np.concatenate([w + np.arange(-2, 3) for w in wraps])
    assert values[near].max() < chi2.isf(1e-3, 7)


def test_reset_wraps_the_heading():
    kf = make_filter()
    kf.reset(np.r_[0.0, 0.0, 3.0 * np.pi, np.zeros(4)])
    assert kf.x[2] == pytest.approx(-np.pi)


# ----------------------------------------------------------------------------- (5) gating


def test_nan_and_outlier_measurements_are_rejected_and_counted():
    run = simulate(200, 4)
    good, bad = make_filter(), make_filter()
    for kf in (good, bad):
        kf.reset(initial_estimate(run, 4))
    y_prev = run.y[0]
    for k in range(150):
        u = run.u[k - 1] if k else np.zeros(9)
        y = run.y[k].copy()
        y_good = y
        if k == 50:
            y = np.full(7, np.nan)
        elif k == 60:
            y[6] = np.nan  # no wheel speed: the other six are fused, by both filters
        elif k == 70:
            y[0] += 1.0  # a 1 m outlier
        elif k == 80:
            y[2] = se2.wrap(y[2] + np.pi / 2)
        if k in (50, 70, 80):
            y_good = None  # the reference filter simply misses these
        bad.step(run.t[k], y, run.t[k], u)
        if k in (51, 71):
            # the same bad sample delivered again (a topic keeps its last value)
            bad.step(run.t[k], y_prev, run.t[k - 1], u)
        good.step(run.t[k], y_good, run.t[k], u)
        y_prev = y
        np.testing.assert_array_equal(bad.x, good.x)
        np.testing.assert_array_equal(bad.P, good.P)
    assert bad.rejected == 3 and good.rejected == 0
    assert bad.reinitialised == 0


def test_gate_is_the_chi_square_quantile_of_the_configured_probability():
    assert make_filter().gate == pytest.approx(chi2.isf(1e-6, 7))
    assert make_filter(gate_probability=1e-3).gate == pytest.approx(chi2.isf(1e-3, 7))


def test_persistent_disagreement_reinitialises_from_the_measurements():
    run = simulate(200, 5)
    kf = make_filter(max_rejections=5)
    kf.reset(initial_estimate(run, 5) + np.r_[0.5, np.zeros(6)])
    for k in range(20):
        kf.step(run.t[k], run.y[k], run.t[k], run.u[k - 1] if k else np.zeros(9))
    assert kf.rejected == 5 and kf.reinitialised == 1
    assert np.abs(se2.diff(kf.x, run.x[19]))[:2].max() < 0.02
    never = make_filter(max_rejections=0)
    never.reset(initial_estimate(run, 5) + np.r_[0.5, np.zeros(6)])
    for k in range(20):
        never.step(run.t[k], run.y[k], run.t[k], run.u[k - 1] if k else np.zeros(9))
    assert never.rejected == 20 and never.reinitialised == 0


# ----------------------------------------------------------------------------- pose-only


POSE_ONLY = np.array([0, 1, 2, 6])  # what a geometry_msgs/PoseStamped and the encoder give


def test_pose_only_stream_estimates_the_velocity_through_the_node():
    # constant velocity and spin, no command: a real motion capture publishing
    # geometry_msgs/PoseStamped (MocapPose with NaN velocity) and the wheel encoder
    v, w, speed = np.array([0.05, -0.03]), 0.02, 3.0
    x_true0 = np.array([0.2, -0.1, 3.0, v[0], v[1], w, speed])
    kf = make_filter()
    node = ObserverNode(kf, PLATFORM, np.zeros(7), int(H * 1e9))
    node.reset(0)
    # start at rest with the pose measured once, the rates unknown to ±(0.1 m/s, 0.05 rad/s)
    p0 = kf.R
    p0[3, 3] = p0[4, 4] = 0.1**2
    p0[5, 5] = 0.05**2
    x0 = x_true0.copy()
    x0[3:6] = 0.0
    kf.reset(x0, p0, 0.0)
    rng = np.random.default_rng(7)
    sig = kf.R.diagonal() ** 0.5
    n = 600
    err, sd = np.empty((n, 7)), np.empty((n, 7))
    for k in range(n):
        t = k * H
        t_ns = int(round(t * 1e9))
        truth = x_true0 + t * np.r_[v, w, 0.0, 0.0, 0.0, 0.0]
        theta = float(se2.wrap(truth[2] + sig[2] * rng.standard_normal()))
        pose = MocapPose(t_ns, truth[:2] + sig[:2] * rng.standard_normal(2),
                         yaw_quaternion(theta), theta, np.full(2, np.nan), math.nan)
        enc = WheelEncoder(t_ns, speed + sig[6] * rng.standard_normal())
        est = node.step(t_ns, {"mocap": pose, "encoder": enc})["estimate"]
        err[k] = se2.diff(est.x, truth)
        sd[k] = np.sqrt(np.diagonal(est.covariance))
    assert kf.rejected == 0 and kf.inflated == 0 and kf.reinitialised == 0
    assert node.missed == 0
    # the truth has none of the process noise the filter assumes, so its P bounds the actual
    # error (conservative): after the transient the rate errors are within 4 σ of P, whose σ
    # is set by the pose noise (σ_p = 5 mm at 10 Hz over the filter's memory): a few mm/s
    late = slice(n // 2, n)
    assert np.all(np.abs(err[late, 3:6]) <= 4 * sd[late, 3:6])
    assert sd[late, 3:5].max() < 0.005 and sd[late, 5].max() < 0.005
    # root mean square within the σ of P (~3 mm/s), from a 0.05 m/s error at the start
    assert np.sqrt(np.mean(err[late, 3:5] ** 2)) < sd[late, 3:5].max()
    assert abs(np.mean(err[late, 3])) < 1e-3 and abs(np.mean(err[late, 4])) < 1e-3
    # the position stays bounded throughout, at the level of the measurement noise
    assert np.all(np.abs(err[10:, :2]) <= 4 * sd[10:, :2])
    assert np.abs(err[10:, :2]).max() < 3 * sig[0]
    assert np.abs(err[10:, 2]).max() < 3 * sig[2]


def _random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T / n + 0.1 * np.eye(n)


def _numpy_update(x, p, y, r, idx):
    """The Kalman update with H = the rows idx of I, in numpy."""
    h = np.eye(len(x))[idx]
    s = h @ p @ h.T + h @ r @ h.T
    k = p @ h.T @ np.linalg.inv(s)
    nu = h @ y - h @ x
    nu[idx == 2] = se2.wrap(nu[idx == 2])
    xn = x + k @ nu
    xn[2] = se2.wrap(xn[2])
    pn = (np.eye(len(x)) - k @ h) @ p
    return xn, 0.5 * (pn + pn.T), float(nu @ np.linalg.solve(s, nu))


@pytest.mark.parametrize(
    "idx", [POSE_ONLY, np.array([0, 1, 2]), np.array([2]), np.array([0, 3, 5, 6]),
            np.arange(6), np.arange(7)],
)
def test_partial_update_is_the_kalman_update_with_the_selected_rows(idx):
    rng = np.random.default_rng(len(idx) + 10 * int(idx[0]))
    for _ in range(5):
        p, r = _random_spd(rng, 7), _random_spd(rng, 7)
        x = rng.normal(size=7)
        x[2] = 3.1
        y = x + rng.normal(size=7)
        y[2] = -3.1  # the heading innovation wraps: +0.083 rad, not −6.2
        y_nan = np.full(7, np.nan)
        y_nan[idx] = y[idx]
        want = _numpy_update(x, p, y, r, idx)
        got = _update_partial_kernel(x, p, y_nan, r, idx.astype(np.int64))
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)
        assert got[2] == pytest.approx(want[2], rel=1e-12)
    # through the filter, with its R: the same
    kf = make_filter()
    p0 = _random_spd(rng, 7) * 1e-3
    x0 = rng.normal(size=7) * 0.1
    kf.reset(x0, p0, 0.0)
    y = x0 + rng.multivariate_normal(np.zeros(7), p0 + kf.R) * 0.1
    y_nan = np.full(7, np.nan)
    y_nan[idx] = y[idx]
    kf.step(0.0, y_nan, 0.0, np.zeros(PLATFORM.nu))
    want = _numpy_update(x0, p0, y, kf.R, idx)
    np.testing.assert_allclose(kf.x, want[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(kf.P, want[1], rtol=0, atol=1e-12)
    assert kf.rejected == 0


def test_a_full_measurement_takes_the_unchanged_h_equals_i_update():
    rng = np.random.default_rng(3)
    kf = make_filter()
    p, x = _random_spd(rng, 7) * 1e-4, rng.normal(size=7) * 0.1
    y = x + rng.normal(size=7) * 0.01
    want = _update_kernel(x, p, y, kf.R)
    got = kf._update(x, p, y)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    assert got[2] == want[2] and got[3] == kf.gate


@pytest.mark.parametrize("dof", [3, 4])  # the pose alone; the pose and the wheel speed
def test_a_pose_only_measurement_is_gated_with_the_chi_square_of_its_dof(dof):
    idx = np.arange(dof) if dof == 3 else POSE_ONLY
    e = np.zeros(7)
    e[[0, 1, 2]] = [1.0, -0.5, 0.3]  # the innovation direction (pose only)
    probe = make_filter()
    q = probe.gate_for(dof)
    assert q == pytest.approx(chi2.isf(CFG.observer.gate_probability, dof))
    assert q < probe.gate  # well below the 7-dof gate: the test tells the two apart
    s = probe.R + probe.R  # S = P + R with the default P0 = R (diagonal)
    unit = float(e[idx] @ np.linalg.solve(s[np.ix_(idx, idx)], e[idx]))

    def measure(d2: float, **cfg: object) -> KalmanFilter:
        kf = make_filter(**cfg)
        kf.reset(np.zeros(7), t0=0.0)
        y = np.full(7, np.nan)
        y[idx] = math.sqrt(d2 / unit) * e[idx]
        kf.step(0.0, y, 0.0, np.zeros(PLATFORM.nu))
        return kf

    below, above = measure(q * (1 - 1e-3), soft_gate=1.0), measure(q * (1 + 1e-3), soft_gate=1.0)
    assert below.rejected == 0 and np.abs(below.x[:3]).max() > 0
    assert above.rejected == 1 and np.array_equal(above.x, np.zeros(7))
    # between the gate and soft_gate × the gate: fused with the prior inflated
    soft = measure(q * 2.0)
    assert soft.rejected == 0 and soft.inflated == 1
    far = measure(q * CFG.observer.soft_gate * 1.01)
    assert far.rejected == 1 and far.inflated == 0


def test_a_measurement_with_no_finite_component_is_still_rejected():
    run = simulate(40, 6)
    bad, good = make_filter(max_rejections=3), make_filter(max_rejections=3)
    for kf in (bad, good):
        kf.reset(initial_estimate(run, 6))
    for k in range(30):
        u = run.u[k - 1] if k else np.zeros(9)
        missing = 10 <= k < 20  # ten in a row, more than max_rejections
        bad.step(run.t[k], np.full(7, np.nan) if missing else run.y[k], run.t[k], u)
        good.step(run.t[k], None if missing else run.y[k], run.t[k], u)
        np.testing.assert_array_equal(bad.x, good.x)
        np.testing.assert_array_equal(bad.P, good.P)
    assert bad.rejected == 10 and bad.reinitialised == 0 and good.rejected == 0


def test_re_initialisation_from_pose_only_measurements_keeps_the_prior_rates():
    kf = make_filter(max_rejections=3, soft_gate=1.0)
    twin = make_filter()  # the same predictions without any measurement
    x0 = np.array([0.5, 0.0, 0.0, 0.01, -0.02, 0.003, 1.0])  # 0.5 m off: gated out
    for f in (kf, twin):
        f.reset(x0, t0=0.0)
    y = np.full(7, np.nan)
    y[POSE_ONLY] = [0.0, 0.1, 0.2, 1.0]
    u = np.zeros(PLATFORM.nu)
    for k in range(1, 4):
        kf.step(k * H, y.copy(), k * H, u)
        twin.step(k * H, None, None, u)
    assert kf.rejected == 3 and kf.reinitialised == 1
    x, p, prior_x, prior_p = kf.x, kf.P, twin.x, twin.P
    np.testing.assert_allclose(x[POSE_ONLY], y[POSE_ONLY], rtol=0, atol=1e-15)  # wrapped
    rates = np.array([3, 4, 5])
    np.testing.assert_array_equal(x[rates], prior_x[rates])  # not measured: the prior
    np.testing.assert_array_equal(p[np.ix_(POSE_ONLY, POSE_ONLY)],
                                  kf.R[np.ix_(POSE_ONLY, POSE_ONLY)])
    np.testing.assert_array_equal(p[np.ix_(rates, rates)], prior_p[np.ix_(rates, rates)])
    assert not p[np.ix_(POSE_ONLY, rates)].any()
    # and it tracks on from there: the next pose-only samples are fused
    for k in range(4, 10):
        kf.step(k * H, y.copy(), k * H, u)
    assert kf.rejected == 3 and kf.reinitialised == 1


# ----------------------------------------------------------------------------- (6) determinism


def test_estimate_is_deterministic():
    run = simulate(NEES_STEPS, 0)
    a_est, a_cov = filter_run(run, seed=0, delay=2)
    simulate.cache_clear()
    run2 = simulate(NEES_STEPS, 0)
    b_est, b_cov = filter_run(run2, seed=0, delay=2)
    np.testing.assert_array_equal(run.x, run2.x)
    np.testing.assert_array_equal(a_est, b_est)
    np.testing.assert_array_equal(a_cov, b_cov)
    kf = make_filter()
    first = filter_run(run, kf)[0]
    again = filter_run(run, kf)[0]  # reset returns to the same state
    np.testing.assert_array_equal(first, again)


# ----------------------------------------------------------------------------- helpers


def test_measurement_sync_pairs_a_late_pose_with_the_encoder_reading_of_its_time():
    sync = MeasurementSync(history_s=1.0)

    def pose(stamp_ns: int, theta: float) -> MocapPose:
        return MocapPose(stamp_ns, np.array([1.0, 2.0]), yaw_quaternion(theta), theta,
                         np.array([0.1, 0.2]), 0.3)

    # no encoder reading yet: the pose alone, its wheel speed unknown (NaN, not fused)
    y, y_time = sync.pair(pose(0, 0.5), None)
    np.testing.assert_array_equal(y[:6], [1.0, 2.0, 0.5, 0.1, 0.2, 0.3])
    assert math.isnan(y[6]) and y_time == 0.0
    for k in range(5):
        sync.pair(None, WheelEncoder(k * 100_000_000, 10.0 * k))
    y, y_time = sync.pair(pose(200_000_000, 0.5), WheelEncoder(500_000_000, 50.0))
    np.testing.assert_array_equal(y, [1.0, 2.0, 0.5, 0.1, 0.2, 0.3, 20.0])
    assert y_time == pytest.approx(0.2)
    # the same pose again: nothing new
    assert sync.pair(pose(200_000_000, 0.5), WheelEncoder(500_000_000, 50.0)) == (None, None)
    y, _ = sync.pair(pose(250_000_000, 0.5), None)
    assert y[6] == pytest.approx(25.0)  # interpolated


def test_observer_config_keys_are_settable():
    cfg = load_config(overrides=["observer.accel_noise=0.02", "observer.max_rejections=3"])
    assert cfg.observer.accel_noise == 0.02 and cfg.observer.max_rejections == 3
    kf = KalmanFilter(PLATFORM, H, cfg.sensors, cfg.observer)
    r = np.diag(kf.R)
    assert r[0] == pytest.approx(0.005**2) and r[2] == pytest.approx(math.radians(0.5) ** 2)
    assert r[6] == pytest.approx(0.1**2)
