"""Trajectory: cubic Hermite state, first-order-hold input, JSON, concatenation."""

import json
import math

import numpy as np
import pytest

from flatfloor.config import load_config
from flatfloor.control.trajectory import Trajectory
from flatfloor.model.dynamics import xdot

P = load_config().platform.to_platform()


def cubic_trajectory(rng: np.random.Generator) -> tuple[Trajectory, np.ndarray]:
    """Knots of a random cubic (one per state component) on uneven knot times."""
    coef = rng.normal(size=(4, 7))  # x(t) = c0 + c1 t + c2 t² + c3 t³
    t = np.cumsum(rng.uniform(0.2, 1.5, size=6)) - 0.7
    x = sum(coef[i] * t[:, None] ** i for i in range(4))
    dx = sum(i * coef[i] * t[:, None] ** (i - 1) for i in range(1, 4))
    u = rng.normal(size=(6, 9))
    return Trajectory(t, x, u, dx), coef


def test_hermite_reproduces_a_cubic_exactly() -> None:
    traj, coef = cubic_trajectory(np.random.default_rng(0))
    ts = np.linspace(traj.t0, traj.tf, 301)
    exact = sum(coef[i] * ts[:, None] ** i for i in range(4))
    exact_d = sum(i * coef[i] * ts[:, None] ** (i - 1) for i in range(1, 4))
    np.testing.assert_allclose(traj.state(ts), exact, rtol=0, atol=1e-11)
    np.testing.assert_allclose(traj.derivative(ts), exact_d, rtol=0, atol=1e-10)


def test_knots_are_interpolated() -> None:
    traj, _ = cubic_trajectory(np.random.default_rng(1))
    np.testing.assert_allclose(traj.state(traj.t), traj.x, atol=1e-12)
    np.testing.assert_allclose(traj.derivative(traj.t), traj.dx, atol=1e-12)
    np.testing.assert_array_equal(traj.input(traj.t), traj.u)


def test_derivative_matches_finite_differences() -> None:
    rng = np.random.default_rng(2)
    t = np.linspace(0.0, 4.0, 9)
    traj = Trajectory.from_knots(t, rng.normal(size=(9, 7)), rng.normal(size=(9, 9)), P)
    ts = rng.uniform(0.01, 3.99, size=50)
    ts = ts[np.min(np.abs(ts[:, None] - t[None, :]), axis=1) > 1e-3]  # not on a knot
    h = 1e-6
    fd = (traj.state(ts + h) - traj.state(ts - h)) / (2 * h)
    np.testing.assert_allclose(traj.derivative(ts), fd, rtol=1e-6, atol=1e-6)


def test_from_knots_uses_the_dynamics() -> None:
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=(4, 7)), rng.normal(size=(4, 9))
    traj = Trajectory.from_knots([0.0, 1.0, 2.0, 3.0], x, u, P)
    expected = np.array([xdot(a, b, P) for a, b in zip(x, u, strict=True)])
    np.testing.assert_allclose(traj.dx, expected, rtol=1e-15, atol=1e-15)


def test_input_is_a_first_order_hold() -> None:
    t = np.array([0.0, 1.0, 3.0])
    u = np.array([[0.0, 1.0], [2.0, 3.0], [-2.0, 3.0]])
    traj = Trajectory(t, np.zeros((3, 7)), u, np.zeros((3, 7)))
    np.testing.assert_allclose(traj.input(0.25), [0.5, 1.5])
    np.testing.assert_allclose(traj.input(2.0), [0.0, 3.0])
    np.testing.assert_allclose(traj.input([0.5, 2.5]), [[1.0, 2.0], [-1.0, 3.0]])


def test_shapes_for_scalar_and_array_times() -> None:
    traj, _ = cubic_trajectory(np.random.default_rng(4))
    assert traj.state(0.3).shape == (7,)
    assert traj.derivative(0.3).shape == (7,)
    assert traj.input(0.3).shape == (9,)
    assert traj.state(np.array([0.1, 0.2, 0.3])).shape == (3, 7)
    assert traj.input([0.1, 0.2]).shape == (2, 9)
    assert traj.n_knots == len(traj) == 6 and traj.nu == 9
    assert traj.duration == pytest.approx(traj.tf - traj.t0)


def test_outside_the_knots_the_end_is_held() -> None:
    traj, _ = cubic_trajectory(np.random.default_rng(5))
    np.testing.assert_array_equal(traj.state(traj.tf + 10.0), traj.x[-1])
    np.testing.assert_array_equal(traj.state(traj.t0 - 1.0), traj.x[0])
    np.testing.assert_array_equal(traj.input(traj.tf + 10.0), traj.u[-1])
    np.testing.assert_array_equal(traj.input(traj.t0 - 1.0), traj.u[0])
    np.testing.assert_array_equal(traj.derivative([traj.t0 - 1.0, traj.tf + 1.0]), 0.0)


def test_heading_is_not_wrapped() -> None:
    t = np.array([0.0, 10.0])
    x = np.zeros((2, 7))
    x[1, 2] = 4 * math.pi
    dx = np.zeros((2, 7))
    dx[:, 2] = 0.4 * math.pi
    traj = Trajectory(t, x, np.zeros((2, 9)), dx)
    assert traj.state(7.5)[2] == pytest.approx(3 * math.pi)


