"""The default tracker: wrench map, TVLQR equivalence, disturbance observer, owed impulse,
fault isolation and monitor, and its nodes."""

import math

import numpy as np
import pytest
from test_tvlqr import accelerating_line, rest_trajectory  # the plans the TVLQR is tested on

from flatfloor.config import TrackerConfig, TVLQRConfig, WrenchSigmaDeltaConfig, load_config
from flatfloor.control.allocation import allocator_for
from flatfloor.control.faults import ThrusterMonitor
from flatfloor.control.modulators import SigmaDelta, WrenchSigmaDelta
from flatfloor.control.nodes import ControllerNode, ModulatorNode, trajectory_message
from flatfloor.control.tracker import Tracker, tracker_weights, wrench_map
from flatfloor.control.tvlqr import design, tvlqr
from flatfloor.messages.types import (
    ControlRequest,
    StateEstimate,
    ThrusterCommand,
    ThrusterHealth,
    WheelCommand,
)
from flatfloor.model.dynamics import rk4_step

P = load_config().platform.to_platform()
H = 0.1
NS = 1_000_000_000
W = np.asarray(P.wrench_matrix, dtype=float)
N = P.n_thrusters
INERTIA = np.array([P.mass, P.mass, P.inertia])


def plain(**keys):
    """Tracker settings with every addition off unless given."""
    base = dict(disturbance_time_constant=0.0, disturbance_torque_time_constant=0.0,
                owed_impulse=False, fault_detection=False, replan_horizon=0.0)
    return TrackerConfig(**{**base, **keys})


def to_world(theta, body):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c * body[0] - s * body[1], s * body[0] + c * body[1], body[2]])


def perturbed(traj, t, dx=(0.03, -0.02, 0.05, 0.01, -0.02, 0.01, 2.0)):
    return traj.state(t) + np.array(dx)


# ---------------------------------------------------------------------- wrench map


def test_wrench_map_inverts_the_thruster_wrench():
    t_map = wrench_map(P)
    assert t_map.shape == (P.nu, 4)
    np.testing.assert_allclose(W[:, 1:] @ t_map[1:, 1:], np.eye(3), atol=1e-12)
    assert t_map[0, 0] == 1.0
    assert not t_map[0, 1:].any() and not t_map[1:, 0].any()


@pytest.mark.parametrize("failed", [0, 3, 7])
def test_wrench_map_of_the_usable_thrusters(failed):
    usable = np.ones(N, dtype=bool)
    usable[failed] = False
    t_map = wrench_map(P, usable)
    np.testing.assert_allclose(t_map[1 + failed], 0.0, atol=1e-12)
    np.testing.assert_allclose(W[:, 1:] @ t_map[1:, 1:], np.eye(3), atol=1e-12)


def test_wrench_map_rejects_thrusters_that_cannot_give_every_wrench():
    usable = np.zeros(N, dtype=bool)
    usable[[3, 6]] = True  # only +x force
    with pytest.raises(ValueError, match="wheel_first"):
        wrench_map(P, usable)


def test_tracker_weights_sizes_of_r():
    assert tracker_weights(P, TrackerConfig()).r.shape == (4,)
    assert tracker_weights(P, TrackerConfig(wheel_first=False)).r.shape == (P.nu,)
    with pytest.raises(ValueError, match="controller.r"):
        tracker_weights(P, TrackerConfig(r=[1.0] * P.nu))


# ---------------------------------------------------------------------- as the TVLQR


@pytest.mark.parametrize("traj", [accelerating_line(), rest_trajectory()], ids=["line", "rest"])
def test_plain_tracker_without_wheel_first_is_the_tvlqr(traj):
    bryson = dict(max_position_error=0.03, max_heading_error_deg=4.0, max_velocity_error=0.07,
                  max_angular_rate_error_deg=12.0, max_wheel_speed_error=20.0)
    tracker = Tracker.from_config(traj, P, plain(wheel_first=False, **bryson), H)
    lqr = tvlqr(traj, P, TVLQRConfig(**bryson), H)
    rng = np.random.default_rng(1)
    for k in range(0, 250, 7):
        t = k * H
        x = traj.state(min(t, traj.tf)) + rng.normal(0.0, [0.05, 0.05, 0.1, 0.02, 0.02, 0.02, 3])
        u = tracker.step(t, x)
        np.testing.assert_allclose(u, lqr.step(t, x), rtol=1e-12, atol=1e-12)
        tracker.sent(t, rng.random(N) < 0.3, 0.2)  # no effect with everything off
    np.testing.assert_array_equal(tracker.disturbance, 0.0)
    np.testing.assert_array_equal(tracker.owed, 0.0)


