"""The Hermite–Simpson planner (paper eq. 2) against the continuous optimum, its own
constraints, a re-simulation of its inputs, and bad requests."""

import math

import numpy as np
import pytest

from flatfloor.config import PlannerConfig, load_config
from flatfloor.control.planner import DEFECT_TOLERANCE, Planner, PlanResult, _build_linearised
from flatfloor.control.trajectory import Trajectory
from flatfloor.control.waypoints import circle_states
from flatfloor.errors import PlanningError
from flatfloor.model.dynamics import rk4_step, xdot

CFG = load_config()
P = CFG.platform.to_platform()
PLANNER = Planner(P, CFG.planner, CFG.floor.area)
CIRCLE = circle_states((0.5, 2.0), 0.5, 40, 200.0)
REST = np.zeros(7)


def at(x: float = 0.0, y: float = 0.0, theta: float = 0.0, **vel: float) -> np.ndarray:
    s = np.array([x, y, theta, 0.0, 0.0, 0.0, 0.0])
    for i, k in enumerate(("vx", "vy", "omega", "wheel")):
        s[3 + i] = vel.get(k, 0.0)
    return s


def defects(traj: Trajectory) -> np.ndarray:
    """Hermite–Simpson defects of the knots, recomputed with the numpy dynamics, (N−1, 7)."""
    x, u, t = traj.x, traj.u, traj.t
    h = np.diff(t)[:, None]
    f = np.array([xdot(a, b, P) for a, b in zip(x, u, strict=True)])
    xm = 0.5 * (x[:-1] + x[1:]) + h / 8.0 * (f[:-1] - f[1:])
    um = 0.5 * (u[:-1] + u[1:])
    fm = np.array([xdot(a, b, P) for a, b in zip(xm, um, strict=True)])
    return x[1:] - x[:-1] - h / 6.0 * (f[:-1] + 4.0 * fm + f[1:])


def check_plan(res: PlanResult, x_init, x_final, planner: Planner = PLANNER) -> None:
    """A returned plan satisfies its own collocation constraints to 1e-8 and every bound."""
    traj = res.trajectory
    assert res.status == "Solve_Succeeded"
    assert np.max(np.abs(defects(traj))) <= DEFECT_TOLERANCE
    np.testing.assert_array_equal(traj.x[0], x_init)
    assert np.max(np.abs(traj.x[-1] - x_final)) == 0.0
    u = traj.u
    assert np.all(u[:, 1:] >= 0.0), "a thruster pulls"
    assert np.all(u[:, 1:] <= P.forces), "a thruster exceeds its force"
    assert np.all(np.abs(u[:, 0]) <= P.wheel_torque_limit)
    x = traj.x
    lim = planner.position_limit
    assert np.all(np.abs(x[:, 0]) <= lim[0]) and np.all(np.abs(x[:, 1]) <= lim[1])
    assert np.all(np.abs(x[:, 3:5]) <= planner.max_speed)
    assert np.all(np.abs(x[:, 5]) <= planner.max_angular_rate)
    assert np.all(np.abs(x[:, 6]) <= P.wheel_speed_limit)
    # the reported cost is eq. 2's plain sum over the knots
    cost = float(np.sum(planner.r_diag * u**2))
    assert res.cost == pytest.approx(cost, rel=1e-12, abs=1e-14)


def resimulate(traj: Trajectory, dt: float) -> np.ndarray:
    """Largest |x_sim − x_plan| per state over the plan, RK4 with the first-order-hold input
    sampled at each step's midpoint, shape (7,)."""
    n = int(round(traj.duration / dt))
    ts = traj.t0 + dt * np.arange(1, n + 1)
    u = traj.input(ts - 0.5 * dt)
    ref = traj.state(ts)
    x = traj.x[0].copy()
    err = np.zeros(7)
    for k in range(n):
        x = rk4_step(x, u[k], P, dt)
        err = np.maximum(err, np.abs(x - ref[k]))
    return err


# ----------------------------------------------------------------------------- optimum


def test_discrete_cost_converges_to_the_continuous_optimum_like_one_over_n() -> None:
    """Rest to rest over d along x in T: the minimum of ∫ uᵀu dt is 6 m² d²/T³ (two thrusters
    share the force equally); h·J of the plain knot sum approaches it with an O(h) error."""
    d, T = 1.0, 20.0
    exact = 6.0 * P.mass**2 * d**2 / T**3
    errors = []
    for n in (11, 21, 41, 81):
        res = PLANNER.plan(at(-0.5 * d), at(0.5 * d), T, knots=n)
        check_plan(res, at(-0.5 * d), at(0.5 * d))
        h = T / (n - 1)
        errors.append(h * res.cost / exact - 1.0)
    assert all(e > 0 for e in errors)
    ratios = [a / b for a, b in zip(errors[:-1], errors[1:], strict=True)]
    assert all(1.9 < r < 2.3 for r in ratios), ratios  # halving h halves the error
    assert errors[-1] < 0.025


