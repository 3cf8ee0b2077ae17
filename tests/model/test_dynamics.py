"""The platform model against the paper's eq. (1) and against finite differences."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatfloor.config import load_config
from flatfloor.model.dynamics import casadi_xdot, jacobians, rk4_step, xdot

CFG = load_config()
P = CFG.platform.to_platform()


def paper_b(theta: float, m: float, ib: float, iw: float, r: float) -> np.ndarray:
    """The B matrix of the paper's eq. (1), typed in from the paper."""
    s, c = math.sin(theta), math.cos(theta)
    b = np.zeros((7, 9))
    b[3] = [0, -s / m, s / m, -c / m, c / m, s / m, -s / m, c / m, -c / m]
    b[4] = [0, c / m, -c / m, -s / m, s / m, -c / m, c / m, s / m, -s / m]
    b[5] = [-1 / ib, r / ib, -r / ib, r / ib, -r / ib, r / ib, -r / ib, r / ib, -r / ib]
    b[6, 0] = 1 / iw
    return b


@pytest.mark.parametrize("theta", [0.0, 0.4, -2.0, 3.1])
def test_input_matrix_reproduces_paper_column_by_column(theta):
    ours = P.input_matrix(theta)
    ref = paper_b(theta, 221.67, 12.223, 0.047, 0.35)
    for j in range(9):
        np.testing.assert_allclose(ours[:, j], ref[:, j], atol=1e-15, err_msg=f"column {j}")


def test_esa_yaml_thruster_list_equals_builtin_layout():
    cfg = load_config(["configs/esa_platform.yaml"])
    explicit = cfg.platform.to_platform()
    np.testing.assert_array_equal(explicit.wrench_matrix, P.wrench_matrix)


@pytest.mark.parametrize("i", range(8))
def test_each_thruster_alone_gives_its_column(i):
    theta = 0.7
    x = np.array([0.3, -0.2, theta, 0, 0, 0, 0])
    u = np.zeros(9)
    u[1 + i] = 10.0
    acc = xdot(x, u, P)[3:6]
    ref = paper_b(theta, 221.67, 12.223, 0.047, 0.35)[3:6, 1 + i] * 10.0
    np.testing.assert_allclose(acc, ref, rtol=1e-13, atol=1e-16)
    # force magnitude f and torque ±r f
    assert math.hypot(*acc[:2]) * P.mass == pytest.approx(10.0)
    assert abs(acc[2] * P.inertia) == pytest.approx(0.35 * 10.0)


def test_general_thruster_list_gives_its_own_allocation():
    cfg = load_config(
        overrides=[
            "platform.thrusters=[{position: [0.2, 0.1], direction: [1, 1], force: 4.0},"
            " {position: [-0.3, 0.0], direction: [0, -2]},"
            " {position: [0, 0.3], direction: [-1, 0]}]"
        ]
    )
    p = cfg.platform.to_platform()
    assert p.nu == 4
    d = np.array([1, 1]) / math.sqrt(2)
    np.testing.assert_allclose(p.wrench_matrix[:, 1], [d[0], d[1], 0.2 * d[1] - 0.1 * d[0]])
    np.testing.assert_allclose(p.wrench_matrix[:, 2], [0, -1, 0.3])
    np.testing.assert_allclose(p.forces, [4.0, 10.0, 10.0])


states = st.lists(st.floats(-3, 3), min_size=7, max_size=7).map(np.array)
inputs = st.lists(st.floats(-1.4, 10), min_size=9, max_size=9).map(np.array)


@settings(max_examples=60, deadline=None)
@given(states, inputs)
def test_jacobians_match_finite_differences(x, u):
    a, b = jacobians(x, u, P)
    eps = 1e-6
    for i in range(7):
        e = np.zeros(7)
        e[i] = eps
        fd = (xdot(x + e, u, P) - xdot(x - e, u, P)) / (2 * eps)
        np.testing.assert_allclose(a[:, i], fd, atol=1e-8)
    for j in range(9):
        e = np.zeros(9)
        e[j] = eps
        fd = (xdot(x, u + e, P) - xdot(x, u - e, P)) / (2 * eps)
        np.testing.assert_allclose(b[:, j], fd, atol=1e-8)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(states, inputs), min_size=1, max_size=6))
def test_jacobians_of_many_points_are_those_of_each(points):
    xs = np.array([x for x, _ in points])
    us = np.array([u for _, u in points])
    a, b = jacobians(xs, us, P)
    assert a.shape == (len(points), 7, 7) and b.shape == (len(points), 7, 9)
    for k, (x, u) in enumerate(points):
        a1, b1 = jacobians(x, u, P)
        np.testing.assert_array_equal(a[k], a1)
        np.testing.assert_array_equal(b[k], b1)
        np.testing.assert_array_equal(b1, P.input_matrix(float(x[2])))


def test_casadi_uses_the_same_dynamics():
    xs, us = ca.SX.sym("x", 7), ca.SX.sym("u", 9)
    f = ca.Function("f", [xs, us], [casadi_xdot(xs, us, P)])
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, u = rng.normal(size=7), rng.uniform(0, 10, size=9)
        np.testing.assert_allclose(np.array(f(x, u)).ravel(), xdot(x, u, P), rtol=0, atol=1e-14)
    jac = ca.Function("j", [xs, us], [ca.jacobian(casadi_xdot(xs, us, P), xs)])
    x, u = rng.normal(size=7), rng.uniform(0, 10, size=9)
    np.testing.assert_allclose(np.array(jac(x, u)), jacobians(x, u, P)[0], atol=1e-14)


def test_rk4_is_exact_for_a_constant_world_force():
    # heading fixed (no torque): constant acceleration, which RK4 integrates exactly
    u = np.zeros(9)
    u[1], u[6] = 10.0, 10.0  # +r f and −r f: pure force along +y body, no torque
    x = np.zeros(7)
    for _ in range(100):
        x = rk4_step(x, u, P, 0.01)
    a = 20.0 / P.mass
    assert x[1] == pytest.approx(0.5 * a * 1.0**2, rel=1e-12)
    assert x[4] == pytest.approx(a, rel=1e-12)
    assert x[2] == 0.0