def test_wheel_first_gives_the_body_torque_to_the_wheel():
    traj = rest_trajectory()
    x = traj.state(0.0) + np.array([0, 0, 0.05, 0, 0, 0, 0])  # heading error only
    first = Tracker.from_config(traj, P, plain(), H).step(0.0, x)
    per_thruster = Tracker.from_config(traj, P, plain(wheel_first=False), H).step(0.0, x)
    for u in (first, per_thruster):
        np.testing.assert_allclose((W[:, 1:] @ u[1:])[:2], 0.0, atol=1e-9)  # no force
    assert abs(first[0]) > 3 * abs(per_thruster[0])  # the wheel turns the platform
    tau_first, tau_per = (W[:, 1:] @ first[1:])[2], (W[:, 1:] @ per_thruster[1:])[2]
    assert abs(tau_first) < 0.2 * abs(tau_per)  # the thrusters' couples hardly do
    assert np.abs(first[1:]).sum() < 0.2 * np.abs(per_thruster[1:]).sum()


# ---------------------------------------------------------------------- disturbance observer


@pytest.mark.parametrize("theta", [0.0, 0.7])
def test_disturbance_observer_finds_a_constant_world_force(theta):
    tc = 1.0
    traj = rest_trajectory(x=(0.0, 0.0, theta, 0, 0, 0, 0))
    tracker = Tracker.from_config(
        traj, P, plain(disturbance_time_constant=tc, disturbance_torque_time_constant=tc), H)
    force = np.array([2.0, 0.0])
    a = force / P.mass
    steps = int(round(5 * tc / H)) + 10
    for k in range(steps):
        t = k * H
        x = np.array([0.5 * a[0] * t**2, 0.5 * a[1] * t**2, theta, a[0] * t, a[1] * t, 0, 0])
        u = tracker.step(t, x)
        tracker.sent(t, np.zeros(N, dtype=bool), 0.0)
    d = tracker.disturbance
    np.testing.assert_allclose(d[:2], force, atol=0.02 * 2.0)
    assert abs(d[2]) < 1e-9
    # −d is fed forward as a body force through the thrusters
    extra = u - tracker.lqr.step(t, x)
    body = W[:, 1:] @ extra[1:]
    np.testing.assert_allclose(to_world(theta, body)[:2], -d[:2], atol=1e-9)
    assert abs(extra[0]) < 1e-12


def test_disturbance_observer_explains_the_thrust_sent():
    """Acceleration that the sent thrust explains is not a disturbance."""
    traj = rest_trajectory(x=(0.0, 0.0, 0.4, 0, 0, 0, 0))
    tracker = Tracker.from_config(traj, P, plain(disturbance_time_constant=1.0), H)
    on = np.zeros(N, dtype=bool)
    on[[3, 6]] = True  # +x body force, no torque: 20 N
    acc = to_world(0.4, W[:, 1:] @ (on * P.forces))[:2] / P.mass
    for k in range(60):
        t = k * H
        x = np.array([0, 0, 0.4, acc[0] * t, acc[1] * t, 0, 0])
        tracker.step(t, x)
        tracker.sent(t, on, 0.0)
    np.testing.assert_allclose(tracker.disturbance, 0.0, atol=1e-9)


# ---------------------------------------------------------------------- owed impulse


def test_owed_impulse_is_what_was_asked_and_not_sent():
    traj = accelerating_line()
    cfg = plain(owed_impulse=True, owed_impulse_time_constant=5.0)
    tracker = Tracker.from_config(traj, P, cfg, H)
    x0 = perturbed(traj, 0.0, dx=(0.05, -0.03, 0.2, 0.02, 0.01, 0.01, 0.0))
    u0 = tracker.step(0.0, x0)
    asked = W @ u0
    lim = P.wheel_torque_limit
    asked[2] += W[2, 0] * (np.clip(u0[0], -lim, lim) - u0[0])
    assert np.abs(asked[:2]).max() > 0.1
    tracker.sent(0.0, np.zeros(N, dtype=bool), 0.0)
    fade = math.exp(-H / 5.0)
    np.testing.assert_allclose(tracker.owed, to_world(x0[2], asked) * H * fade, atol=1e-12)

    # the next step feeds back the state the owed impulse will give
    x1 = perturbed(traj, H, dx=(0.05, -0.03, 0.2, 0.02, 0.01, 0.01, 0.0))
    u1 = tracker.step(H, x1)
    x_fb = x1.copy()
    x_fb[3:6] += tracker.owed / INERTIA
    np.testing.assert_allclose(u1, tracker.lqr.step(H, x_fb), atol=1e-12)
    other = Tracker.from_config(traj, P, plain(), H)
    np.testing.assert_allclose(other.step(0.0, x0), u0, atol=1e-12)
    other.sent(0.0, np.zeros(N, dtype=bool), 0.0)
    assert np.abs(other.step(H, x1) - u1).max() > 1e-3
    np.testing.assert_array_equal(other.owed, 0.0)


