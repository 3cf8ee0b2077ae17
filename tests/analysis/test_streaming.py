"""A run's samples stream block by block to the metrics, the kept result and timeseries.csv:
the outputs must not depend on how the samples are split, and memory stays bounded."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatfloor.analysis.figures import RUN_FIGURES, decimated
from flatfloor.analysis.metrics import CHUNK_ROWS, MetricsAccumulator, compute_metrics
from flatfloor.analysis.result import ResultKeeper, SimResult
from flatfloor.io.outputs import TimeseriesWriter, read_timeseries, write_timeseries
from flatfloor.model.se2 import wrap


def random_result(n: int, seed: int = 0, n_thrusters: int = 8) -> SimResult:
    """A run-like result: a reference, a truth near it, valves on ~10 % of the ticks, the
    first tenth of the samples without a reference."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    ref = np.column_stack([np.cos(t / 30), np.sin(t / 30), np.pi * np.sin(t / 50),
                           *rng.normal(size=(4, n)) * 0.01])
    x = ref + rng.normal(size=ref.shape) * 0.003
    ref[: n // 10] = np.nan
    u = np.column_stack([rng.normal(size=n) * 0.01,
                         (rng.random((n, n_thrusters)) < 0.1).astype(float)])
    return SimResult(t, x, ref, x + 1e-3, x + 2e-3, u)


def blocks(r: SimResult, cuts: list[int]) -> list[SimResult]:
    edges = [0, *sorted(set(c for c in cuts if 0 < c < len(r.t))), len(r.t)]
    return [SimResult(r.t[a:b], r.x[a:b], r.x_ref[a:b], r.x_est[a:b], r.y[a:b], r.u[a:b])
            for a, b in zip(edges[:-1], edges[1:], strict=True)]


STATS = dict(valve_open_s=1.0, impulse_Ns=10.0, wheel_saturated_s=0.0, wall_time_s=0.0,
             plan_time_s=0.0)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 3 * CHUNK_ROWS), cuts=st.lists(st.integers(0, 3 * CHUNK_ROWS),
                                                         max_size=12),
       t_end_frac=st.floats(0.05, 1.2))
def test_metrics_do_not_depend_on_the_blocks(n: int, cuts: list[int], t_end_frac: float) -> None:
    r = random_result(n, seed=n)
    t_end = t_end_frac * r.t[-1]
    whole = compute_metrics(r, duration_s=t_end, **STATS)
    acc = MetricsAccumulator(t_end)
    for b in blocks(r, cuts):
        acc.add(b)
    assert json.dumps(acc.metrics(duration_s=t_end, **STATS)) == json.dumps(whole)


def test_metrics_against_a_direct_computation() -> None:
    r = random_result(3 * CHUNK_ROWS + 123, seed=4)
    t_end = 0.8 * r.t[-1]
    m = compute_metrics(r, duration_s=t_end, **STATS)
    sel = (r.t <= t_end) & np.isfinite(r.x_ref[:, 0])
    d = r.x[sel, :3] - r.x_ref[sel, :3]
    assert m["e_x_m"] == pytest.approx(np.mean(np.abs(d[:, 0])), rel=1e-12)
    assert m["e_y_m"] == pytest.approx(np.mean(np.abs(d[:, 1])), rel=1e-12)
    assert m["e_xy_m"] == pytest.approx(np.mean(np.hypot(d[:, 0], d[:, 1])), rel=1e-12)
    assert m["e_theta_deg"] == pytest.approx(np.degrees(np.mean(np.abs(wrap(d[:, 2])))),
                                             rel=1e-12)
    assert m["max_e_xy_m"] == np.max(np.hypot(d[:, 0], d[:, 1]))
    on = r.u[:, 1:] > 0.5
    rises = np.count_nonzero(on[0]) + np.count_nonzero(on[1:] & ~on[:-1])
    assert m["firings_per_s"] == rises / t_end


def test_metrics_without_reference_are_none() -> None:
    r = random_result(50)
    r.x_ref[:] = np.nan
    m = compute_metrics(r, duration_s=5.0, **STATS)
    assert m["e_xy_m"] is None and m["max_e_xy_m"] is None


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 900), cap=st.integers(2, 200),
       cuts=st.lists(st.integers(0, 900), max_size=10))
def test_keeper_thins_to_window_means(n: int, cap: int, cuts: list[int]) -> None:
    r = random_result(n, seed=n + cap)
    keeper = ResultKeeper(cap)
    for b in blocks(r, cuts):
        keeper.add(b)
    kept = keeper.result()
    k = keeper.stride
    assert len(kept.t) <= cap and k & (k - 1) == 0  # a power of two
    assert (k == 1) == (n <= cap)
    np.testing.assert_array_equal(kept.t, r.t[::k])
    np.testing.assert_array_equal(kept.x, r.x[::k])
    np.testing.assert_array_equal(kept.x_ref, r.x_ref[::k])
    np.testing.assert_array_equal(kept.u[:, 0], r.u[::k, 0])
    for j, a in enumerate(range(0, n, k)):
        np.testing.assert_allclose(kept.u[j, 1:], r.u[a:a + k, 1:].mean(axis=0), rtol=1e-15)
    # the same whatever the blocks
    one = ResultKeeper(cap)
    one.add(r)
    np.testing.assert_array_equal(one.result().u, kept.u)


def test_keeper_without_limit_keeps_everything() -> None:
    r = random_result(3000)
    keeper = ResultKeeper(None)
    for b in blocks(r, [7, 1024, 2048, 2049]):
        keeper.add(b)
    kept = keeper.result()
    for name in ("t", "x", "x_ref", "x_est", "y", "u"):
        np.testing.assert_array_equal(getattr(kept, name), getattr(r, name))


