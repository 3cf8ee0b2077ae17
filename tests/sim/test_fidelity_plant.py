"""The truth plant's fidelity effects against analytic cases: the centre of mass off the
geometric centre, the air bearings' residual wrench, the wheel motor's lag, the cold-gas
supply (tank law, regulator droop, blow-down, mass and inertia), and the motion capture's
marker offset and frame misalignment."""

import json
import math

import numpy as np
import pytest

import flatfloor
from flatfloor.config import build_config
from flatfloor.errors import ConfigError
from flatfloor.messages.types import PlatformState, ThrusterCommand, WheelCommand
from flatfloor.model.platform import STANDARD_GRAVITY
from flatfloor.runtime.node import check_node, seconds_to_ns
from flatfloor.sim.actuators import GasSupply
from flatfloor.sim.floor import FloorMap
from flatfloor.sim.kernel import (
    advance,
    advance_reference,
    contact_loads,
    contact_points,
    contact_wrench,
)
from flatfloor.sim.plant import Plant
from flatfloor.sim.sensors import MotionCapture, sensor_rngs

FLAT = FloorMap.flat_floor()
PERIOD = seconds_to_ns(0.1)


def platform(**plant):
    return build_config({"plant": plant}).plant.to_platform()


def plant_of(plant: dict, x0=None, floor=FLAT, contact="pads") -> Plant:
    cfg = build_config({"plant": plant, "floor": {"contact": contact}})
    pl = Plant.from_config(cfg, floor, PERIOD)
    if x0 is not None:
        pl.x0 = np.asarray(x0, dtype=float)
    return pl


def fly(pl: Plant, seconds: float, on=(), torque=0.0, every=None) -> np.ndarray:
    """Run ``pl`` from reset with the thrusters ``on`` open and the wheel torque held; call
    ``every(t_end [s], pl)`` after each period."""
    pl.reset(0)
    n = pl.platform.n_thrusters
    valves = np.zeros(n, bool)
    valves[list(on)] = True
    t = 0
    for _ in range(round(seconds / 0.1)):
        out = pl.step(t, {"thrusters": ThrusterCommand(t, valves),
                          "wheel": WheelCommand(t, torque)})
        t += PERIOD
        if every is not None:
            every(t / 1e9, pl)
    return out["state"].x


def slope_floor(gx: float, gy: float) -> FloorMap:
    xs = np.linspace(-4.5, 4.5, 65)
    heights = gx * xs[None, :] + gy * xs[::-1, None]  # row 0 is +y
    return FloorMap.from_array(heights - heights.min(), 9.0)


# ---- centre of mass ----------------------------------------------------------------------


@pytest.mark.parametrize("com", [(0.03, -0.02), (-0.05, 0.04), (0.0, 0.1)])
def test_pad_loads_put_the_weight_at_the_centre_of_mass(com):
    p = platform(com_offset=list(com))
    w = p.mass * STANDARD_GRAVITY
    loads = p.pad_loads(w)
    assert loads.sum() == pytest.approx(w, rel=1e-14)
    np.testing.assert_allclose(loads @ p.pad_positions(), w * np.array(com), atol=1e-12 * w)
    assert (loads > 0).all()
    centred = platform().pad_loads(w)
    assert centred.tolist() == [w / 3] * 3  # equal thirds, exactly


def test_the_lever_arms_are_about_the_centre_of_mass():
    c = np.array([0.04, -0.03])
    p = platform(com_offset=c.tolist())
    arm = p.positions - c
    torque = arm[:, 0] * p.directions[:, 1] - arm[:, 1] * p.directions[:, 0]
    np.testing.assert_allclose(p.wrench_matrix[2, 1:], torque, rtol=0, atol=1e-15)
    # a translation pair (thrusters 0 and 5 both push +y from ±r) now turns the platform:
    # α = (c × F) / I with F = 2 f ŷ, i.e. −c_x 2 f / I, from rest
    x = fly(plant_of({"com_offset": c.tolist()}), 0.1, on=(0, 5))
    alpha = -(c[0] * 20.0) / p.inertia
    assert x[5] == pytest.approx(alpha * 0.1, rel=1e-3)


