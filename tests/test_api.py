"""The Python API: what ``import flatfloor`` offers, and that it gives what the CLI gives."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

import flatfloor
from flatfloor.cli import main
from flatfloor.errors import ConfigError

SHORT_LINE = ["scenario.line_duration=10", "scenario.hold=2"]
WALL = {"wall_time_s", "plan_time_s"}


def _messages(path: Path) -> list[tuple[str, int, int, str]]:
    with path.open("rb") as f:
        return sorted((ch.topic, m.log_time, m.publish_time, hashlib.sha1(m.data).hexdigest())
                      for _, ch, m in make_reader(f).iter_messages())


def _files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()}


def test_run_save_writes_what_the_cli_writes(tmp_path: Path) -> None:
    r = flatfloor.run("line", overrides=SHORT_LINE, seed=3)
    api = r.save(tmp_path / "api")
    cli = tmp_path / "cli"
    args = ["run", "line", "--seed", "3", "--quiet", "--out", str(cli)]
    assert main([*args, *(a for s in SHORT_LINE for a in ("--set", s))]) == 0
    assert _files(api) == _files(cli)
    assert {"metrics.json", "timeseries.csv", "events.json", "log.mcap", "report.html"} <= \
        _files(api)
    assert (api / "timeseries.csv").read_bytes() == (cli / "timeseries.csv").read_bytes()
    m_api = json.loads((api / "metrics.json").read_text())
    m_cli = json.loads((cli / "metrics.json").read_text())
    assert {k: v for k, v in m_api.items() if k not in WALL} == \
        {k: v for k, v in m_cli.items() if k not in WALL}
    assert (api / "events.json").read_bytes() == (cli / "events.json").read_bytes()
    assert _messages(api / "log.mcap") == _messages(cli / "log.mcap")
    assert r.metrics == m_api
    assert not (api / "figures").exists()  # as the command: PNGs only when asked for
    with_figures = r.save(tmp_path / "figs", figures=True)
    assert {p.name for p in (with_figures / "figures").iterdir()} >= {"ground_track.png",
                                                                     "errors.png"}


def test_run_exposes_metrics_timeseries_and_a_dataframe() -> None:
    r = flatfloor.run("line", overrides=SHORT_LINE)
    assert r.metrics["duration_s"] == pytest.approx(12.0)
    ts = r.timeseries
    n = round(12.0 * 10) + 1
    assert len(ts["t"]) == n and ts["t"][-1] == pytest.approx(12.0)
    assert {"x", "y", "theta", "ref_x", "est_x", "tau", "f0", "f7"} <= set(ts)
    # the tracking error recomputed from the arrays is the metric
    e = np.hypot(ts["x"] - ts["ref_x"], ts["y"] - ts["ref_y"])
    assert e.mean() == pytest.approx(r.metrics["e_xy_m"], rel=1e-9)
    df = r.to_dataframe()
    assert list(df.columns) == list(ts) and len(df) == n
    assert "line" in repr(r)


def test_same_seed_same_run_other_seed_other_run() -> None:
    a = flatfloor.run("coast", overrides=["scenario.duration=5"], seed=1)
    b = flatfloor.run("coast", overrides=["scenario.duration=5"], seed=1)
    c = flatfloor.run("coast", overrides=["scenario.duration=5"], seed=2)
    assert np.array_equal(a.timeseries["meas_x"], b.timeseries["meas_x"])
    assert not np.array_equal(a.timeseries["meas_x"], c.timeseries["meas_x"])


def test_config_and_overrides_compose() -> None:
    cfg = flatfloor.load_config(overrides=["plant.mass=230"])
    assert cfg.plant.mass == 230.0
    r = flatfloor.run("coast", cfg, overrides=["scenario.duration=2"])
    assert r.config.plant.mass == 230.0 and r.config.scenario.duration == 2.0
    with pytest.raises(ConfigError, match="plant.mas"):
        flatfloor.load_config(overrides=["plant.mas=230"])
    with pytest.raises(ConfigError, match="unknown scenario 'squar'"):
        flatfloor.run("squar")


def test_plan_reaches_its_end_states() -> None:
    x0 = np.zeros(7)
    x1 = np.array([0.5, 0.0, 0.0, 0, 0, 0, 0])
    result = flatfloor.plan(x0, x1, 10.0, knots=11)
    assert result.status == "Solve_Succeeded"
    assert np.allclose(result.trajectory.x[0], x0, atol=1e-9)
    assert np.allclose(result.trajectory.x[-1], x1, atol=1e-9)
    assert result.cost > 0


def test_import_flatfloor_is_light() -> None:
    code = ("import sys, flatfloor\n"
            "heavy = [m for m in ('numpy', 'pydantic', 'casadi', 'numba') if m in sys.modules]\n"
            "assert not heavy, heavy\n"
            "assert callable(flatfloor.run) and 'numpy' in sys.modules\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_the_readme_example_runs(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[1]
    shutil.copytree(root / "configs", tmp_path / "configs")
    readme = (root / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    example = next(b for b in blocks if "flatfloor.run(" in b)
    done = subprocess.run([sys.executable, "-c", example], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "out" / "line" / "report.html").exists()
    assert float(done.stdout.split()[0]) < 0.05  # e_xy [m]
