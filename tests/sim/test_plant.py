"""The truth plant against analytic cases, and the kernel against its numpy reference."""

import math

import numpy as np
import pytest

from flatfloor.config import load_config
from flatfloor.messages.types import ThrusterCommand, WheelCommand
from flatfloor.model.platform import STANDARD_GRAVITY
from flatfloor.runtime.node import check_node, seconds_to_ns
from flatfloor.sim.actuators import ValveBank
from flatfloor.sim.floor import FloorMap
from flatfloor.sim.kernel import advance, advance_reference, contact_points
from flatfloor.sim.plant import Plant

CFG = load_config()
P = CFG.plant.to_platform()
FLAT = FloorMap.flat_floor()
PERIOD = seconds_to_ns(0.1)


def plant(x0, floor=FLAT, platform=P, **kw) -> Plant:
    return Plant(platform, floor, np.asarray(x0, float), PERIOD, **kw)


def run(pl: Plant, seconds: float, on=None, torque=0.0) -> np.ndarray:
    pl.reset(0)
    n = pl.platform.n_thrusters
    cmd = ThrusterCommand(0, np.zeros(n, bool) if on is None else np.asarray(on, bool))
    t = 0
    for _ in range(round(seconds / 0.1)):
        out = pl.step(t, {"thrusters": cmd, "wheel": WheelCommand(t, torque)})
        t += PERIOD
    return out["state"].x


def test_plant_is_a_conforming_node():
    check_node(plant(np.zeros(7)))


def test_free_coast_on_flat_floor_is_uniform_straight_line_motion():
    x0 = np.array([0.1, -0.3, 0.5, 0.02, -0.013, 0.01, 3.0])
    x = run(plant(x0), 100.0)
    expected = x0.copy()
    expected[:3] += 100.0 * x0[3:6]
    np.testing.assert_allclose(x, expected, rtol=0, atol=1e-9)


def test_wheel_torque_conserves_angular_momentum():
    x0 = np.array([0, 0, 0, 0, 0, 0.02, 1.0])
    pl = plant(x0)
    x = run(pl, 2.0, torque=0.5)
    ib, iw = P.inertia, P.wheel_inertia
    assert ib * x[5] + iw * x[6] == pytest.approx(ib * x0[5] + iw * x0[6], abs=1e-9)
    assert x[6] == pytest.approx(1.0 + 0.5 / iw * 2.0, rel=1e-9)


def test_wheel_friction_is_internal_and_conserves_momentum():
    x0 = np.array([0, 0, 0, 0, 0, 0.0, 30.0])
    pl = plant(x0, wheel_friction=(0.001, 0.002))
    x = run(pl, 10.0)
    assert x[6] < 30.0
    assert P.inertia * x[5] + P.wheel_inertia * x[6] == pytest.approx(
        P.wheel_inertia * 30.0, abs=1e-9
    )


@pytest.mark.parametrize("contact", ["pads", "single"])
@pytest.mark.parametrize("slope", [(1e-3, 0.0), (-4e-4, 7e-4)])
def test_uniform_slope_accelerates_at_g_s_and_does_not_turn(contact, slope):
    n = 65
    xs = np.linspace(-4.5, 4.5, n)
    gx, gy = slope
    heights = gx * xs[None, :] + gy * xs[::-1, None]  # row 0 is +y
    heights -= heights.min()
    floor = FloorMap.from_array(heights, 9.0)
    x = run(plant(np.zeros(7), floor=floor, contact=contact), 10.0)
    ax, ay = 2 * x[0] / 100.0, 2 * x[1] / 100.0
    assert ax == pytest.approx(-STANDARD_GRAVITY * gx, rel=0.01)
    assert ay == pytest.approx(-STANDARD_GRAVITY * gy, rel=0.01, abs=1e-12)
    assert abs(x[2]) < 1e-9 and abs(x[5]) < 1e-9


def test_curved_floor_turns_three_pads_but_not_a_single_contact():
    n = 129
    g = np.linspace(-4.5, 4.5, n)
    xx, yy = np.meshgrid(g, g[::-1])
    heights = 1e-3 * np.sin(2.0 * xx) * np.sin(1.3 * yy) + 0.002
    floor = FloorMap.from_array(heights, 9.0)
    x0 = [0.3, 0.2, 0.1, 0, 0, 0, 0]
    pads = run(plant(x0, floor=floor, contact="pads"), 5.0)
    single = run(plant(x0, floor=floor, contact="single"), 5.0)
    assert abs(pads[5]) > 1e-6
    assert abs(single[5] - 0.0) < 1e-15