def test_circle_segment_meets_its_constraints_and_bounds() -> None:
    res = PLANNER.plan(CIRCLE[0], CIRCLE[1], 5.0)
    assert res.trajectory.n_knots == 41
    check_plan(res, CIRCLE[0], CIRCLE[1])
    np.testing.assert_allclose(res.trajectory.t, np.linspace(0.0, 5.0, 41), atol=1e-14)


@pytest.mark.parametrize(
    ("x_init", "x_final", "duration"),
    [
        (at(0.0, 1.5), at(2.0, 1.5), 60.0),  # the line scenario
        (at(-1.0, -2.0, 0.3, vx=0.05), at(1.0, 1.0, 2.5, vy=-0.05, omega=0.1), 30.0),
        (at(0.0, 0.0), at(0.0, 0.0, wheel=30.0), 20.0),  # spin the wheel up
        (at(0.0, 0.0), at(1.0, 1.0, math.radians(170)), 12.0),
    ],
)
def test_plans_meet_their_constraints_and_bounds(x_init, x_final, duration) -> None:
    res = PLANNER.plan(x_init, x_final, duration)
    check_plan(res, x_init, x_final)


def test_speed_bound_is_active_when_needed() -> None:
    """A traverse that needs nearly the speed bound reaches it but stays within."""
    cfg = PlannerConfig(max_speed=0.06)
    planner = Planner(P, cfg)
    res = planner.plan(at(-1.5), at(1.5), 60.0)
    check_plan(res, at(-1.5), at(1.5), planner)
    assert np.max(np.abs(res.trajectory.x[:, 3])) > 0.06 * (1 - 1e-6)  # speed bound active


# ----------------------------------------------------------------------------- re-simulation


def test_resimulated_circle_segment_follows_the_plan() -> None:
    """Tolerance, 5 s circle segment (41 knots), RK4 at 1 ms: 1e-8 m, 1e-9 rad, 1e-9 m/s."""
    res = PLANNER.plan(CIRCLE[0], CIRCLE[1], 5.0)
    err = resimulate(res.trajectory, 1e-3)
    assert err[:2].max() < 1e-8 and err[2] < 1e-9
    assert err[3:6].max() < 1e-9 and err[6] < 1e-9


def test_resimulated_line_follows_the_plan() -> None:
    """Tolerance, 60 s line (41 knots), RK4 at 10 ms: 1e-6 m, 1e-9 rad, 1e-8 m/s."""
    res = PLANNER.plan(at(0.0, 1.5), at(2.0, 1.5), 60.0)
    err = resimulate(res.trajectory, 1e-2)
    assert err[:2].max() < 1e-6 and err[2] < 1e-9 and err[3:6].max() < 1e-8


def test_resimulated_turning_plan_follows_the_plan() -> None:
    """A 2 rad turn while moving 1.4 m in 10 s (rotation makes the dynamics nonlinear):
    Hermite–Simpson's O(h⁴) error, within 1e-5 m over 41 knots."""
    res = PLANNER.plan(at(0.0, 0.0), at(1.0, 1.0, 2.0), 10.0)
    err = resimulate(res.trajectory, 2e-3)
    assert err[:2].max() < 1e-5 and err[3:5].max() < 1e-5


# ----------------------------------------------------------------------------- behaviour


def test_heading_is_planned_the_short_way() -> None:
    res = PLANNER.plan(at(0.0, 0.0, 3.0), at(0.0, 0.0, -3.0), 10.0)
    assert res.trajectory.x[-1, 2] == pytest.approx(2 * math.pi - 3.0)
    assert np.all(np.diff(res.trajectory.x[:, 2]) >= -1e-12)


def test_nlp_is_built_once_per_knot_count() -> None:
    PLANNER.plan(at(0.0), at(0.2), 10.0, knots=17)
    again = PLANNER.plan(at(0.0), at(0.3), 12.0, knots=17)
    assert again.build_time_s == 0.0
    other = Planner(P, CFG.planner, CFG.floor.area)  # same platform and settings
    assert other.plan(at(0.0), at(0.1), 8.0, knots=17).build_time_s == 0.0