@pytest.mark.parametrize("theta", [0.0, 0.7])
@pytest.mark.parametrize("slope", [(1e-3, 0.0), (-4e-4, 7e-4)])
def test_a_uniform_slope_pushes_at_the_centre_of_mass(theta, slope):
    """The weight acts at the centre of mass: on a uniform slope the pads' forces have no
    torque about it, and about the geometric centre the torque is r_c × F with
    F = −m g ∇h (|F| = m g sin α) and r_c = R(θ) c."""
    c = np.array([0.05, -0.03])
    p = platform(com_offset=c.tolist())
    floor = slope_floor(*slope)
    w = p.mass * STANDARD_GRAVITY
    loads = p.pad_loads(w)
    x = np.array([0.4, 1.2, theta, 0, 0, 0, 0])
    fx, fy, tz = contact_wrench(p.com_state(x), contact_points(p, "pads"), loads, floor)
    f_exact = -w * np.array(slope)
    np.testing.assert_allclose([fx, fy], f_exact, rtol=1e-9, atol=1e-12 * w)
    assert abs(tz) < 1e-12 * w
    cs, sn = math.cos(theta), math.sin(theta)
    rc = np.array([cs * c[0] - sn * c[1], sn * c[0] + cs * c[1]])
    _, _, tz_centre = contact_wrench(x, p.pad_positions(), loads, floor)
    assert tz_centre == pytest.approx(rc[0] * f_exact[1] - rc[1] * f_exact[0], rel=1e-9,
                                      abs=1e-12 * w)
    # equal thirds of the weight at offset pads would turn it by −r_c × F (wrong statics)
    _, _, tz_thirds = contact_wrench(p.com_state(x), contact_points(p, "pads"),
                                     np.full(3, w / 3), floor)
    assert tz_thirds == pytest.approx(-(rc[0] * f_exact[1] - rc[1] * f_exact[0]), rel=1e-9,
                                      abs=1e-12 * w)
    # so the plant slides without turning, the centre of mass at −g ∇h
    pl = plant_of({"com_offset": c.tolist()}, x, floor)
    end = fly(pl, 10.0)
    assert abs(end[5]) < 1e-12 and abs(end[2] - theta) < 1e-12
    np.testing.assert_allclose(end[3:5], -STANDARD_GRAVITY * np.array(slope) * 10.0, rtol=1e-9,
                               atol=1e-13)
    np.testing.assert_allclose(end[:2] - x[:2], -STANDARD_GRAVITY * np.array(slope) * 50.0,
                               rtol=1e-9, atol=1e-12)


def test_the_truth_state_is_the_geometric_centres():
    c = [0.05, 0.02]
    p = platform(com_offset=c)
    com0 = np.array([0.3, -0.2, 0.4, 0.0, 0.0, 0.5, 0.0])  # spinning about a still CoM
    x0 = p.centre_state(com0)
    assert math.hypot(*x0[3:5]) == pytest.approx(0.5 * math.hypot(*c), rel=1e-12)
    pl = plant_of({"com_offset": c}, x0)
    check_node(pl)
    end = fly(pl, 2.0)
    # the centre of mass stays put, and the geometric centre (the truth) circles it
    com = pl.platform.com_state(end)
    np.testing.assert_allclose(com[:2], com0[:2], atol=1e-12)
    np.testing.assert_allclose(com[3:5], 0.0, atol=1e-12)
    assert end[2] == pytest.approx(0.4 + 0.5 * 2.0, abs=1e-12)
    assert math.hypot(*(end[:2] - com[:2])) == pytest.approx(math.hypot(*c), abs=1e-12)


def test_a_centre_of_mass_outside_the_pads_is_refused():
    with pytest.raises(ConfigError, match="plant.com_offset"):
        build_config({"plant": {"com_offset": [0.2, 0.0]}})


# ---- the kernel's full path against its numpy reference --------------------------------