def test_owed_impulse_is_paid_by_what_is_sent():
    traj = rest_trajectory(x=(0, 0, 0, 0, 0, 0, 0))
    tracker = Tracker.from_config(traj, P, plain(owed_impulse=True), H)
    x = np.array([-0.05, 0, 0, 0, 0, 0, 0])  # behind in x: asks +x force
    u = tracker.step(0.0, x)
    on = np.zeros(N, dtype=bool)
    on[[3, 6]] = True
    tracker.sent(0.0, on, 0.0)
    asked = W @ u
    sent = W[:, 1:] @ (on * P.forces)
    fade = math.exp(-H / tracker.cfg.owed_impulse_time_constant)
    np.testing.assert_allclose(tracker.owed[:2], (asked - sent)[:2] * H * fade, atol=1e-12)
    assert abs(tracker.owed[0]) < abs(asked[0]) * H  # what was sent paid part of it


def test_sent_before_any_step_is_ignored():
    tracker = Tracker.from_config(rest_trajectory(), P, TrackerConfig(), H)
    tracker.sent(0.0, np.ones(N, dtype=bool), 1.0)
    np.testing.assert_array_equal(tracker.owed, 0.0)


# ---------------------------------------------------------------------- isolation


@pytest.mark.parametrize("wheel_first", [True, False])
def test_isolated_thruster_gets_no_force(wheel_first):
    traj = rest_trajectory()
    cfg = TrackerConfig(wheel_first=wheel_first, fault_detection=False)
    tracker = Tracker.from_config(traj, P, cfg, H)
    tracker.isolate(5, 1.5)
    assert not tracker.usable[5] and tracker.usable.sum() == N - 1
    assert len(tracker.faults) == 1
    when, what = tracker.faults[0]
    assert when == 1.5 and "thruster 5" in what
    rng = np.random.default_rng(2)
    for k in range(40):
        t = k * H
        x = perturbed(traj, t, dx=rng.normal(0.0, [0.05, 0.05, 0.1, 0.02, 0.02, 0.02, 3]))
        u = tracker.step(t, x)
        assert abs(u[1 + 5]) <= 1e-12
        assert np.abs(u[1:]).max() > 1e-3
        tracker.sent(t, rng.random(N) < 0.3, 0.0)


def test_isolated_thruster_gets_no_feedforward_of_the_plan():
    traj = accelerating_line()  # the plan itself uses thrusters 3 and 6
    tracker = Tracker.from_config(traj, P, TrackerConfig(fault_detection=False), H)
    planned = W @ tracker.step(1.0, traj.state(1.0))
    tracker.isolate(3, 0.0)
    u = tracker.step(1.0, traj.state(1.0))
    assert abs(u[1 + 3]) <= 1e-12
    np.testing.assert_allclose(W @ u, planned, atol=1e-9)  # the others give its share


def test_isolate_keeps_the_wrench_of_the_feedback():
    """Re-designed on the others, the tracker still pushes the way the error needs."""
    traj = rest_trajectory(x=(0, 0, 0, 0, 0, 0, 0))
    tracker = Tracker.from_config(traj, P, plain(), H)
    x = np.array([-0.05, 0, 0, 0, 0, 0, 0])
    before = W @ tracker.step(0.0, x)
    tracker.isolate(3, 0.0)
    after = W @ tracker.step(0.0, x)
    assert before[0] > 0.1 and after[0] > 0.1
    np.testing.assert_allclose(after, before, rtol=0.2, atol=0.05)