def test_decimated_keeps_every_firing_as_a_fraction() -> None:
    r = random_result(10_000)
    d = decimated(r, 1000)
    assert len(d.t) <= 1000
    k = 10
    np.testing.assert_allclose(d.u[:, 1:].sum(axis=0) * k, r.u[:, 1:].sum(axis=0))
    assert decimated(r, 20_000) is r


def test_timeseries_writer_bytes_do_not_depend_on_blocks(tmp_path) -> None:
    r = random_result(2500)
    write_timeseries(tmp_path / "whole.csv", r)
    w = TimeseriesWriter(tmp_path / "parts.csv", r.n_thrusters)
    assert not (tmp_path / "parts.csv").exists()  # a temporary name until closed
    for b in blocks(r, [1, 1000, 1001, 2000]):
        w.add(b)
    w.close()
    assert (tmp_path / "parts.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    cols = read_timeseries(tmp_path / "parts.csv")
    np.testing.assert_array_equal(cols["x"], r.x[:, 0])
    np.testing.assert_array_equal(cols["f7"], r.u[:, 8])


def test_timeseries_written_by_a_thread_is_the_same(tmp_path) -> None:
    import threading

    r = random_result(2500)
    write_timeseries(tmp_path / "whole.csv", r)
    w = TimeseriesWriter(tmp_path / "thread.csv", r.n_thrusters, background=True)
    for b in blocks(r, [1, 1000, 1001, 2000]):
        w.add(b)
    w.close()
    assert (tmp_path / "thread.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    w = TimeseriesWriter(tmp_path / "gone.csv", r.n_thrusters, background=True)
    w.add(r)
    w.abort()
    assert not (tmp_path / "gone.csv").exists()
    assert not any(t.name == "timeseries" for t in threading.enumerate())


def test_timeseries_writer_abort_leaves_nothing(tmp_path) -> None:
    w = TimeseriesWriter(tmp_path / "ts.csv", 8)
    w.add(random_result(10))
    w.abort()
    assert list(tmp_path.iterdir()) == []


def test_long_run_thinned_in_memory_complete_on_disk(tmp_path, monkeypatch) -> None:
    """A run with more samples than the stream keeps: timeseries.csv still has every sample,
    the metrics equal an unthinned run's and the log's, figures and report are written."""
    import flatfloor.analysis.recorder as recorder
    from flatfloor.cli import main

    args = ["run", "coast", "--quiet", "--set", "scenario.duration=60",
            "--set", "scenario.initial_state=[0.5,1.5,0.2,0.02,-0.01,0.05,0]"]
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0
    monkeypatch.setattr(recorder, "KEEP_SAMPLES", 64)
    monkeypatch.setattr(recorder, "BLOCK_SAMPLES", 100)
    assert main([*args, "--figures", "--out", str(tmp_path / "thin")]) == 0
    whole, thin = tmp_path / "whole", tmp_path / "thin"
    assert (thin / "timeseries.csv").read_bytes() == (whole / "timeseries.csv").read_bytes()
    assert len(read_timeseries(thin / "timeseries.csv")["t"]) == 601

    def metrics(p):
        m = json.loads(p.read_text())
        m.pop("wall_time_s")
        return m

    assert metrics(thin / "metrics.json") == metrics(whole / "metrics.json")
    assert math.isfinite(metrics(thin / "metrics.json")["e_xy_m"])
    assert main(["report", str(thin / "log.mcap"), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "metrics.json").read_bytes() == (thin / "metrics.json").read_bytes()
    assert (thin / "report.html").stat().st_size > 0
    assert len(list((thin / "figures").glob("*.png"))) == len(RUN_FIGURES)


def _python_csv(table: np.ndarray) -> str:
    return "".join(",".join(map(repr, row)) + "\n" for row in table.tolist())


SPECIAL_FLOATS = [
    0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324, -5e-324, 2.2250738585072014e-308,
    2.225073858507201e-308, 1.7976931348623157e308, 1e16, 1e15, 9999999999999998.0, 1e-4,
    1e-5, 0.1, 1 / 3, 1e22, 1e23, 123456789012345678.0, 12.3, 1.5e-05, 1e100, 1e-100, 0.5,
]


def test_timeseries_values_are_python_repr(tmp_path) -> None:
    """Each value of ``timeseries.csv`` is written as ``repr`` writes it (special values,
    subnormals, both notations) and reads back bit for bit (a NaN as a NaN)."""
    from flatfloor.io.outputs import csv_rows, timeseries_table

    r = random_result(len(SPECIAL_FLOATS))
    r.x[:, 2] = SPECIAL_FLOATS
    r.y[:, 0] = -np.asarray(SPECIAL_FLOATS)
    write_timeseries(tmp_path / "ts.csv", r)
    header, rows = (tmp_path / "ts.csv").read_text().split("\n", 1)
    assert rows == _python_csv(timeseries_table(r)) == csv_rows(timeseries_table(r))
    back = read_timeseries(tmp_path / "ts.csv")
    for got, want in ((back["theta"], r.x[:, 2]), (back["meas_x"], r.y[:, 0])):
        number = ~np.isnan(want)
        assert np.isnan(got[~number]).all()
        assert got[number].tobytes() == want[number].tobytes()
    assert csv_rows(np.zeros((0, 3))) == ""
    assert csv_rows(np.zeros((2, 0))) == "\n\n"
