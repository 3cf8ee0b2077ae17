"""The metrics of the hardware comparison: the paper's e_|x,y|, the least-thrust LP and its
integral (``impulse_lower_bound_Ns``), the floor's wrench it uses (against the plant), and the
impulse ratio on real runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linprog

import flatfloor
from flatfloor.analysis.effort import (
    EffortModel,
    FloorLoad,
    ImpulseBound,
    _least_thrust_by_pairs,
    least_thrust,
)
from flatfloor.analysis.metrics import MetricsAccumulator
from flatfloor.analysis.result import SimResult
from flatfloor.config import FloorConfig, load_config
from flatfloor.messages.types import PlatformState
from flatfloor.model.platform import ESA_LAYOUT
from flatfloor.sim.floor import FloorMap, load_floor
from flatfloor.sim.plant import Plant

G = 9.80665
ESA_DIRS = np.array([d for _, d in ESA_LAYOUT], dtype=float)
TEN = np.full(8, 10.0)


def test_least_thrust_hand_cases_on_the_esa_layout():
    """The ESA thrusters push along ±x and ±y of the body: the least thrust for a force F
    is |F_x| + |F_y| (the wheel takes the torque), up to two thrusters' 20 N per direction."""
    demand = np.array([[3.0, 0.0], [0.0, -2.5], [1.5, -2.0], [0.0, 0.0], [30.0, 0.0]])
    got = least_thrust(ESA_DIRS, TEN, demand)
    assert got == pytest.approx([3.0, 2.5, 3.5, 0.0, 20.0], abs=1e-7)
    # a failed thruster: the other +x one alone is limited to 10 N
    forces = TEN.copy()
    forces[3] = 0.0  # thruster 3 pushes +x
    assert least_thrust(ESA_DIRS, forces, [[15.0, 0.0]])[0] == pytest.approx(10.0, abs=1e-7)


def test_least_thrust_is_each_samples_own_lp():
    """The block LP of many samples gives each sample the optimum of its own linprog."""
    rng = np.random.default_rng(5)
    a = np.radians(rng.uniform(-3, 3, 8))  # misaligned thrusters, as a plant has them
    dirs = np.column_stack((np.cos(a) * ESA_DIRS[:, 0] - np.sin(a) * ESA_DIRS[:, 1],
                            np.sin(a) * ESA_DIRS[:, 0] + np.cos(a) * ESA_DIRS[:, 1]))
    forces = rng.uniform(8, 11, 8)
    demand = rng.normal(0, 6, (200, 2))
    got = least_thrust(dirs, forces, demand)
    by_pairs, solved = _least_thrust_by_pairs(dirs, forces, demand)
    # most rows by a certified pair of thrusters, the rest (beyond a pair's thrust) by HiGHS
    assert 0.5 < solved.mean() < 1.0
    assert np.array_equal(got[solved], by_pairs[solved])
    for d, g in zip(demand, got, strict=True):
        one = linprog(np.ones(8), A_eq=dirs.T, b_eq=d, bounds=list(zip(np.zeros(8), forces,
                                                                        strict=True)),
                      method="highs")
        assert one.status == 0
        assert g == pytest.approx(one.fun, rel=1e-7, abs=1e-7)


def _model(floor: FloorMap | None = None, **plant: object) -> EffortModel:
    cfg = load_config(overrides=[f"plant.{k}={v}" for k, v in plant.items()])
    return EffortModel.from_config(cfg, floor if floor is not None else FloorMap.flat_floor())


def _ramp(a: float, theta: float, n: int = 101, h: float = 0.1):
    """Samples of a pure x acceleration ``a`` [m/s²] at heading ``theta``, truth = plan."""
    t = np.arange(n) * h
    x = np.zeros((n, 7))
    x[:, 0] = 0.5 * a * t * t
    x[:, 2] = theta
    x[:, 3] = a * t
    return t, x