def test_json_round_trip_is_exact(tmp_path) -> None:
    rng = np.random.default_rng(6)
    t = np.cumsum(rng.uniform(0.01, 0.3, size=12))
    traj = Trajectory.from_knots(t, rng.normal(size=(12, 7)) * 1e3, rng.normal(size=(12, 9)), P)
    path = tmp_path / "traj.json"
    meta = {"cost": 1.25, "solve_time_s": 0.01, "iterations": 7, "status": "Solve_Succeeded"}
    traj.save(path, meta)
    data = json.loads(path.read_text())
    assert {"t", "x", "u", "dx", "cost", "solve_time_s", "iterations", "status"} <= set(data)
    assert np.array(data["x"]).shape == (12, 7) and np.array(data["u"]).shape == (12, 9)
    back = Trajectory.load(path)
    for name in ("t", "x", "u", "dx"):
        np.testing.assert_array_equal(getattr(back, name), getattr(traj, name))
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_json_without_dx_needs_the_platform() -> None:
    rng = np.random.default_rng(7)
    traj = Trajectory.from_knots([0.0, 1.0, 2.0], rng.normal(size=(3, 7)),
                                 rng.normal(size=(3, 9)), P)
    data = traj.to_json()
    del data["dx"]
    with pytest.raises(ValueError, match="dx"):
        Trajectory.from_json(data)
    np.testing.assert_allclose(Trajectory.from_json(data, P).dx, traj.dx)


def test_concatenate_drops_the_shared_knot() -> None:
    rng = np.random.default_rng(8)
    t = np.linspace(0.0, 6.0, 13)
    whole = Trajectory.from_knots(t, rng.normal(size=(13, 7)), rng.normal(size=(13, 9)), P)
    a = Trajectory(t[:5], whole.x[:5], whole.u[:5], whole.dx[:5])
    b = Trajectory(t[4:9], whole.x[4:9], whole.u[4:9], whole.dx[4:9])
    c = Trajectory(t[8:], whole.x[8:], whole.u[8:], whole.dx[8:])
    joined = Trajectory.concatenate([a, b, c])
    for name in ("t", "x", "u", "dx"):
        np.testing.assert_array_equal(getattr(joined, name), getattr(whole, name))
    assert Trajectory.concatenate([a]).n_knots == 5


def test_concatenate_keeps_the_later_segments_junction_knot() -> None:
    t = np.array([0.0, 1.0])
    a = Trajectory(t, np.zeros((2, 7)), np.ones((2, 9)), np.zeros((2, 7)))
    b = Trajectory(t + 1.0, np.zeros((2, 7)), 2 * np.ones((2, 9)), np.ones((2, 7)))
    joined = Trajectory.concatenate([a, b])
    np.testing.assert_array_equal(joined.t, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(joined.u[1], 2.0)
    np.testing.assert_array_equal(joined.dx[1], 1.0)


def test_concatenate_makes_the_heading_continuous() -> None:
    t = np.array([0.0, 1.0])
    xa = np.zeros((2, 7))
    xa[:, 2] = [3.0, 2 * math.pi + 0.1]
    xb = np.zeros((2, 7))
    xb[:, 2] = [0.1, 0.5]  # same angle as a's end, other branch
    a = Trajectory(t, xa, np.zeros((2, 9)), np.zeros((2, 7)))
    b = Trajectory(t + 1.0, xb, np.zeros((2, 9)), np.zeros((2, 7)))
    joined = Trajectory.concatenate([a, b])
    assert joined.x[-1, 2] == pytest.approx(2 * math.pi + 0.5)


def test_concatenate_rejects_segments_that_do_not_join() -> None:
    t = np.array([0.0, 1.0])
    a = Trajectory(t, np.zeros((2, 7)), np.zeros((2, 9)), np.zeros((2, 7)))
    moved = np.zeros((2, 7))
    moved[:, 0] = 0.1
    with pytest.raises(ValueError, match="does not start where"):
        Trajectory.concatenate([a, Trajectory(t + 1.0, moved, np.zeros((2, 9)), moved * 0)])
    with pytest.raises(ValueError, match="starts at"):
        Trajectory.concatenate([a, a.shifted(2.0)])
    with pytest.raises(ValueError, match="inputs"):
        Trajectory.concatenate([a, Trajectory(t + 1.0, np.zeros((2, 7)), np.zeros((2, 3)),
                                              np.zeros((2, 7)))])
    with pytest.raises(ValueError, match="nothing"):
        Trajectory.concatenate([])


@pytest.mark.parametrize(
    ("t", "x", "u", "dx", "match"),
    [
        ([0.0], np.zeros((1, 7)), np.zeros((1, 9)), np.zeros((1, 7)), "at least 2"),
        ([0.0, 1.0], np.zeros((2, 6)), np.zeros((2, 9)), np.zeros((2, 7)), "shape"),
        ([0.0, 1.0], np.zeros((2, 7)), np.zeros((3, 9)), np.zeros((2, 7)), "u must"),
        ([1.0, 1.0], np.zeros((2, 7)), np.zeros((2, 9)), np.zeros((2, 7)), "increasing"),
        ([0.0, 1.0], np.full((2, 7), np.nan), np.zeros((2, 9)), np.zeros((2, 7)), "finite"),
    ],
)
def test_bad_knots_are_rejected(t, x, u, dx, match) -> None:
    with pytest.raises(ValueError, match=match):
        Trajectory(t, x, u, dx)


def test_knots_are_read_only() -> None:
    traj, _ = cubic_trajectory(np.random.default_rng(9))
    with pytest.raises(ValueError):
        traj.x[0, 0] = 1.0
