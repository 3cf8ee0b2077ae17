"""The sysid scenario: a plan whose inputs are the identification's excitation."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from flatfloor.config import load_config
from flatfloor.errors import ConfigError
from flatfloor.model.dynamics import xdot
from flatfloor.scenarios import registry
from flatfloor.scenarios.sysid import Plan, plan_for


@pytest.fixture(scope="module", params=[None, 60.0], ids=["300s", "60s"])
def plan(request: pytest.FixtureRequest) -> tuple[Plan, object]:
    ov = [] if request.param is None else [f"scenario.duration={request.param}"]
    cfg = load_config(overrides=ov)
    return plan_for(cfg), cfg


def _open(plan: Plan) -> np.ndarray:
    """Which valves each tick plans open at full force, shape (ticks, n)."""
    forces = np.asarray(load_config().platform.to_platform().forces)
    return np.isclose(plan.tick_inputs[:, 1:], forces)


def test_registered_and_lasts_its_duration(plan: tuple[Plan, object]) -> None:
    pl, cfg = plan
    sc = registry.get("sysid")
    assert sc.tracking
    expected = cfg.scenario.duration or 300.0
    assert pl.trajectory.duration == pytest.approx(expected)
    assert sc.duration(cfg) == pytest.approx(expected)


def test_stays_inside_the_floor_and_rests_at_both_ends(plan: tuple[Plan, object]) -> None:
    pl, cfg = plan
    tr = pl.trajectory
    half = np.array(cfg.floor.area) / 2 - cfg.platform.radius
    xs = tr.state(np.linspace(0, tr.tf, 6001))
    assert np.all(np.abs(xs[:, 0]) < half[0]) and np.all(np.abs(xs[:, 1]) < half[1])
    assert np.allclose(tr.x[0, 3:], 0.0) and np.allclose(tr.u[0], 0.0)
    assert np.max(np.abs(tr.x[-1, 3:6])) < 2e-2


def test_single_pulses_of_two_lengths_per_thruster(plan: tuple[Plan, object]) -> None:
    pl, _ = plan
    on = _open(pl)
    single = on.sum(axis=1) == 1
    for i in range(on.shape[1]):
        alone = (on[:, i] & single).astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate(([0], alone, [0]))))
        pulses = zip(edges[::2], edges[1::2], strict=True)
        lengths = {round(float(b - a) * pl.period_s, 3) for a, b in pulses}
        assert len(lengths) >= 2, (i, lengths)


def test_two_three_four_valves_together(plan: tuple[Plan, object]) -> None:
    pl, _ = plan
    n_open = _open(pl).sum(axis=1)
    for k in (2, 3, 4):
        assert np.count_nonzero(n_open == k) > 0, k


def test_wheel_steps_both_signs_within_the_limit(plan: tuple[Plan, object]) -> None:
    pl, cfg = plan
    p = cfg.platform.to_platform()
    tau = pl.tick_inputs[:, 0]
    half = 0.5 * p.wheel_torque_limit
    assert np.any(np.isclose(tau, half)) and np.any(np.isclose(tau, -half))
    assert np.max(np.abs(pl.trajectory.x[:, 6])) < 0.7 * p.wheel_speed_limit


def test_spins_to_the_designed_rate(plan: tuple[Plan, object]) -> None:
    pl, _ = plan
    rate = np.abs(pl.trajectory.x[:, 5])
    assert rate.max() >= 0.4


def test_the_plan_is_the_model(plan: tuple[Plan, object]) -> None:
    """dx is the dynamics at the knots, and the model integrated over each knot interval
    with the plan's own input (linear between the knots) reaches the next knot's state."""
    pl, cfg = plan
    p = cfg.platform.to_platform()
    tr = pl.trajectory
    again = type(tr).from_knots(tr.t, tr.x, tr.u, p)
    assert np.allclose(again.dx, tr.dx, rtol=0, atol=1e-12)
    for k in range(0, tr.n_knots - 1, 5):
        x, dt = tr.x[k].copy(), (tr.t[k + 1] - tr.t[k]) / 10
        for i in range(10):
            u0 = tr.u[k] + (tr.u[k + 1] - tr.u[k]) * i / 10
            u1 = tr.u[k] + (tr.u[k + 1] - tr.u[k]) * (i + 1) / 10
            um = (u0 + u1) / 2
            k1 = xdot(x, u0, p)
            k2 = xdot(x + dt / 2 * k1, um, p)
            k3 = xdot(x + dt / 2 * k2, um, p)
            k4 = xdot(x + dt * k3, u1, p)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        assert np.allclose(x, tr.x[k + 1], rtol=0, atol=1e-7), k


def test_too_short_or_too_long_is_one_line() -> None:
    with pytest.raises(ConfigError, match="too short"):
        plan_for(load_config(overrides=["scenario.duration=20"]))
    with pytest.raises(ConfigError, match="at most 300"):
        plan_for(load_config(overrides=["scenario.duration=400"]))


def test_cli_run_short(tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "flatfloor.cli", "run", "sysid", "--out", str(out),
                        "--set", "scenario.duration=60"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "metrics.json").exists()