@pytest.mark.parametrize("i", range(8))
def test_each_thruster_alone_gives_force_and_torque_of_its_column(i):
    on = np.zeros(8, bool)
    on[i] = True
    pl = Plant(P, FLAT, np.zeros(7), seconds_to_ns(0.001))
    x = pl.step(0, {"thrusters": ThrusterCommand(0, on), "wheel": None})["state"].x
    b = P.input_matrix(0.0)[:, 1 + i] * 10.0
    # one 1 ms step from rest: v = a dt (the heading change, O(dt²), is negligible)
    np.testing.assert_allclose(x[3:6], b[3:6] * 0.001, rtol=1e-6, atol=1e-11)


def test_numba_kernel_matches_numpy_reference():
    n = 65
    g = np.linspace(-4.5, 4.5, n)
    xx, yy = np.meshgrid(g, g[::-1])
    heights = 5e-4 * (np.cos(1.1 * xx) + np.sin(0.7 * yy + 0.3 * xx)) + 0.001
    floor = FloorMap.from_array(heights, 9.0)
    rng = np.random.default_rng(3)
    u = np.zeros((500, 9))
    u[:, 0] = rng.uniform(-2, 2, 500)
    u[:, 1:] = 10.0 * (rng.random((500, 8)) < 0.3)
    x0 = np.array([0.4, -0.2, 3.1, 0.05, 0.02, 0.3, 61.0])
    for contact in ("pads", "single"):
        pads = contact_points(P, contact)
        ref = advance_reference(x0, u, 0.001, P, floor, pads, visc=1e-3, coul=2e-3)
        got, _ = advance(
            x0, u, 0.001, P.mass, P.inertia, P.wheel_inertia, P.wrench_matrix,
            P.wheel_torque_limit, P.wheel_speed_limit, 1e-3, 2e-3, pads, *floor.kernel_args(),
        )
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_wheel_torque_limit_and_speed_saturation():
    pl = plant(np.zeros(7))
    x = run(pl, 1.0, torque=5.0)  # clipped to 1.44 N m
    assert x[6] == pytest.approx(1.44 / P.wheel_inertia * 1.0, rel=1e-9)
    pl = plant(np.array([0, 0, 0, 0, 0, 0, P.wheel_speed_limit - 0.5]))
    x = run(pl, 2.0, torque=1.0)
    assert x[6] <= P.wheel_speed_limit + 1.44 / P.wheel_inertia * 0.001
    assert pl.stats.wheel_saturated_s > 1.9
    # torque back from the limit is allowed
    pl = plant(np.array([0, 0, 0, 0, 0, 0, P.wheel_speed_limit + 1.0]))
    x = run(pl, 0.1, torque=-1.0)
    assert x[6] < P.wheel_speed_limit


def test_valve_delay_shifts_the_thrust():
    on = np.zeros(8, bool)
    on[0] = True
    fast = run(plant(np.zeros(7)), 0.1, on=on)
    slow_plant = plant(np.zeros(7), valves=ValveBank(8, seconds_to_ns(0.03), 0))
    slow = run(slow_plant, 0.1, on=on)
    assert slow[4] == pytest.approx(fast[4] * 0.7, rel=1e-3)
    assert slow_plant.stats.valve_open_s == pytest.approx(0.07)


def test_valve_bank_timeline():
    vb = ValveBank(2, delay_open_ns=250, delay_close_ns=120)
    p = vb.open_profile(0, np.array([True, False]), 10, 100)
    assert p[:, 0].tolist() == [False] * 3 + [True] * 7
    p = vb.open_profile(1000, np.array([False, False]), 10, 100)
    assert p[:, 0].tolist() == [True, True] + [False] * 8
    assert not p[:, 1].any()


def test_failed_and_stuck_open_thrusters():
    on = np.zeros(8, bool)
    on[0] = True
    pl = plant(np.zeros(7), valves=ValveBank(8, failed=[0], stuck_open=[3]))
    x = run(pl, 1.0, on=on)
    # thruster 0 never fires; thruster 3 (+x body, −r f) is always on
    assert x[3] == pytest.approx(10.0 / P.mass * 1.0, rel=1e-2)
    assert x[5] < 0
    assert pl.stats.valve_open_s == pytest.approx(1.0)


def test_model_errors_change_the_plant_geometry():
    cfg = load_config(
        overrides=[
            "plant.thruster_force_scale=[1.1, 1, 1, 1, 1, 1, 1, 1]",
            "plant.thruster_angle_error_deg=[5, 0, 0, 0, 0, 0, 0, 0]",
            "plant.mass=230",
        ]
    )
    truth = cfg.plant.to_platform()
    model = cfg.platform.to_platform()
    assert truth.forces[0] == pytest.approx(11.0)
    assert truth.mass == 230.0 and model.mass == 221.67
    a = math.radians(5)
    np.testing.assert_allclose(truth.directions[0], [-math.sin(a), math.cos(a)])