def test_prepare_builds_every_solver_a_request_may_try() -> None:
    """After prepare, neither a cold request nor a primal-dual warm start of the same NLP
    (the re-planner's) builds anything."""
    planner = Planner(P, CFG.planner, CFG.floor.area)
    planner.prepare(knots=13)
    cold = planner.plan(at(0.0), at(0.2), 6.0, knots=13)
    assert cold.build_time_s == 0.0
    warm = planner.plan(at(0.01), at(0.2), 6.0, knots=13, warm_start=cold)
    assert warm.build_time_s == 0.0
    assert planner.prepare(knots=13) == 0.0  # and again: nothing left to build


def test_warm_start_from_a_trajectory_gives_the_same_optimum() -> None:
    first = PLANNER.plan(CIRCLE[0], CIRCLE[1], 5.0)
    target = CIRCLE[1] + np.array([0.02, 0, 0, 0, 0, 0, 0])
    cold = PLANNER.plan(CIRCLE[0], target, 5.0)
    for warm in (first, first.trajectory):
        res = PLANNER.plan(CIRCLE[0], target, 5.0, warm_start=warm)
        check_plan(res, CIRCLE[0], target)
        assert res.cost == pytest.approx(cold.cost, rel=1e-7)
    # a warm start with another knot count is resampled
    res = PLANNER.plan(CIRCLE[0], target, 5.0, knots=21, warm_start=first)
    assert res.trajectory.n_knots == 21


def test_t0_shifts_the_knot_times() -> None:
    res = PLANNER.plan(CIRCLE[0], CIRCLE[1], 5.0, t0=12.5)
    assert res.trajectory.t0 == 12.5 and res.trajectory.tf == pytest.approx(17.5)


def test_weights_r_enter_the_cost() -> None:
    r = [1.0] + [4.0] * 8
    planner = Planner(P, PlannerConfig(r=r))
    res = planner.plan(at(0.0), at(0.5), 20.0)
    check_plan(res, at(0.0), at(0.5), planner)
    base = PLANNER.plan(at(0.0), at(0.5), 20.0)
    assert res.cost == pytest.approx(4.0 * base.cost, rel=1e-6)


def test_wrong_number_of_weights_is_an_error() -> None:
    with pytest.raises(PlanningError, match="planner.r: expected 9 values"):
        Planner(P, PlannerConfig(r=[1.0, 2.0]))


# ----------------------------------------------------------------------------- start point


def test_linearised_optimum_is_the_optimum_of_a_nearly_linear_segment() -> None:
    """On a circle segment and on the line the linearised optimum IPOPT starts from is
    feasible and optimal already: IPOPT only certifies it."""
    for x_init, x_final, duration in ((CIRCLE[0], CIRCLE[1], 5.0),
                                      (at(0.0, 1.5), at(2.0, 1.5), 60.0)):
        x0, u0 = PLANNER.initial_guess(x_init, x_final, duration)
        res = PLANNER.plan(x_init, x_final, duration)
        check_plan(res, x_init, x_final)
        start = Trajectory.from_knots(res.trajectory.t, x0, u0, P)
        assert np.max(np.abs(defects(start))) < 1e-12
        np.testing.assert_array_equal(x0[0], x_init)
        np.testing.assert_array_equal(x0[-1], x_final)
        assert np.all(u0[:, 1:] >= 0.0) and np.all(u0[:, 1:] <= P.forces)
        assert float(np.sum(PLANNER.r_diag * u0**2)) == pytest.approx(res.cost, rel=1e-7)
        assert res.iterations <= 2


def test_linearised_optimum_expanded_and_not_agree() -> None:
    """The two forms of the linearised optimum (one SX function for small N, the MX graph of
    per-interval functions for large N) compute the same thing."""
    n = 9
    f_sx = _build_linearised(n, P, PLANNER.r_diag, expand=True)
    f_mx = _build_linearised(n, P, PLANNER.r_diag, expand=False)
    rng = np.random.default_rng(3)
    x = np.linspace(at(0.0, 0.0, 0.2), at(0.5, 0.3, 0.6), n) + 1e-3 * rng.standard_normal((n, 7))
    u = np.abs(0.1 * rng.standard_normal((n, P.nu)))
    w = np.concatenate((x.reshape(-1), u.reshape(-1)))
    for a, b in zip(f_sx(w, 1.5), f_mx(w, 1.5), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12)