@pytest.mark.parametrize("theta", [0.0, math.pi / 4, 2.0])
def test_a_pure_x_acceleration_needs_m_a_in_the_body_frame(theta):
    """World force m a along x is (m a cos θ, −m a sin θ) in the body: |cos θ| + |sin θ|
    times m a for the ESA thrusters, over the run's length."""
    model = _model()
    t, x = _ramp(0.01, theta)
    bound = ImpulseBound(model, 4096)
    bound.add(t, x, x)
    want = model.mass * 0.01 * (abs(math.cos(theta)) + abs(math.sin(theta))) * t[-1]
    assert bound.value() == pytest.approx(want, rel=1e-9)


def test_holding_still_on_a_uniform_slope_needs_the_weight_times_the_slope():
    """At rest on the plane h = s x, the three pads' forces −N_k s add up to −m g s (the
    loads share the weight), and holding the plan needs m g s of thrust all the while."""
    s = 2e-4
    xs = np.linspace(-4.5, 4.5, 65)
    floor = FloorMap.from_array(np.tile(s * xs, (65, 1)), 9.0)
    for plant in ({}, {"com_offset": "[0.03, -0.02]"}):
        model = _model(floor, **plant)
        assert model.loads.sum() == pytest.approx(model.mass * G, rel=1e-12)
        t, x = _ramp(0.0, 0.3)
        x[:, :2] = (0.4, 1.2)
        wrench = model.floor_wrench(x)
        assert wrench[:, 0] == pytest.approx(-model.mass * G * s, rel=1e-9)
        assert wrench[:, 1] == pytest.approx(0.0, abs=1e-9)
        # the pads' forces are parallel: about the centre of mass their torque is zero
        assert wrench[:, 2] == pytest.approx(0.0, abs=1e-9)
        bound = ImpulseBound(model, 4096)
        bound.add(t, x, x)
        c, sn = math.cos(0.3), math.sin(0.3)
        want = model.mass * G * s * (abs(c) + abs(sn)) * t[-1]
        assert bound.value() == pytest.approx(want, rel=1e-7)


def test_the_bearings_residual_force_counts_against_the_plan():
    model = _model(**{"air_bearing.force": "[0.5, 0.0]", "air_bearing.damping": 2.0})
    t, x = _ramp(0.0, 0.0)
    x[:, 3] = 0.1  # moving at 0.1 m/s along x: a drag of 0.2 N against 0.5 N of push
    bound = ImpulseBound(model, 4096)
    bound.add(t, x, x)
    assert bound.value() == pytest.approx((0.5 - 0.2) * t[-1], rel=1e-7)


def test_the_bound_does_not_depend_on_how_the_samples_arrive():
    """Fed in blocks of any size (chunk boundaries inside blocks, blocks inside chunks), or
    at once: the same bits, as a run and its log's rebuild must agree."""
    floor = load_floor(FloorConfig(map="default"))
    model = EffortModel.from_config(load_config(), floor)
    rng = np.random.default_rng(2)
    n = 230
    t = np.arange(n) * 0.1
    ref = np.zeros((n, 7))
    ref[:, 0] = 0.3 * np.sin(t / 5)
    ref[:, 1] = 1.5 + 0.2 * np.cos(t / 7)
    ref[:, 3] = 0.3 / 5 * np.cos(t / 5)
    ref[:, 4] = -0.2 / 7 * np.sin(t / 7)
    x = ref + rng.normal(0, 0.01, ref.shape)
    ref[:3] = np.nan  # no reference yet at the start
    whole = ImpulseBound(model, 64)
    whole.add(t, x, ref)
    parts = ImpulseBound(model, 64)
    cut = np.sort(rng.choice(np.arange(1, n), 9, replace=False))
    for a, b in zip(np.r_[0, cut], np.r_[cut, n], strict=True):
        parts.add(t[a:b], x[a:b], ref[a:b])
    assert parts.value() == whole.value() > 0.0