def test_the_kernels_full_path_matches_the_reference():
    g = np.linspace(-4.5, 4.5, 65)
    xx, yy = np.meshgrid(g, g[::-1])
    floor = FloorMap.from_array(5e-4 * (np.cos(1.1 * xx) + np.sin(0.7 * yy + 0.3 * xx)) + 1e-3,
                                9.0)
    p = platform(com_offset=[0.03, -0.04])
    rng = np.random.default_rng(5)
    u = np.zeros((800, 9))
    u[:, 0] = rng.uniform(-2, 2, 800)
    u[:, 1:] = 10.0 * (rng.random((800, 8)) < 0.3)
    x0 = np.array([0.4, -0.2, 3.1, 0.05, 0.02, 0.3, 61.0])
    extra = np.array([0.03, 0.2, -0.1, 0.01, 0.5, 0.02])
    for contact in ("pads", "single"):
        pads = contact_points(p, contact)
        loads = contact_loads(p, contact, p.mass)
        m_ref, m_got = np.array([0.2]), np.array([0.2])
        ref = advance_reference(x0, u, 0.001, p, floor, pads, 1e-3, 2e-3, loads, extra, m_ref)
        got, _ = advance(x0, u, 0.001, p.mass, p.inertia, p.wheel_inertia, p.wrench_matrix,
                         p.wheel_torque_limit, p.wheel_speed_limit, 1e-3, 2e-3, pads,
                         *floor.kernel_args(), loads, extra, m_got)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11)
        assert m_got[0] == pytest.approx(m_ref[0], abs=1e-12)


def test_the_full_path_with_nothing_on_is_the_fast_path():
    p = platform()
    rng = np.random.default_rng(1)
    u = np.zeros((300, 9))
    u[:, 0] = rng.uniform(-2, 2, 300)
    u[:, 1:] = 10.0 * (rng.random((300, 8)) < 0.3)
    x0 = np.array([0.4, -0.2, 0.1, 0.05, 0.02, 0.3, 1.0])
    args = (0.001, p.mass, p.inertia, p.wheel_inertia, p.wrench_matrix, p.wheel_torque_limit,
            p.wheel_speed_limit, 0.0, 0.0, contact_points(p, "pads"), *FLAT.kernel_args())
    fast, _ = advance(x0, u, *args)
    full, _ = advance(x0, u, *args, contact_loads(p, "pads", p.mass), np.zeros(6), np.zeros(1))
    assert fast.tolist() == full.tolist()


# ---- air bearings ------------------------------------------------------------------------


def test_the_bearings_constant_force_is_body_fixed():
    theta = 0.6
    pl = plant_of({"air_bearing": {"force": [0.3, -0.1]}}, [0, 0, theta, 0, 0, 0, 0])
    end = fly(pl, 4.0)
    cs, sn = math.cos(theta), math.sin(theta)
    acc = np.array([cs * 0.3 + sn * 0.1, sn * 0.3 - cs * 0.1]) / pl.platform.mass
    np.testing.assert_allclose(end[3:5], acc * 4.0, rtol=1e-12)
    np.testing.assert_allclose(end[:2], acc * 8.0, rtol=1e-12)
    assert end[2] == theta


def test_the_bearings_constant_torque_and_viscous_terms():
    p = platform()
    end = fly(plant_of({"air_bearing": {"torque": 0.02}}), 3.0)
    assert end[5] == pytest.approx(0.02 / p.inertia * 3.0, rel=1e-12)
    c, cw = 2.0, 0.3
    x0 = [0, 0, 0, 0.1, -0.05, 0.2, 0]
    end = fly(plant_of({"air_bearing": {"damping": c, "angular_damping": cw}}, x0), 20.0)
    decay = math.exp(-c / p.mass * 20.0)
    np.testing.assert_allclose(end[3:5], np.array(x0[3:5]) * decay, rtol=1e-10)
    np.testing.assert_allclose(end[:2], np.array(x0[3:5]) * p.mass / c * (1 - decay),
                               rtol=1e-10)
    assert end[5] == pytest.approx(0.2 * math.exp(-cw / p.inertia * 20.0), rel=1e-10)


