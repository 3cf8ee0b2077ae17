"""The wrench Σ∆ modulator: impulse delivered on the body wrench, valve limits, the wheel."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatfloor.config import WrenchSigmaDeltaConfig, load_config
from flatfloor.control.allocation import allocator_for
from flatfloor.control.modulators import SigmaDelta, WrenchSigmaDelta
from flatfloor.control.tracker import wrench_map

P = load_config().platform.to_platform()
H = 0.1
W = np.asarray(P.wrench_matrix, dtype=float)
PULSE = float(np.mean(P.forces)) * H  # 1 N s
T_MAP = wrench_map(P)


def modulator(**keys):
    m = WrenchSigmaDelta(P.forces, H, WrenchSigmaDeltaConfig(**keys))
    m.attach(P)
    return m


def body_request(fx=0.0, fy=0.0, tau_t=0.0, tau_w=0.0):
    """The least-norm relaxed request [τ_w, f_0 … f_7] of a body wrench."""
    return T_MAP @ np.array([tau_w, fx, fy, tau_t])


def run(m, requests):
    """Modulate a sequence of requests; (valves (N, n), wheel torques (N,), body wrench
    given each period (N, 3): thrusters' force and the body torque with the wheel's)."""
    ons, taus = [], []
    for k, u in enumerate(requests):
        on, tau = m.modulate(k * H, u)
        ons.append(on)
        taus.append(tau)
    ons, taus = np.array(ons), np.array(taus)
    thrust = (ons * P.forces) @ W[:, 1:].T
    given_ = thrust.copy()
    given_[:, 2] += W[2, 0] * taus
    return ons, taus, given_


def rising_edges(ons):
    before = np.vstack([np.zeros((1, ons.shape[1]), dtype=bool), ons[:-1]])
    return int((ons & ~before).sum())


def test_constant_force_delivers_the_impulse_within_a_pulse():
    m = modulator(firing_cost=0.0, fuel_cost=0.0)
    n = 600
    force = np.array([3.0, -1.2])
    u = body_request(*force)
    ons, taus, given_ = run(m, [u] * n)
    assert ons.any()
    delivered = given_[:, :2].sum(axis=0) * H
    np.testing.assert_array_less(np.abs(delivered - force * n * H), PULSE + 1e-9)
    # the body torque given stays near zero on the whole run (the wheel takes the rest)
    assert abs(given_[:, 2].sum() * H) < 1.0
    # what is owed stays bounded along the run, not only at its end
    running = np.cumsum(given_[:, :2], axis=0) * H - np.outer(np.arange(1, n + 1), force) * H
    assert np.abs(running).max() <= 2 * PULSE
    assert np.all(np.abs(m.owed_force) <= PULSE + 1e-9)
    assert np.all(np.abs(taus) <= P.wheel_torque_limit + 1e-12)


def test_firing_cost_gives_fewer_openings_for_the_same_impulse():
    n = 600
    force = np.array([1.5, 0.0])
    u = body_request(*force)
    edges, delivered = [], []
    for cost in (0.0, 4.0):
        ons, _, given_ = run(modulator(firing_cost=cost), [u] * n)
        edges.append(rising_edges(ons))
        delivered.append(given_[:, :2].sum(axis=0) * H)
    for d in delivered:
        np.testing.assert_array_less(np.abs(d - force * n * H), 3 * PULSE)
    assert edges[1] < 0.8 * edges[0], edges


def check_min_on_off(ons, min_on_periods, min_off_periods):
    for i in range(ons.shape[1]):
        col = ons[:, i].astype(int)
        changes = np.flatnonzero(np.diff(col)) + 1  # index where a new run starts
        starts = np.concatenate(([0], changes))
        ends = np.concatenate((changes, [col.size]))
        for j, (a, b) in enumerate(zip(starts, ends, strict=True)):
            last = b == col.size
            if col[a] and not last:
                assert b - a >= min_on_periods, (i, a, b)
            if not col[a] and j > 0 and not last:
                assert b - a >= min_off_periods, (i, a, b)


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    min_on=st.sampled_from([0.1, 0.2, 0.3]),
    min_off=st.sampled_from([0.1, 0.2, 0.4]),
    cost=st.sampled_from([0.0, 1.5]),
)
def test_min_on_and_min_off_are_honoured(seed, min_on, min_off, cost):
    rng = np.random.default_rng(seed)
    m = modulator(min_on=min_on, min_off=min_off, firing_cost=cost)
    n = 150
    requests = np.column_stack([rng.normal(0.0, 1.0, n), rng.normal(0.0, 6.0, (n, P.n_thrusters))])
    ons, taus, _ = run(m, requests)
    assert ons.any()
    check_min_on_off(ons, round(min_on / H), round(min_off / H))
    assert np.all(np.abs(taus) <= P.wheel_torque_limit + 1e-12)


def test_zero_mean_alternating_request_opens_no_valve_unlike_per_thruster_sigma_delta():
    n = 200
    requests = [body_request(fx=2.0 if k % 2 == 0 else -2.0) for k in range(n)]
    ons, _, _ = run(modulator(firing_cost=0.0), requests)
    allocator = allocator_for(P)
    sd = SigmaDelta(P.forces, H)
    sd_ons = np.array([sd.step(k * H, allocator.solve(u).u[1:]) for k, u in enumerate(requests)])
    assert rising_edges(ons) <= 1
    assert rising_edges(sd_ons) >= 10
    assert rising_edges(sd_ons) > 10 * rising_edges(ons)


def test_small_pure_torque_is_given_by_the_wheel():
    m = modulator()
    for k in range(50):
        on, tau = m.modulate(k * H, body_request(tau_w=0.5))
        assert not on.any()
        assert tau == pytest.approx(0.5, abs=1e-12)
    m.reset()
    for k in range(50):
        on, tau = m.modulate(k * H, body_request(tau_w=-7.0))
        assert not on.any()
        assert abs(tau) <= P.wheel_torque_limit + 1e-12
        assert tau == pytest.approx(-P.wheel_torque_limit)


def test_disabled_valve_never_opens_and_the_others_give_the_force():
    n = 600
    force = np.array([2.0, 0.0])
    u = body_request(*force)
    ons_ref, _, _ = run(modulator(), [u] * n)
    assert ons_ref[:, 3].any()  # the healthy run uses thruster 3 (+x)
    m = modulator()
    m.disable(3)
    ons, taus, given_ = run(m, [u] * n)
    assert not ons[:, 3].any()
    assert ons[:, 6].any()  # the other +x thruster takes its share
    delivered = given_[:, :2].sum(axis=0) * H
    np.testing.assert_array_less(np.abs(delivered - force * n * H), 3 * PULSE)
    assert abs(given_[:, 2].sum() * H) < 3.0


def test_disable_midway_through_a_pulse_closes_the_valve():
    m = modulator(min_on=0.5, firing_cost=0.0)
    u = body_request(fx=8.0)
    k = 0
    while not m.on[3] and k < 20:
        m.modulate(k * H, u)
        k += 1
    assert m.on[3]
    m.disable(3)
    on, _ = m.modulate(k * H, u)  # within its minimum on time, but disabled: closed
    assert not on[3]


def test_modulate_before_attach_and_attach_to_other_thrusters_raise():
    m = WrenchSigmaDelta(P.forces, H)
    with pytest.raises(ValueError, match="attach"):
        m.modulate(0.0, np.zeros(P.nu))
    with pytest.raises(ValueError, match="attach"):
        m.step(0.0, np.zeros(P.n_thrusters))
    with pytest.raises(ValueError, match="thrusters"):
        WrenchSigmaDelta(np.full(P.n_thrusters, 8.0), H).attach(P)
    with pytest.raises(ValueError, match="thrusters"):
        WrenchSigmaDelta(np.full(4, 10.0), H).attach(P)


def test_step_is_the_thruster_only_form_of_modulate():
    rng = np.random.default_rng(5)
    a, b = modulator(), modulator()
    for k in range(100):
        f = rng.normal(0.0, 5.0, P.n_thrusters)
        on_a = a.step(k * H, f)
        on_b, _ = b.modulate(k * H, np.concatenate(([0.0], f)))
        np.testing.assert_array_equal(on_a, on_b)
    with pytest.raises(ValueError):
        a.step(0.0, np.zeros(3))