def test_e_xy_paper_is_the_hypotenuse_of_the_axis_means():
    n = 50
    t = np.arange(n) * 0.1
    x = np.zeros((n, 7))
    ref = np.zeros((n, 7))
    x[:, 0] = np.where(np.arange(n) % 2, 0.03, -0.01)  # |e_x| mean 0.02
    x[:, 1] = np.where(np.arange(n) % 3, 0.0, 0.06)
    r = SimResult(t, x, ref, np.full_like(x, np.nan), x, np.zeros((n, 9)))
    acc = MetricsAccumulator()
    acc.add(r)
    e = acc.errors()
    assert e["e_xy_paper_m"] == pytest.approx(math.hypot(e["e_x_m"], e["e_y_m"]), rel=1e-15)
    assert e["e_xy_paper_m"] < e["e_xy_m"]  # the mean of the norm is the larger


@pytest.fixture(scope="module")
def rough_floor():
    return load_floor(FloorConfig(map="default", roughness={
        "rms": 1e-4, "correlation_length": 0.1, "seed": 4}))


@pytest.mark.parametrize("com", [None, "[0.02, -0.01]"])
def test_the_floor_wrench_is_the_plants(rough_floor, com):
    """One millisecond from rest, the plant's centre of mass gains F/m · dt and its heading
    rate T/I · dt, with F and T the floor's wrench :class:`EffortModel` computes."""
    over = ["floor.map=default",
            "floor.roughness={rms: 1.0e-4, correlation_length: 0.1, seed: 4}",
            "scenario.initial_state=[0.3, 1.1, 0.7, 0, 0, 0, 0]"]
    if com is not None:
        over.append(f"plant.com_offset={com}")
    cfg = load_config(overrides=over)
    model = EffortModel.from_config(cfg, rough_floor)
    x0 = np.array(cfg.scenario.initial_state)
    want = model.floor_wrench(x0[None, :])[0]
    plant = Plant.from_config(cfg, rough_floor, 1_000_000)
    plant.reset(0)
    out = plant.step(0, {})["state"]
    assert isinstance(out, PlatformState)
    p = cfg.plant.to_platform()
    com_v = p.com_state(out.x)[3:6]
    dt = 0.001
    assert com_v[0] * p.mass / dt == pytest.approx(want[0], rel=1e-3)
    assert com_v[1] * p.mass / dt == pytest.approx(want[1], rel=1e-3)
    assert com_v[2] * p.inertia / dt == pytest.approx(want[2], rel=1e-3)


def test_roughness_torque_is_that_of_three_independent_pads():
    """On roughness of RMS σ and correlation ℓ each pad's slope has RMS √2 σ/ℓ per axis, and
    pads 0.43 m apart (≫ ℓ) are independent: the torque's RMS is √3 · r · (m g/3) · √2 σ/ℓ
    (0.44 N m for 0.1 mm at 0.1 m, the scale that fills the wheel's 2.95 N m s in seconds)."""
    rng = np.random.default_rng(0)
    torques = []
    for seed in range(6):
        floor = load_floor(FloorConfig(map="flat", size=5.0, roughness={
            "rms": 1e-4, "correlation_length": 0.1, "seed": seed}))
        model = EffortModel.from_config(load_config(), floor)
        x = np.zeros((400, 7))
        x[:, :2] = rng.uniform(-1.8, 1.8, (400, 2))
        x[:, 2] = rng.uniform(-math.pi, math.pi, 400)
        torques.append(model.floor_wrench(x)[:, 2])
    p = load_config().plant
    want = math.sqrt(3) * p.pad_radius * p.mass * G / 3 * math.sqrt(2) * 1e-4 / 0.1
    got = math.sqrt(np.mean(np.concatenate(torques) ** 2))
    assert got == pytest.approx(want, rel=0.05)
    assert 0.3 < got < 0.5


@pytest.fixture(scope="module")
def default_runs():
    cfg = load_config(overrides=["floor.map=default"])
    return {sc: flatfloor.run(sc, cfg) for sc in ("line", "semicircle")}