def test_large_knot_count_plans() -> None:
    res = PLANNER.plan(at(0.0, 1.5), at(2.0, 1.5), 60.0, knots=121)
    check_plan(res, at(0.0, 1.5), at(2.0, 1.5))
    assert res.trajectory.n_knots == 121


def test_same_request_gives_the_same_plan_bit_for_bit() -> None:
    first = PLANNER.plan(CIRCLE[0], CIRCLE[1], 5.0)
    warm = PLANNER.plan(CIRCLE[0], CIRCLE[1] + 0.01, 5.0, warm_start=first)
    PLANNER.plan(at(0.0), at(1.0, 1.0, 2.0), 10.0)  # something else in between
    again = PLANNER.plan(CIRCLE[0], CIRCLE[1], 5.0)
    warm_again = PLANNER.plan(CIRCLE[0], CIRCLE[1] + 0.01, 5.0, warm_start=first)
    for a, b in ((first, again), (warm, warm_again)):
        np.testing.assert_array_equal(a.trajectory.x, b.trajectory.x)
        np.testing.assert_array_equal(a.trajectory.u, b.trajectory.u)
        assert a.cost == b.cost and a.iterations == b.iterations


def test_plans_from_threads_equal_sequential_plans() -> None:
    """The solvers' buffers are shared per NLP: concurrent requests must not mix."""
    from concurrent.futures import ThreadPoolExecutor

    requests = [(CIRCLE[i], CIRCLE[i + 1], 5.0) for i in range(6)] + [
        (at(0.0), at(1.0, 1.0, 2.0), 10.0), (at(0.0, 1.5), at(2.0, 1.5), 60.0)
    ]
    sequential = [PLANNER.plan(*r) for r in requests]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda r: PLANNER.plan(*r), requests))
    for a, b in zip(sequential, threaded, strict=True):
        np.testing.assert_array_equal(a.trajectory.u, b.trajectory.u)


def test_warm_start_near_the_thrust_limit() -> None:
    """Near the thrust limit the linearised optimum breaks a bound and is not used; a re-plan
    of the same request then starts from the previous optimum, multipliers included."""
    a, _, _ = PLANNER._authority
    d = 0.9 * a * 4.0**2 / 4.0 / math.sqrt(2.0)
    first = PLANNER.plan(at(0.0), at(d, d), 4.0)
    again = PLANNER.plan(at(0.0), at(d, d), 4.0, warm_start=first)
    check_plan(again, at(0.0), at(d, d))
    assert again.cost == pytest.approx(first.cost, rel=1e-9)
    assert again.iterations < first.iterations


# ----------------------------------------------------------------------------- waypoints


def test_circle_waypoints_close_the_loop() -> None:
    res = PLANNER.plan_waypoints(CIRCLE, 5.0, closed=True)
    traj = res.trajectory
    assert len(res.segments) == 40
    assert traj.n_knots == 40 * 40 + 1
    assert traj.tf == pytest.approx(200.0)
    # the heading goes once around, continuously
    assert traj.x[-1, 2] == pytest.approx(CIRCLE[0, 2] + 2 * math.pi)
    np.testing.assert_allclose(traj.x[-1, :2], CIRCLE[0, :2], atol=1e-12)
    for i, seg in enumerate(res.segments):
        target = CIRCLE[(i + 1) % 40].copy()
        target[2] = CIRCLE[0, 2] + 2 * math.pi * (i + 1) / 40
        check_plan(seg, seg.trajectory.x[0], seg.trajectory.x[-1])
        np.testing.assert_allclose(seg.trajectory.x[-1], target, atol=1e-12)
    # every segment is the same problem moved rigidly: same optimum, warm starts pay off
    costs = np.array([s.cost for s in res.segments])
    assert np.ptp(costs) < 1e-7 * costs[0]
    assert res.cost == pytest.approx(costs.sum())
    assert res.iterations < res.segments[0].iterations + 3 * 39
    # the stitched trajectory is on the circle between knots too
    ts = np.linspace(0.0, 200.0, 4001)
    r = np.hypot(traj.state(ts)[:, 0] - 0.5, traj.state(ts)[:, 1] - 2.0)
    assert np.max(np.abs(r - 0.5)) < 2e-3


def test_waypoints_open_list_and_per_segment_durations() -> None:
    pts = np.array([at(0.0, 0.0), at(0.5, 0.0), at(0.5, 0.5, 1.0)])
    res = PLANNER.plan_waypoints(pts, [10.0, 15.0], knots_per_segment=11)
    assert res.trajectory.n_knots == 21 and res.trajectory.tf == pytest.approx(25.0)
    check_plan(res.segments[1], pts[1], pts[2])