# ---- the wheel motor ---------------------------------------------------------------------


@pytest.mark.parametrize("command", [0.5, -5.0])  # within the limit; past it (1.44 N m)
def test_the_wheel_motors_step_response_is_the_lag(command):
    t_m = 0.05
    pl = plant_of({"wheel_motor_time_constant": t_m})
    p = pl.platform
    tau = float(np.clip(command, -p.wheel_torque_limit, p.wheel_torque_limit))
    seen = []
    fly(pl, 1.0, torque=command, every=lambda t, q: seen.append(
        (t, q._motor[0], q.x[6], q.x[5])))
    for t, motor, wheel, body in seen:
        lag = 1.0 - math.exp(-t / t_m)
        assert motor == pytest.approx(tau * lag, rel=1e-9)
        speed = tau / p.wheel_inertia * (t - t_m * lag)
        assert wheel == pytest.approx(speed, rel=1e-9)
        assert body == pytest.approx(-p.wheel_inertia / p.inertia * speed, rel=1e-9)


# ---- the gas supply ----------------------------------------------------------------------


def tank(**kw) -> dict:
    return {"enabled": True, "volume": 0.1, **kw}


def _c(isp=60.0) -> float:
    return isp * STANDARD_GRAVITY


@pytest.mark.parametrize("law", ["isothermal", "adiabatic"])
def test_blow_down_follows_the_tank_law(law):
    """Below the regulator's pressure the thrust is F p / p_reg, so ṁ = −a m^k with
    a = F p_fill / (p_reg c m_fill^k): m = m0 e^(−a t) (k = 1), or m^(1−γ) linear in t."""
    cfg = tank(law=law, fill_pressure=6.0e5)  # below the 8 bar regulator from the start
    pl = plant_of({"gas": cfg, "stuck_open_thrusters": [0]})
    gas = pl.gas
    k = 1.0 if law == "isothermal" else 1.4
    a = 10.0 * 6.0e5 / (8.0e5 * _c() * gas.fill_mass**k)
    m0 = gas.fill_mass
    got = []
    fly(pl, 30.0, every=lambda t, q: got.append((t, q.gas.pressure, q.gas.mass)))
    for t, pressure, mass in got:
        m = m0 * math.exp(-a * t) if k == 1.0 else (m0 ** (1 - k) + (k - 1) * a * t) ** (
            1 / (1 - k))
        assert mass == pytest.approx(m, rel=1e-6)
        assert pressure == pytest.approx(6.0e5 * (m / m0) ** k, rel=1e-6)
    assert got[-1][1] < 0.7 * 6.0e5  # it did blow down
    # the thrust fell with the tank, and the impulse is Isp g0 times the gas used
    assert pl.stats.impulse_Ns == pytest.approx(_c() * gas.used_kg, rel=1e-9)
    assert pl.stats.gas_used_kg == gas.used_kg
    assert pl.stats.impulse_Ns < 10.0 * 30.0


def test_the_regulator_holds_then_the_tank_blows_down():
    pl = plant_of({"gas": tank(fill_pressure=1.0e6), "stuck_open_thrusters": [0]})
    gas = pl.gas
    m0, m_reg = gas.fill_mass, gas.mass_at(8.0e5)
    rate = 10.0 / _c()
    t_star = (m0 - m_reg) / rate
    a = 10.0 * 1.0e6 / (8.0e5 * _c() * m0)
    got = []
    fly(pl, 60.0, every=lambda t, q: got.append((t, q.gas.mass)))
    assert 5.0 < t_star < 50.0
    for t, mass in got:
        m = m0 - rate * t if t <= t_star else m_reg * math.exp(-a * (t - t_star))
        assert mass == pytest.approx(m, rel=1e-6)
    assert got[-1][0] > t_star + 20.0
    assert any(e["event"].startswith("gas tank below the regulator") for e in pl.events)