@pytest.mark.parametrize("scenario", ["line", "semicircle"])
def test_impulse_ratio_is_at_least_one_on_real_runs(default_runs, scenario):
    """A run that follows its plan cannot spend less than the least thrust the plan needs."""
    m = default_runs[scenario].metrics
    assert m["impulse_lower_bound_Ns"] > 0.0
    assert m["impulse_ratio"] == pytest.approx(m["impulse_Ns"] / m["impulse_lower_bound_Ns"])
    assert m["impulse_ratio"] >= 1.0


def test_free_motion_has_no_bound():
    m = flatfloor.run("coast", load_config(overrides=["scenario.duration=2.0"])).metrics
    assert m["impulse_lower_bound_Ns"] is None and m["impulse_ratio"] is None


def test_floor_load_series_of_a_run(default_runs):
    run = default_runs["line"]
    ts = run.timeseries
    cfg = load_config(overrides=["floor.map=default"])
    x = np.column_stack([ts[k] for k in ("x", "y", "theta", "vx", "vy", "omega",
                                         "wheel_speed")])
    load = FloorLoad.of_run(EffortModel.from_config(cfg), ts["t"], x)
    assert load.momentum_limit == pytest.approx(0.047 * 62.83185307179586)
    assert load.momentum == pytest.approx(0.047 * x[:, 6])
    f = np.hypot(load.force[:, 0], load.force[:, 1])
    assert 0.1 < np.mean(f) < 5.0  # m g × a slope of 1e-4 … 2e-3
    half = load.every(2)
    assert len(half.t) == (len(load.t) + 1) // 2


def test_the_floor_wheel_figure_draws_the_limit_and_the_spans_at_it():
    import matplotlib

    matplotlib.use("Agg")
    from flatfloor.analysis.figures import plot_floor_wheel

    t = np.arange(300) * 0.1
    momentum = np.clip(0.2 * t, -2.95, 2.95)  # reaches the limit at t = 14.75 s
    load = FloorLoad(t, np.column_stack((np.sin(t), np.cos(t))), 0.3 * np.sin(t), momentum,
                     2.95)
    fig = plot_floor_wheel(load)
    ax_f, ax_t, ax_h = fig.axes
    limits = sorted(float(line.get_ydata()[0]) for line in ax_h.get_lines()[1:])
    assert limits == pytest.approx([-2.95, 2.95])
    assert len(ax_h.collections) == 1  # the shaded span at the limit
    assert ax_h.get_ylim() == pytest.approx((-1.15 * 2.95, 1.15 * 2.95))
    assert np.allclose(ax_t.get_lines()[0].get_ydata(), load.torque)


def test_a_run_and_its_log_have_the_floor_and_wheel_section(tmp_path):
    from flatfloor.cli import main

    over = ["--set", "scenario.line_duration=10", "--set", "scenario.hold=0",
            "--set", "floor.roughness={rms: 1.0e-4, correlation_length: 0.1}"]
    out = tmp_path / "run"
    assert main(["run", "line", "--floor", "default", "--quiet", "--figures", "--out", str(out),
                 *over]) == 0
    assert (out / "figures" / "floor_wheel.png").is_file()
    page = (out / "report.html").read_text()
    assert "Floor and wheel" in page and "wheel momentum limit" in page
    rep = tmp_path / "rep"
    assert main(["report", str(out / "log.mcap"), "--out", str(rep), "--quiet"]) == 0
    assert (rep / "figures" / "floor_wheel.png").is_file()
    assert "Floor and wheel" in (rep / "report.html").read_text()


def test_rows_before_the_first_pose_of_a_recording_are_not_counted():
    m = 40
    t = np.arange(m) * 0.1
    ref = np.zeros((m, 7))
    ref[:, 0] = t * 0.01
    x = ref.copy()
    x[:, 0] += 0.02  # 2 cm behind the plan in x, everywhere it is seen
    x[:5] = np.nan  # the reference starts before the motion capture's first sample
    acc = MetricsAccumulator()
    acc.add(SimResult(t, x, ref, np.full((m, 7), np.nan), x, np.zeros((m, 9))))
    errors = acc.errors()
    assert errors["e_x_m"] == pytest.approx(0.02) and errors["e_y_m"] == 0.0
