"""Thruster allocation: the wrench asked for is the wrench given, with forces that only push."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from flatfloor.config import load_config
from flatfloor.control.allocation import Allocator, allocate, allocator_for, find_pairs

P = load_config().platform.to_platform()
W = np.asarray(P.wrench_matrix[:, 1:])
FBAR = np.asarray(P.forces)


def platform_with(thrusters, force=10.0):
    items = ", ".join(
        f"{{position: [{p[0]}, {p[1]}], direction: [{d[0]}, {d[1]}]}}" for p, d in thrusters
    )
    cfg = load_config(
        overrides=[f"platform.thrusters=[{items}]", f"platform.thruster_force={force}"]
    )
    return cfg.platform.to_platform()


def hexagon_pairs():
    """Three counter-facing pairs at 120°, tangential: a non-ESA layout with a unique solution."""
    out = []
    for k in range(3):
        a = 2 * math.pi * k / 3
        pos = (round(0.3 * math.cos(a), 12), round(0.3 * math.sin(a), 12))
        tang = (round(-math.sin(a), 12), round(math.cos(a), 12))
        out += [(pos, tang), (pos, (-tang[0], -tang[1]))]
    return platform_with(out)


def irregular():
    """Six single thrusters in no particular pattern (the LP path)."""
    return platform_with(
        [
            ((0.3, 0.1), (0.0, 1.0)),
            ((-0.25, 0.2), (0.6, -0.8)),
            ((0.0, -0.3), (-1.0, 0.0)),
            ((0.2, -0.2), (0.8, 0.6)),
            ((-0.3, -0.1), (0.0, -1.0)),
            ((0.1, 0.3), (-0.6, -0.8)),
        ]
    )


def lp_reference(wm, fmax, w):
    """Independent reference: (largest α ≤ 1 with α w feasible, least fuel at α w), HiGHS
    with feasibility tolerances tightened from its default 1e-7 (which alone can move α by
    more than the 1e-7 the test allows)."""
    tight = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
    n = wm.shape[1]
    c = np.zeros(n + 1)
    c[-1] = -1.0
    res = linprog(
        c, A_eq=np.hstack((wm, -w[:, None])), b_eq=np.zeros(3),
        bounds=[*[(0, f) for f in fmax], (0, 1)], method="highs", options=tight,
    )
    alpha = res.x[-1]
    fuel = linprog(
        np.ones(n), A_eq=wm, b_eq=alpha * w * (1 - 1e-9), bounds=[(0, f) for f in fmax],
        method="highs", options=tight,
    ).fun
    return alpha, fuel


def check(alloc, platform, u, a=None):
    a = alloc.solve(u) if a is None else a
    wm = np.asarray(platform.wrench_matrix[:, 1:])
    f = a.u[1:]
    assert np.all(f >= 0.0)
    assert np.all(f <= platform.forces * (1 + 1e-12))
    w = wm @ np.asarray(u, dtype=float)[1:]
    np.testing.assert_allclose(wm @ f, a.scale * w, atol=1e-9 * max(1.0, abs(w).max()))
    return a


forces8 = st.lists(st.floats(-12.0, 12.0), min_size=8, max_size=8)


@settings(max_examples=300, deadline=None)
@given(forces8, st.floats(-3.0, 3.0))
def test_wrench_preserved_and_forces_push_only(f, tau):
    u = np.array([tau, *f])
    a = check(allocator_for(P), P, u)
    w = W @ u[1:]
    alpha, fuel = lp_reference(W, FBAR, w)
    assert a.scale == pytest.approx(alpha, abs=1e-7)
    assert a.u[1:].sum() == pytest.approx(fuel, rel=1e-6, abs=1e-7)  # least fuel
    assert abs(a.u[0]) <= P.wheel_torque_limit
    assert a.wheel_clipped == (abs(tau) > P.wheel_torque_limit)
    np.testing.assert_allclose(allocate(u, P), a.u)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-4.0, 4.0), min_size=8, max_size=8))
def test_requests_within_reach_are_not_scaled(f):
    u = np.array([0.5, *f])
    a = check(allocator_for(P), P, u)
    # every pair's net request is within one thrust: certainly feasible
    assert a.scale == 1.0
    assert not a.saturated
    np.testing.assert_allclose(W @ a.u[1:], W @ u[1:], atol=1e-12)


def test_negative_request_goes_to_the_counter_facing_partner():
    u = np.zeros(9)
    u[1 + 0] = -3.0
    out = allocate(u, P)
    expect = np.zeros(9)
    expect[1 + 1] = 3.0
    np.testing.assert_allclose(out, expect, atol=1e-12)


def test_pure_torque_uses_the_four_same_sense_thrusters_equally():
    torque = 1.4
    u = np.zeros(9)
    u[1:] = np.linalg.pinv(W) @ np.array([0.0, 0.0, torque])
    out = allocate(u, P)
    np.testing.assert_allclose(W @ out[1:], [0.0, 0.0, torque], atol=1e-12)
    f = out[1:]
    arm = 0.35
    np.testing.assert_allclose(f.sum(), torque / arm, rtol=1e-12)  # least fuel
    np.testing.assert_allclose(f[[0, 2, 4, 6]], torque / (4 * arm), rtol=1e-12)
    np.testing.assert_allclose(f[[1, 3, 5, 7]], 0.0, atol=1e-12)


def test_pure_force_uses_the_two_thrusters_pushing_that_way():
    u = np.zeros(9)
    u[1 + 2] = -2.5  # −(−x) on thruster 2 ...
    u[1 + 7] = -2.5  # ... and on thruster 7: 5 N along +x, no torque
    out = allocate(u, P)
    np.testing.assert_allclose(W @ out[1:], [5.0, 0.0, 0.0], atol=1e-12)
    expect = np.zeros(8)
    expect[[3, 6]] = 2.5
    np.testing.assert_allclose(out[1:], expect, atol=1e-12)


def test_saturation_scales_the_wrench_uniformly():
    alloc = allocator_for(P)
    for w in ([100.0, 0.0, 0.0], [30.0, -40.0, 3.0], [0.0, 0.0, 50.0], [5.0, 5.0, -20.0]):
        w = np.array(w)
        u = np.concatenate(([0.0], np.linalg.pinv(W) @ w))
        a = check(alloc, P, u)
        assert a.saturated and 0 < a.scale < 1
        delivered = W @ a.u[1:]
        # same direction, shorter
        np.testing.assert_allclose(delivered, a.scale * w, atol=1e-9)
        alpha, _ = lp_reference(W, FBAR, w)
        assert a.scale == pytest.approx(alpha, rel=1e-9)
    # 100 N along x: two thrusters of 10 N can give 20 N
    u = np.concatenate(([0.0], np.linalg.pinv(W) @ np.array([100.0, 0.0, 0.0])))
    assert alloc.solve(u).scale == pytest.approx(0.2)


def test_wheel_torque_is_clipped():
    a = allocator_for(P).solve(np.array([-5.0, *np.zeros(8)]))
    assert a.u[0] == -P.wheel_torque_limit
    assert a.wheel_clipped and a.saturated and a.scale == 1.0


def test_default_layout_uses_the_closed_form():
    assert find_pairs(P) == [(0, 1), (2, 3), (4, 5), (6, 7)]
    assert Allocator(P).method == "pairs"
    assert allocator_for(P) is allocator_for(P)


@pytest.mark.parametrize("make", [hexagon_pairs, irregular])
def test_other_thruster_lists(make):
    platform = make()
    alloc = Allocator(platform)
    assert alloc.method == ("pairs" if make is hexagon_pairs else "lp")
    wm = np.asarray(platform.wrench_matrix[:, 1:])
    rng = np.random.default_rng(11)
    for _ in range(40):
        u = np.concatenate(([0.0], rng.normal(0.0, 6.0, platform.n_thrusters)))
        a = check(alloc, platform, u)
        alpha, fuel = lp_reference(wm, platform.forces, wm @ u[1:])
        assert a.scale == pytest.approx(alpha, abs=1e-6)
        assert a.u[1:].sum() == pytest.approx(fuel, rel=1e-5, abs=1e-6)


def test_pairs_and_lp_agree_on_the_default_layout():
    pairs, lp = Allocator(P, "pairs"), Allocator(P, "lp")
    rng = np.random.default_rng(5)
    for _ in range(50):
        u = np.concatenate(([0.0], rng.normal(0.0, 8.0, 8)))
        a, b = pairs.solve(u), lp.solve(u)
        assert a.scale == pytest.approx(b.scale, abs=1e-6)
        assert a.u[1:].sum() == pytest.approx(b.u[1:].sum(), rel=1e-6, abs=1e-6)


def test_pairs_method_refused_for_a_layout_without_pairs():
    with pytest.raises(ValueError, match="lp"):
        Allocator(irregular(), "pairs")
    with pytest.raises(ValueError, match="shape"):
        allocator_for(P).solve(np.zeros(3))