@pytest.mark.parametrize("n", range(1, 9))
def test_the_regulators_droop_follows_its_curve(n):
    """n valves open: each gives its nominal thrust × (1 − droop (n − 1))."""
    droop = 0.03
    pl = plant_of({"gas": {"enabled": True, "droop": droop}})
    fly(pl, 1.0, on=range(n))
    fraction = 1.0 - droop * (n - 1)
    assert fraction == pytest.approx(pl.gas.regulated_fraction(n))
    assert pl.stats.impulse_Ns == pytest.approx(10.0 * n * fraction * 1.0, rel=1e-12)
    assert pl.stats.gas_used_kg == pytest.approx(pl.stats.impulse_Ns / _c(), rel=1e-12)


def test_two_pushing_valves_accelerate_at_the_drooped_thrust():
    pl = plant_of({"gas": {"enabled": True, "droop": 0.05}})
    end = fly(pl, 1.0, on=(0, 5))  # both +y, no torque
    m = pl.platform.mass
    assert end[4] == pytest.approx(2 * 10.0 * 0.95 / m, rel=1e-4)  # m falls by 0.03 %


def test_mass_and_inertia_follow_the_gas():
    # the rocket equation: v = c ln(M0 / M) for a push of constant thrust
    pl = plant_of({"gas": tank(volume=0.02)})
    end = fly(pl, 20.0, on=(0, 5))  # the droop only scales the thrust: c ln(M0/M) holds
    m0 = pl.platform.mass
    assert end[4] == pytest.approx(_c() * math.log(m0 / (m0 - pl.gas.used_kg)), rel=2e-4)
    # a pure torque (thrusters 0 and 4) on an inertia that falls by r_g² ṁ t
    r_g = 0.3
    pl = plant_of({"gas": tank(volume=0.02, gyration_radius=r_g, droop=0.0)})
    end = fly(pl, 20.0, on=(0, 4))
    i0, torque = pl.platform.inertia, 2 * 0.35 * 10.0
    mdot = 20.0 / _c()
    omega = torque / (r_g**2 * mdot) * math.log(i0 / (i0 - r_g**2 * mdot * 20.0))
    assert end[5] == pytest.approx(omega, rel=2e-4)
    assert end[5] > torque / i0 * 20.0 * (1 + 1e-5)  # faster than at a fixed inertia


@pytest.mark.parametrize("law", ["isothermal", "adiabatic"])
def test_running_out_of_gas_is_an_event_and_ends_the_thrust(law):
    pl = plant_of({"gas": tank(volume=0.002, fill_pressure=1.0e6, law=law)})
    gas = pl.gas
    speeds = []
    fly(pl, 20.0, on=(0, 5), every=lambda t, q: speeds.append(q.x[4]))
    events = [e["event"] for e in pl.events]
    assert any(e.startswith("gas tank below the regulator") for e in events)
    assert any(e.startswith("out of gas") for e in events)
    assert gas.empty and gas.mass == gas.empty_mass
    assert gas.used_kg == pytest.approx(gas.usable_kg, rel=1e-12)
    assert speeds[-1] == speeds[-2]  # no thrust once empty
    assert pl.stats.impulse_Ns == pytest.approx(_c() * gas.usable_kg, rel=1e-9)


@pytest.mark.parametrize("law", ["isothermal", "adiabatic"])
@pytest.mark.parametrize("fill", [2.0e7, 8.05e5, 5.0e5])  # regulated; crossing; blowing down
def test_a_run_of_steps_draws_what_its_steps_draw(law, fill):
    one, many = (GasSupply(volume=0.01, fill_pressure=fill, law=law) for _ in range(2))
    steps = np.array([one.step(30.0, 3, 0.001) for _ in range(100)])
    got = many.draw(30.0, 3, 0.001, 100)
    np.testing.assert_allclose(got, steps, rtol=1e-12)
    assert many.mass == pytest.approx(one.mass, rel=1e-13)
    assert steps[0] <= 1.0 - 0.02 * 2 + 1e-15