@pytest.mark.parametrize("index", [0, 3, 6])
def test_isolation_with_wheel_first_keeps_the_gains_a_re_design_would_give(index):
    """With the gains on the body wrench, the thrusters left give it as the full set did:
    swapping the map (no Riccati pass) is the full re-design, gain for gain."""
    traj = accelerating_line()
    tracker = Tracker.from_config(traj, P, TrackerConfig(fault_detection=False), H)
    before = tracker.lqr
    tracker.isolate(index, 0.0)
    usable = np.ones(N, dtype=bool)
    usable[index] = False
    t_map = wrench_map(P, usable)
    full = design(traj, P, before.weights, H, t_map)
    np.testing.assert_array_equal(tracker.lqr.input_map, t_map)
    np.testing.assert_allclose(tracker.lqr.gains, full.gains, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(tracker.lqr.hold_gain, full.hold_gain, rtol=1e-9, atol=1e-9)
    x = perturbed(traj, 2.0, dx=np.array([0.03, -0.02, 0.05, 0.01, 0.0, 0.02, 1.0]))
    np.testing.assert_allclose(tracker.lqr.step(2.0, x), full.step(2.0, x), atol=1e-9)


def test_handover_carries_disturbance_owed_and_isolated_thrusters():
    first = accelerating_line()
    tracker = Tracker.from_config(first, P, TrackerConfig(fault_detection=False), H)
    for k in range(20):
        t = k * H
        x = first.state(t) + np.array([0.02, 0, 0, 0.05 * t, 0, 0, 0])
        tracker.step(t, x)
        tracker.sent(t, np.zeros(N, dtype=bool), 0.0)
    tracker.isolate(2, 2.0)
    tracker.faults.clear()  # as the node does
    assert np.abs(tracker.disturbance).max() > 1e-3 and np.abs(tracker.owed).max() > 1e-3

    second = rest_trajectory(x=tuple(first.state(2.0)[:3]) + (0, 0, 0, 0))
    new = Tracker.from_config(second, P, TrackerConfig(fault_detection=False), H)
    new.handover(tracker)
    np.testing.assert_array_equal(new.disturbance, tracker.disturbance)
    np.testing.assert_array_equal(new.owed, tracker.owed)
    np.testing.assert_array_equal(new.usable, tracker.usable)
    assert new.faults == []
    new.disturbance[0] += 1.0  # a copy, not the same array
    assert new.disturbance[0] != tracker.disturbance[0]
    u = new.step(2.0, second.state(2.0) + np.array([0.05, 0.05, 0.1, 0, 0, 0, 0]))
    assert abs(u[1 + 2]) <= 1e-12

    fresh = Tracker.from_config(second, P, TrackerConfig(fault_detection=False), H)
    fresh.handover(object())  # not a tracker: nothing carried
    np.testing.assert_array_equal(fresh.disturbance, 0.0)
    assert fresh.usable.all()


def test_reset_keeps_isolated_thrusters():
    tracker = Tracker.from_config(rest_trajectory(), P, TrackerConfig(), H)
    tracker.step(0.0, rest_trajectory().state(0.0))
    tracker.sent(0.0, np.zeros(N, dtype=bool), 0.0)
    tracker.isolate(1, 0.0)
    tracker.reset()
    assert not tracker.usable[1]
    np.testing.assert_array_equal(tracker.owed, 0.0)
    assert tracker.monitor is not None


# ---------------------------------------------------------------------- fault monitor


def thruster_wrench(k):
    return W[:, 1 + k] * P.forces[k]


def test_monitor_finds_a_thruster_that_gives_nothing():
    rng = np.random.default_rng(11)
    monitor = ThrusterMonitor(P, H)
    usable = np.ones(N, dtype=bool)
    failed, noise = 6, 0.5
    found = None
    for _ in range(60):  # 6 s (the score needs ~4.6 s of memory to pass 24 from a start)
        on = rng.random(N) < 0.2
        on[failed] = rng.random() < 0.4  # commanded now and then, as a tracker does
        residual = rng.normal(0.0, noise, 3) - (thruster_wrench(failed) if on[failed] else 0.0)
        found = monitor.update(residual, on, usable)
        if found is not None:
            break
    assert found == (failed, "failed")
    assert monitor.deficit[failed] > 0.7
    assert monitor.score[failed] == monitor.score.max()


def test_monitor_ignores_an_isolated_thruster():
    rng = np.random.default_rng(12)
    monitor = ThrusterMonitor(P, H)
    usable = np.ones(N, dtype=bool)
    usable[6] = False
    for k in range(100):
        on = np.zeros(N, dtype=bool)
        on[6] = k % 2 == 0
        residual = rng.normal(0.0, 0.5, 3) - (thruster_wrench(6) if on[6] else 0.0)
        assert monitor.update(residual, on, usable) is None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_monitor_raises_no_alarm_on_noise(seed):
    rng = np.random.default_rng(seed)
    monitor = ThrusterMonitor(P, H)
    usable = np.ones(N, dtype=bool)
    size = float(np.linalg.norm(thruster_wrench(0))) / math.sqrt(3)
    for _ in range(600):  # 60 s
        on = rng.random(N) < 0.3
        assert monitor.update(rng.normal(0.0, size, 3), on, usable) is None


def test_monitor_forget_drops_the_evidence():
    rng = np.random.default_rng(3)
    monitor = ThrusterMonitor(P, H)
    usable = np.ones(N, dtype=bool)
    on = np.zeros(N, dtype=bool)
    on[4] = True
    for _ in range(5):
        monitor.update(rng.normal(0.0, 0.1, 3) - thruster_wrench(4), on, usable)
    monitor.forget(4)
    # with its evidence gone, it is not reported on the next period
    assert monitor.update(np.zeros(3), np.zeros(N, dtype=bool), usable) is None
    assert monitor.score[4] == 0.0


def test_tracker_isolates_a_failed_thruster_in_closed_loop():
    """Plant, tracker and wrench Σ∆ in a loop; thruster 3 (+x) gives nothing when opened."""
    traj = rest_trajectory(x=(0, 0, 0, 0, 0, 0, 0))
    tracker = Tracker.from_config(traj, P, TrackerConfig(), H)
    mod = WrenchSigmaDelta(P.forces, H)
    mod.attach(P)
    x = np.array([-0.3, 0.1, 0.0, 0, 0, 0, 0])
    found_at = None
    for k in range(400):
        t = k * H
        u = tracker.step(t, x)
        on, tau = mod.modulate(t, u)
        tracker.sent(t, on, tau)
        if found_at is None and not tracker.usable[3]:
            found_at = t
            mod.disable(3)
        given_ = on & (np.arange(N) != 3)
        x = rk4_step(x, np.concatenate(([tau], given_ * P.forces)), P, H)
    assert found_at is not None
    assert tracker.usable.sum() == N - 1
    assert sum("thruster 3 found failed" in what for _, what in tracker.faults) == 1
    assert np.hypot(x[0], x[1]) < 0.03 and abs(x[2]) < 0.05


# ---------------------------------------------------------------------- config


def test_default_roles_are_the_tracker_and_the_wrench_sigma_delta():
    cfg = load_config()
    assert type(cfg.controller) is TrackerConfig
    assert type(cfg.modulator) is WrenchSigmaDeltaConfig
    assert cfg.controller == TrackerConfig()


# ---------------------------------------------------------------------- nodes


def estimate(t_ns, x):
    return StateEstimate(t_ns, np.asarray(x, dtype=float), np.eye(7) * 1e-4)


def test_controller_node_publishes_health_and_events():
    traj = rest_trajectory()
    built = []

    def factory(tr):
        built.append(Tracker.from_config(tr, P, TrackerConfig(fault_detection=False), H))
        return built[-1]

    node = ControllerNode(factory, int(H * NS))
    assert node.reset(0) == {}
    msg = trajectory_message(0, traj)
    x = perturbed(traj, 0.0)
    closed = np.zeros(N, dtype=bool)
    out = node.step(0, {"trajectory": msg, "estimate": estimate(0, x),
                        "thrusters": ThrusterCommand(0, closed)})
    assert set(out) >= {"request", "reference", "health"}
    assert isinstance(out["request"], ControlRequest)
    assert out["health"].usable.all() and "events" not in out
    tracker = node.controller
    assert tracker is built[0]

    t1 = int(H * NS)
    out = node.step(t1, {"trajectory": msg, "estimate": estimate(t1, x),
                         "thrusters": ThrusterCommand(0, closed), "wheel": WheelCommand(0, 0.0)})
    assert "health" not in out and "events" not in out
    assert len(built) == 1  # the same trajectory message: no new controller
    assert np.abs(tracker.owed).max() > 0  # the command sent was handed to the tracker

    tracker.isolate(4, 0.15)
    t2 = 2 * t1
    out = node.step(t2, {"trajectory": msg, "estimate": estimate(t2, x)})
    assert "health" in out
    np.testing.assert_array_equal(out["health"].usable, np.arange(N) != 4)
    assert out["health"].stamp_ns == t2
    events = out["events"]
    assert len(events.event) == 1 and "thruster 4" in events.event[0]
    assert events.t[0] == pytest.approx(0.15)
    assert tracker.faults == []
    assert abs(out["request"].u[1 + 4]) <= 1e-12

    out = node.step(3 * t1, {"trajectory": msg, "estimate": estimate(3 * t1, x)})
    assert "health" not in out and "events" not in out


def test_controller_node_ignores_a_command_stamped_later():
    traj = rest_trajectory()
    node = ControllerNode(lambda tr: Tracker.from_config(tr, P, TrackerConfig(), H), int(H * NS))
    node.reset(0)
    msg = trajectory_message(0, traj)
    x = perturbed(traj, 0.0)
    node.step(0, {"trajectory": msg, "estimate": estimate(0, x)})
    later = ThrusterCommand(5 * int(H * NS), np.zeros(N, dtype=bool))
    node.step(int(H * NS), {"trajectory": msg, "estimate": estimate(int(H * NS), x),
                            "thrusters": later})
    np.testing.assert_array_equal(node.controller.owed, 0.0)


def test_controller_node_hands_over_on_a_new_trajectory():
    first, second = rest_trajectory(), rest_trajectory(x=(0.1, 0.1, 0.0, 0, 0, 0, 0))
    node = ControllerNode(lambda tr: Tracker.from_config(tr, P, TrackerConfig(), H), int(H * NS))
    node.reset(0)
    x = perturbed(first, 0.0)
    node.step(0, {"trajectory": trajectory_message(0, first), "estimate": estimate(0, x)})
    node.controller.isolate(0, 0.0)
    node.step(1, {"trajectory": trajectory_message(0, first), "estimate": estimate(1, x)})
    old = node.controller
    out = node.step(2, {"trajectory": trajectory_message(2, second), "estimate": estimate(2, x)})
    assert node.controller is not old
    assert not node.controller.usable[0]
    assert "health" not in out  # the mask did not change
    assert "events" not in out  # the fault was reported by the old tracker's node step


def modulator_node(modulator):
    allocator = allocator_for(P)
    return ModulatorNode(modulator, lambda u: allocator.solve(u).u, P, int(H * NS))


def forward_request(t_ns, fx=4.0):
    return ControlRequest(t_ns, wrench_map(P) @ np.array([0.0, fx, 0.0, 0.0]))


@pytest.mark.parametrize("health", [False, True])
def test_modulator_node_never_opens_an_unusable_valve(health):
    node = modulator_node(WrenchSigmaDelta(P.forces, H))
    out = node.reset(0)
    assert not out["thrusters"].on.any()
    usable = np.ones(N, dtype=bool)
    usable[3] = False
    mask = ThrusterHealth(0, usable)
    opened = np.zeros(N, dtype=int)
    for k in range(1, 200):
        t_ns = k * int(H * NS)
        inputs = {"request": forward_request(t_ns)}
        if health:
            inputs["health"] = mask
        out = node.step(t_ns, inputs)
        opened += out["thrusters"].on
        assert abs(out["wheel"].torque) <= P.wheel_torque_limit
    if health:
        assert opened[3] == 0 and opened[6] > 0
        assert node.modulator.disabled[3]
    else:
        assert opened[3] > 0


def test_modulator_node_with_health_and_a_per_thruster_modulator():
    node = modulator_node(SigmaDelta(P.forces, H))
    node.reset(0)
    usable = np.ones(N, dtype=bool)
    usable[6] = False
    opened = np.zeros(N, dtype=int)
    for k in range(1, 100):
        t_ns = k * int(H * NS)
        out = node.step(t_ns, {"request": forward_request(t_ns),
                               "health": ThrusterHealth(0, usable)})
        opened += out["thrusters"].on
    assert opened[6] == 0 and opened[3] > 0


def test_modulator_node_passes_the_raw_request_to_modulate():
    """The wrench Σ∆ gets the request as is: a negative force on one thruster is a push by
    the opposite one (the allocator is not called)."""
    calls = []
    allocator = allocator_for(P)

    def allocate(u):
        calls.append(u)
        return allocator.solve(u).u

    node = ModulatorNode(WrenchSigmaDelta(P.forces, H), allocate, P, int(H * NS))
    node.reset(0)
    u = np.zeros(P.nu)
    u[1 + 2] = -4.0  # thruster 2 pushes −x: this asks for +x
    opened = np.zeros(N, dtype=int)
    for k in range(1, 60):
        t_ns = k * int(H * NS)
        opened += node.step(t_ns, {"request": ControlRequest(t_ns, u)})["thrusters"].on
    assert calls == []
    assert opened[2] == 0 and opened[3] + opened[6] > 0


# ----------------------------------------------------------------------------- re-planning


def test_a_platform_ahead_of_the_plan_is_re_planned_from_where_it_is():
    traj = accelerating_line(duration=20.0, accel=0.02)
    cfg = plain(replan_horizon=5.0, replan_lead=0.05, replan_period=1.0)
    tracker = Tracker.from_config(traj, P, cfg, H)
    on_track = perturbed(traj, 4.0, dx=(0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    tracker.step(4.0, on_track)
    assert tracker.replan_times == []  # 1 cm: within the lead, the mission plan is tracked
    direction = traj.state(8.0)[3:5] / np.linalg.norm(traj.state(8.0)[3:5])
    ahead = traj.state(8.0).copy()
    ahead[0:2] += 0.2 * direction  # 20 cm further along the path
    u = tracker.step(8.0, ahead)
    assert len(tracker.replan_times) == 1
    segment = tracker._segment
    np.testing.assert_allclose(segment.trajectory.x[0], ahead, atol=1e-9)  # from the estimate
    np.testing.assert_allclose(segment.trajectory.x[-1], traj.state(13.0), atol=1e-9)
    # it keeps going forward (no push back along the track) and meets the plan 5 s later
    fb = np.asarray(P.wrench_matrix[:2, 1:]) @ (u[1:] - traj.input(8.0)[1:])
    plain_u = Tracker.from_config(traj, P, plain(), H).step(8.0, ahead)
    plain_fb = np.asarray(P.wrench_matrix[:2, 1:]) @ (plain_u[1:] - traj.input(8.0)[1:])
    assert plain_fb @ direction < -1.0  # the plain tracker pushes back hard
    assert abs(fb @ direction) < abs(plain_fb @ direction) / 3
    v = segment.trajectory.x[:, 3:5] @ direction
    assert v.min() > -1e-6  # the re-plan never moves back along the path
    # the reference published stays the mission plan's
    np.testing.assert_allclose(tracker.reference(8.0)[0], traj.state(8.0))
    # not again before replan_period
    tracker.step(8.5, ahead)
    assert len(tracker.replan_times) == 1


def test_re_planning_at_every_period_and_its_warm_start():
    traj = accelerating_line(duration=10.0)
    cfg = plain(replan_horizon=3.0, replan_lead=0.0, replan_period=H)
    tracker = Tracker.from_config(traj, P, cfg, H)
    for k in range(20):
        t = k * H
        tracker.step(t, perturbed(traj, t))
    assert len(tracker.replan_times) == 20
    assert tracker._replanned is not None and tracker._replanned.iterations <= 10
    # within two periods of the mission plan's end there is nothing to re-plan
    tracker.step(traj.tf - H, traj.state(traj.tf - H))
    assert tracker._segment is None and len(tracker.replan_times) == 20


def test_monitor_names_a_thruster_stuck_open():
    rng = np.random.default_rng(21)
    monitor = ThrusterMonitor(P, H)
    usable = np.ones(N, dtype=bool)
    found = None
    for _ in range(60):
        on = rng.random(N) < 0.1  # the others now and then; the stuck one pushes always
        found = monitor.update(thruster_wrench(3) + rng.normal(0.0, 0.3, 3), on, usable)
        if found is not None:
            break
    assert found == (3, "stuck open")


def test_a_thruster_failed_while_always_commanded_is_not_its_partner_stuck_open():
    """Thruster 3 commanded throughout and giving nothing leaves the push of its partner 2
    (same point, the other way): the two cannot be told apart, so neither is named."""
    rng = np.random.default_rng(22)
    monitor = ThrusterMonitor(P, H)
    usable = np.ones(N, dtype=bool)
    on = np.zeros(N, dtype=bool)
    on[3] = True
    for _ in range(60):
        assert monitor.update(-thruster_wrench(3) + rng.normal(0.0, 0.3, 3), on,
                              usable) != (2, "stuck open")