def test_waypoint_errors_name_the_segment() -> None:
    pts = np.array([at(0.0), at(0.1), at(3.0)])
    with pytest.raises(PlanningError, match=r"segment 2 of 2 .*outside the floor"):
        PLANNER.plan_waypoints(pts, 10.0)
    with pytest.raises(PlanningError, match="2 segment durations for 1 segments"):
        PLANNER.plan_waypoints(pts[:2], [1.0, 2.0])


# ----------------------------------------------------------------------------- bad requests


@pytest.mark.parametrize(
    ("x_init", "x_final", "duration", "knots", "match"),
    [
        (at(0.0), at(3.0), 20.0, None, r"target position \(3, 0\) m is outside the floor area"),
        (at(0.0, 4.3), at(0.0), 20.0, None, r"start position .* outside the floor area"),
        (at(0.0, math.nan), at(0.0), 20.0, None, "start state: y is not a finite number"),
        (at(0.0), at(0.0, vx=math.inf), 20.0, None, "target state: ẋ is not a finite number"),
        (at(0.0)[:6], at(0.0), 20.0, None, "start state: expected 7 numbers"),
        (at(0.0), at(1.0), 0.0, None, "duration must be a positive"),
        (at(0.0), at(1.0), -5.0, None, "duration must be a positive"),
        (at(0.0), at(1.0), math.nan, None, "duration must be a positive"),
        (at(0.0), at(1.0), 20.0, 2, "knots must be at least 3"),
        (at(0.0), at(1e-6), 0.01, 201, "knot spacing 5e-05 s .* finer than the solver"),
        (at(0.0, vx=1.5), at(1.0), 20.0, None, "start velocity ẋ = 1.5 m/s exceeds .*max_speed"),
        (at(0.0), at(0.0, omega=0.6), 20.0, None, "target velocity θ̇ = 0.6 rad/s exceeds"),
        (at(0.0), at(0.0, wheel=70.0), 20.0, None, "wheel_speed_limit"),
        (at(0.0), at(0.0, vx=0.5), 2.0, None, "velocity change 0.5 m/s needs at least"),
        (at(0.0), at(0.0, omega=0.5), 0.3, None, "turn-rate change 0.5 rad/s needs at least"),
        (at(0.0), at(0.0, wheel=60.0), 1.0, None, "wheel-speed change 60 rad/s needs at least"),
        (at(0.0), at(2.0), 2.0, None, "x change 2 m cannot be covered in 2 s"),
        (at(0.0), at(0.0, 0.0, 3.0), 3.0, None, "heading change 3 rad cannot be covered"),
    ],
)
def test_bad_requests_fail_before_the_solver(x_init, x_final, duration, knots, match) -> None:
    with pytest.raises(PlanningError, match=match) as info:
        PLANNER.check_request(x_init, x_final, duration, knots)
    assert "\n" not in str(info.value)
    with pytest.raises(PlanningError, match=match):
        PLANNER.plan(x_init, x_final, duration, knots)


def test_borderline_requests_pass_the_checks() -> None:
    """The checks only reject what is surely infeasible."""
    a, _, _ = PLANNER._authority
    PLANNER.check_request(at(0.0), at(0.0, vx=0.9 * a * 2.0), 2.0)
    PLANNER.check_request(at(2.04), at(-2.04, 4.14), 60.0)
    # rest to rest along the body's best direction (45°), 90 % of the reach a T²/4
    d = 0.9 * a * 4.0**2 / 4.0 / math.sqrt(2.0)
    res = PLANNER.plan(at(0.0), at(d, d), 4.0)
    check_plan(res, at(0.0), at(d, d))


def test_solver_failure_reports_status_and_cause() -> None:
    planner = Planner(P, PlannerConfig(max_iterations=2))
    with pytest.raises(PlanningError, match=r"\(Maximum_Iterations_Exceeded\): .*max_iterations"):
        planner.plan(at(0.0), at(1.0, 1.0, 1.0), 20.0)


def test_infeasible_request_reports_the_likely_cause() -> None:
    """Moving at 0.3 m/s towards the floor's edge 5 cm away cannot stop in time; the checks
    cannot see it (it is the floor bound along the way), IPOPT does."""
    with pytest.raises(PlanningError, match=r"planning failed .*IPOPT.*infeasible") as info:
        PLANNER.plan(at(2.0, vx=0.3), at(2.0), 20.0, knots=21)
    assert "\n" not in str(info.value)
