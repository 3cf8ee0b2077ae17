"""The time-varying LQR against independent Riccati solutions and in closed loop."""

import math

import numpy as np
import pytest
import scipy.linalg

from flatfloor.config import TVLQRConfig, load_config
from flatfloor.control.allocation import allocate
from flatfloor.control.trajectory import Trajectory
from flatfloor.control.tvlqr import discretise, lqr_weights, riccati_backward, tvlqr
from flatfloor.model.dynamics import jacobians, rk4_step

P = load_config().platform.to_platform()
H = 0.1


def zoh(a, b, h):
    """Independent ZOH discretisation: scipy's matrix exponential of the augmented matrix."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a
    aug[:n, n:] = b
    e = scipy.linalg.expm(aug * h)
    return e[:n, :n], e[:n, n:]


def dlqr_gain(a, b, q, r, p):
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


def rest_trajectory(duration=30.0, x=(0.3, -0.2, 0.5, 0, 0, 0, 0)):
    xs = np.tile(np.array(x, dtype=float), (2, 1))
    return Trajectory.from_knots([0.0, duration], xs, np.zeros((2, P.nu)), P)


def spinning_trajectory(duration=20.0, omega=0.1, v=(0.02, -0.01)):
    """Coasting: constant velocity and spin, no input (a solution of the dynamics)."""
    t = np.linspace(0.0, duration, 21)
    x = np.zeros((t.size, 7))
    x[:, 0] = 0.1 + v[0] * t
    x[:, 1] = -0.3 + v[1] * t
    x[:, 2] = 3.0 + omega * t  # crosses π: the reference heading is continuous
    x[:, 3], x[:, 4], x[:, 5] = v[0], v[1], omega
    x[:, 6] = 5.0
    return Trajectory.from_knots(t, x, np.zeros((t.size, P.nu)), P)


def accelerating_line(duration=20.0, accel=0.02):
    """Straight line along world x at constant acceleration, heading 0, from rest.

    Thrusters 3 (at (0, r), +x) and 6 (at (0, −r), +x) push m·a/2 each: no torque.
    """
    t = np.linspace(0.0, duration, 11)
    x = np.zeros((t.size, 7))
    x[:, 0] = -1.0 + 0.5 * accel * t**2
    x[:, 1] = 0.5
    x[:, 3] = accel * t
    u = np.zeros((t.size, P.nu))
    u[:, 1 + 3] = u[:, 1 + 6] = 0.5 * P.mass * accel
    return Trajectory.from_knots(t, x, u, P)


def test_discretise_equals_scipy_expm_of_augmented_matrix():
    traj = spinning_trajectory()
    for t in (0.0, 3.3, 17.0):
        a, b = jacobians(traj.state(t), np.linspace(-2, 5, P.nu), P)
        a_d, b_d = discretise(a, b, H)
        a_ref, b_ref = zoh(a, b, H)
        np.testing.assert_allclose(a_d, a_ref, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(b_d, b_ref, rtol=1e-12, atol=1e-15)


def test_discretise_falls_back_to_expm_for_a_general_matrix():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
    a_d, b_d = discretise(a, b, 0.2)
    a_ref, b_ref = zoh(a, b, 0.2)
    np.testing.assert_allclose(a_d, a_ref, rtol=1e-12)
    np.testing.assert_allclose(b_d, b_ref, rtol=1e-12)


def test_bryson_defaults_and_overrides():
    cfg = TVLQRConfig()
    w = lqr_weights(P, cfg)
    np.testing.assert_allclose(w.q[:2], 1 / cfg.max_position_error**2)
    np.testing.assert_allclose(w.q[2], 1 / math.radians(cfg.max_heading_error_deg) ** 2)
    np.testing.assert_allclose(w.q[3:5], 1 / cfg.max_velocity_error**2)
    np.testing.assert_allclose(w.q[5], 1 / math.radians(cfg.max_angular_rate_error_deg) ** 2)
    np.testing.assert_allclose(w.q[6], 1 / cfg.max_wheel_speed_error**2)
    np.testing.assert_allclose(w.r[0], 1 / P.wheel_torque_limit**2)
    np.testing.assert_allclose(w.r[1:], 1 / P.forces**2)
    assert w.qf is None
    given = lqr_weights(P, TVLQRConfig(q=[1.0] * 7, r=[2.0] * 9, qf=[3.0] * 7))
    np.testing.assert_array_equal(given.q, 1.0)
    np.testing.assert_array_equal(given.r, 2.0)
    np.testing.assert_array_equal(given.qf, 3.0)
    with pytest.raises(ValueError, match="controller.r"):
        lqr_weights(P, TVLQRConfig(r=[1.0] * 3))
    with pytest.raises(ValueError, match="positive"):
        lqr_weights(P, TVLQRConfig(r=[0.0] * 9))


def test_time_invariant_recursion_converges_to_solve_discrete_are():
    traj = rest_trajectory(duration=60.0)
    cfg = TVLQRConfig(qf=[1.0] * 7)  # far from the stationary solution on purpose
    ctrl = tvlqr(traj, P, cfg, H)
    w = lqr_weights(P, cfg)
    q, r = np.diag(w.q), np.diag(w.r)
    a_d, b_d = zoh(*jacobians(traj.x[0], np.zeros(P.nu), P), H)
    p_are = scipy.linalg.solve_discrete_are(a_d, b_d, q, r)
    k_are = dlqr_gain(a_d, b_d, q, r, p_are)
    assert ctrl.gains.shape == (600, P.nu, 7)
    np.testing.assert_allclose(ctrl.gains[0], k_are, rtol=1e-6, atol=1e-8 * abs(k_are).max())
    # the hold controller is that same infinite-horizon LQR
    np.testing.assert_allclose(ctrl.hold_gain, k_are, rtol=1e-8, atol=1e-10 * abs(k_are).max())
    np.testing.assert_allclose(ctrl.hold_cost, p_are, rtol=1e-8, atol=1e-10 * abs(p_are).max())
    # and the last gain, one step from Q_f, is not (the recursion really ran from Q_f)
    assert np.max(np.abs(ctrl.gains[-1] - k_are)) > 1e-2 * np.max(np.abs(k_are))


def test_default_terminal_weight_is_the_hold_cost_so_gains_are_stationary_at_rest():
    ctrl = tvlqr(rest_trajectory(), P, TVLQRConfig(), H)
    scale = abs(ctrl.hold_gain).max()
    for k in (0, len(ctrl.times) // 2, -1):
        np.testing.assert_allclose(ctrl.gains[k], ctrl.hold_gain, atol=1e-8 * scale)


@pytest.mark.parametrize("qf", [None, [50.0, 50.0, 10.0, 5.0, 5.0, 1.0, 0.01]])
def test_time_varying_recursion_matches_an_independent_implementation(qf):
    traj = spinning_trajectory(duration=12.3)  # not a multiple of the period
    ctrl = tvlqr(traj, P, TVLQRConfig(qf=qf), H)
    w = lqr_weights(P, TVLQRConfig())
    q, r = np.diag(w.q), np.diag(w.r)
    m = math.ceil(12.3 / H)
    times = H * np.arange(m)
    np.testing.assert_allclose(ctrl.times, times, rtol=0, atol=1e-12)
    # terminal weight: given, or the DARE about the final (moving) state with u_ref(tf)
    x_f, u_f = traj.x[-1], traj.u[-1]
    a_f, b_f = zoh(*jacobians(x_f, u_f, P), H)
    p = np.diag(qf) if qf is not None else scipy.linalg.solve_discrete_are(a_f, b_f, q, r)
    gains = np.empty((m, P.nu, 7))
    for k in range(m - 1, -1, -1):
        a, b = zoh(*jacobians(traj.state(times[k]), traj.input(times[k]), P), H)
        gains[k] = dlqr_gain(a, b, q, r, p)
        p = q + a.T @ p @ (a - b @ gains[k])
    scale = abs(gains).max()
    np.testing.assert_allclose(ctrl.gains, gains, rtol=1e-7, atol=1e-9 * scale)
    # the gains really vary along this plan (B rotates with the heading)
    assert np.max(np.abs(ctrl.gains[0] - ctrl.gains[60])) > 0.1 * scale


def test_riccati_backward_matches_the_textbook_form_on_random_systems():
    rng = np.random.default_rng(7)
    a = np.eye(5) + 0.3 * rng.normal(size=(40, 5, 5))
    b = 0.2 * rng.normal(size=(40, 5, 3))
    q, r = np.diag(rng.uniform(0.1, 10, 5)), np.diag(rng.uniform(0.01, 1, 3))
    gains, p0 = riccati_backward(a, b, q, r, 2.0 * np.eye(5))
    p = 2.0 * np.eye(5)
    for k in range(39, -1, -1):
        kk = dlqr_gain(a[k], b[k], q, r, p)
        np.testing.assert_allclose(gains[k], kk, rtol=1e-9, atol=1e-12)
        p = q + a[k].T @ p @ (a[k] - b[k] @ kk)
    np.testing.assert_allclose(p0, p, rtol=1e-9)


def simulate(ctrl, x0, duration, allocated=False, substeps=10):
    """Closed loop of the relaxed continuous model: u held over each controller period."""
    x = np.array(x0, dtype=float)
    out = []
    for k in range(round(duration / H)):
        t = k * H
        u = ctrl.step(t, x)
        if allocated:
            u = allocate(u, P)
        for _ in range(substeps):
            x = rk4_step(x, u, P, H / substeps)
        out.append((t + H, x.copy()))
    return out


@pytest.mark.parametrize("make", [accelerating_line, spinning_trajectory])
def test_closed_loop_converges_to_the_trajectory_from_a_perturbed_start(make):
    traj = make()
    ctrl = tvlqr(traj, P, TVLQRConfig(), H)
    x0 = traj.state(0.0) + np.array([0.05, -0.04, math.radians(6), 0.01, 0.02, 0.02, 3.0])
    run = simulate(ctrl, x0, traj.duration)
    t_end, x_end = run[-1]
    ref = traj.state(t_end)
    err = x_end - ref
    err[2] = math.remainder(err[2], 2 * math.pi)
    assert np.hypot(err[0], err[1]) < 1e-3
    assert abs(err[2]) < math.radians(0.1)
    assert np.max(np.abs(err[3:6])) < 1e-3
    # the errors decay along the way
    mid_t, mid_x = run[len(run) // 4]
    assert np.hypot(*(mid_x[:2] - traj.state(mid_t)[:2])) < 0.03


def test_allocated_thrusters_give_the_same_closed_loop():
    """The allocation keeps the wrench, so the loop with non-negative thrusters is the same
    (as long as the wheel torque is within its limit)."""
    traj = accelerating_line(duration=6.0)
    ctrl = tvlqr(traj, P, TVLQRConfig(), H)
    x0 = traj.state(0.0) + np.array([0.02, 0.01, 0.02, 0.0, 0.0, 0.0, 0.0])
    relaxed = simulate(ctrl, x0, 6.0)
    pushed = simulate(ctrl, x0, 6.0, allocated=True)
    for (_, a), (_, b) in zip(relaxed, pushed, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_after_the_plan_it_holds_the_final_rest_state():
    t = np.linspace(0.0, 10.0, 11)
    s = t / 10.0
    x = np.zeros((11, 7))
    x[:, 0] = 0.2 * (3 * s**2 - 2 * s**3)  # smooth rest-to-rest (inputs need not match)
    x[:, 3] = 0.2 * (6 * s - 6 * s**2) / 10.0
    traj = Trajectory.from_knots(t, x, np.zeros((11, P.nu)), P)
    ctrl = tvlqr(traj, P, TVLQRConfig(), H)
    np.testing.assert_array_equal(ctrl.hold_input, 0.0)
    np.testing.assert_array_equal(ctrl.hold_state, traj.x[-1])
    x0 = x[-1] + np.array([0.03, -0.02, 0.05, 0.0, 0.01, 0.0, 0.0])
    # start the loop after the end of the plan: it must regulate to the final state
    xs = x0.copy()
    for k in range(300):
        u = ctrl.step(10.0 + k * H, xs)
        for _ in range(10):
            xs = rk4_step(xs, u, P, H / 10)
    np.testing.assert_allclose(xs[:6], traj.x[-1][:6], atol=1e-4)


def test_tick_selection_and_hold():
    traj = accelerating_line(duration=2.0)
    ctrl = tvlqr(traj, P, TVLQRConfig(), H)
    assert len(ctrl.times) == 20
    assert ctrl.tick(0.29999999999999999) == 3  # 0.3 in floating point
    assert ctrl.tick(0.3 - 0.01) == 2
    assert ctrl.tick(-5.0) == 0
    assert ctrl.tick(1.95) == 19
    assert ctrl.tick(2.0) == 20  # past the last tick's period: the hold
    x_ref, u_ref, k = ctrl.reference(2.0)
    assert k is ctrl.hold_gain
    np.testing.assert_array_equal(x_ref, traj.x[-1])
    # a moving final state: the hold input is the plan's last input
    np.testing.assert_array_equal(ctrl.hold_input, traj.u[-1])
    # on and off the ticks the law is u_ref(t) − K_k (x ⊖ x_ref(t))
    x = traj.state(0.73) + 0.01
    for t in (0.7, 0.73):
        expect = traj.input(t) - ctrl.gains[7] @ (x - traj.state(t))
        np.testing.assert_allclose(ctrl.step(t, x), expect, rtol=1e-12, atol=1e-12)


def test_heading_error_is_wrapped():
    traj = spinning_trajectory()
    ctrl = tvlqr(traj, P, TVLQRConfig(), H)
    for t in (0.0, 4.0, 11.1):
        ref = traj.state(t)
        a, b = ref.copy(), ref.copy()
        a[2] += 2 * math.pi - 0.01
        b[2] -= 0.01
        np.testing.assert_allclose(ctrl.step(t, a), ctrl.step(t, b), rtol=1e-9, atol=1e-9)
        c = ref.copy()
        c[2] -= 4 * math.pi
        np.testing.assert_allclose(ctrl.step(t, c), ctrl.step(t, ref), atol=1e-9)


def test_rejects_bad_inputs():
    traj = rest_trajectory()
    with pytest.raises(ValueError, match="period"):
        tvlqr(traj, P, TVLQRConfig(), 0.0)
    other = Trajectory.from_knots([0, 1], np.zeros((2, 7)), np.zeros((2, 4)), _small_platform())
    with pytest.raises(ValueError, match="inputs"):
        tvlqr(other, P, TVLQRConfig(), H)


def test_default_period_is_the_controller_rate():
    ctrl = tvlqr(rest_trajectory(duration=2.0), P, TVLQRConfig(rate=20.0))
    assert ctrl.period_s == pytest.approx(0.05)
    assert len(ctrl.times) == 40


def _small_platform():
    cfg = load_config(
        overrides=[
            "platform.thrusters=[{position: [0.3, 0], direction: [0, 1]}, "
            "{position: [-0.3, 0], direction: [0.87, -0.5]}, "
            "{position: [0, 0.3], direction: [-0.87, -0.5]}]",
        ]
    )
    return cfg.platform.to_platform()