def test_an_ideal_supply_counts_the_gas_of_the_impulse():
    pl = plant_of({})
    assert not pl.gas.enabled
    fly(pl, 2.0, on=(0, 5))
    assert pl.stats.gas_used_kg == pl.stats.impulse_Ns / (60.0 * STANDARD_GRAVITY)
    default = GasSupply()
    m_fill = 2.0e7 * 0.018 / (296.8 * 293.15)
    assert default.usable_kg == pytest.approx(m_fill * (1 - 1.0e5 / 2.0e7), rel=1e-12)
    assert pl.stats.gas_usable_kg == default.usable_kg


def test_a_tank_heavier_than_the_plant_is_refused():
    with pytest.raises(ConfigError, match="plant.gas"):
        build_config({"plant": {"gas": {"enabled": True, "volume": 1.0}}})
    with pytest.raises(ConfigError, match="plant.gas.droop"):
        build_config({"plant": {"gas": {"enabled": True, "droop": 0.2}}})


# ---- motion capture ----------------------------------------------------------------------


def quiet_mocap(**sensors) -> MotionCapture:
    cfg = build_config({"sensors": {"sigma_position": 0.0, "sigma_velocity": 0.0,
                                    "sigma_angle_deg": 0.0, "sigma_angular_velocity": 0.0,
                                    **sensors}})
    return MotionCapture(cfg.sensors, sensor_rngs(0)[0])


def test_the_motion_capture_sees_its_marker_in_its_own_frame():
    phi, off, marker = 30.0, np.array([0.2, -0.1]), np.array([0.05, 0.02])
    cam = quiet_mocap(marker_offset=marker.tolist(), frame_rotation_deg=phi,
                      frame_offset=off.tolist())
    x = np.array([1.0, 2.0, 0.4, 0.1, -0.2, 0.3, 5.0])
    m = cam.measure(PlatformState(0, x))
    c, s = math.cos(0.4), math.sin(0.4)
    r = np.array([c * marker[0] - s * marker[1], s * marker[0] + c * marker[1]])
    p_floor = x[:2] + r
    v_floor = x[3:5] + 0.3 * np.array([-r[1], r[0]])
    f = math.radians(phi)
    rot = np.array([[math.cos(f), -math.sin(f)], [math.sin(f), math.cos(f)]])
    np.testing.assert_allclose(m.position, rot @ p_floor + off, atol=1e-15)
    np.testing.assert_allclose(m.velocity, rot @ v_floor, atol=1e-15)
    assert m.theta == pytest.approx(0.4 + f, abs=1e-15)
    assert m.angular_velocity == 0.3


def test_a_centred_marker_in_the_floors_frame_sees_the_truth():
    x = np.array([1.0, 2.0, 0.4, 0.1, -0.2, 0.3, 5.0])
    m = quiet_mocap().measure(PlatformState(0, x))
    assert m.position.tolist() == [1.0, 2.0] and m.velocity.tolist() == [0.1, -0.2]


# ---- metrics -----------------------------------------------------------------------------


def test_gas_metrics_of_a_run_and_of_its_log(tmp_path):
    from flatfloor.io.report import run_from_log

    cfg = build_config({"plant": {
        "com_offset": [0.01, -0.01], "wheel_motor_time_constant": 0.02,
        "air_bearing": {"force": [0.01, 0.0], "damping": 0.1},
        "gas": {"enabled": True}}, "scenario": {"line_duration": 20.0, "hold": 0.0}})
    run = flatfloor.run("line", cfg)
    m = run.metrics
    assert m["gas_used_kg"] == pytest.approx(m["impulse_Ns"] / _c(), rel=1e-9)
    usable = GasSupply().usable_kg
    assert m["endurance_s"] == pytest.approx(usable * m["duration_s"] / m["gas_used_kg"])
    run.save(tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "metrics.json").read_text())
    rebuilt = run_from_log(tmp_path / "out" / "log.mcap").metrics
    for key in ("gas_used_kg", "endurance_s", "impulse_Ns"):
        assert rebuilt[key] == saved[key]
