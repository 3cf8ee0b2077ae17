"""``flatfloor run coast`` end to end through the CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from flatfloor.analysis.metrics import METRIC_KEYS
from flatfloor.cli import main
from flatfloor.io.outputs import read_timeseries


def run_cli(*args: str) -> int:
    return main(["run", "coast", *args])


def test_coast_writes_timeseries_and_metrics(tmp_path):
    out = tmp_path / "coast"
    status = run_cli(
        "--floor", "flat", "--out", str(out),
        "--set", "scenario.duration=20",
        "--set", "scenario.initial_state=[0.2, 0.5, 0.3, 0.01, -0.02, 0.05, 0]",
    )
    assert status == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert tuple(metrics) == METRIC_KEYS
    ts = read_timeseries(out / "timeseries.csv")
    for col in ("t", "x", "y", "theta", "vx", "vy", "omega", "wheel_speed", "ref_x", "ref_y",
                "ref_theta", "ref_vx", "ref_vy", "ref_omega", "est_x", "est_y", "est_theta",
                "tau", *(f"f{i}" for i in range(8))):
        assert col in ts, col
    assert len(ts["t"]) == 201 and ts["t"][-1] == pytest.approx(20.0)
    # flat floor, no control: uniform motion, which is the coast reference
    np.testing.assert_allclose(ts["x"], 0.2 + 0.01 * ts["t"], atol=1e-9)
    np.testing.assert_allclose(ts["theta"], 0.3 + 0.05 * ts["t"], atol=1e-9)
    assert metrics["e_xy_m"] < 1e-9
    assert not any(p.name.endswith(".tmp") for p in out.iterdir())


def test_same_seed_gives_identical_timeseries(tmp_path):
    files = []
    for name in ("a", "b", "c"):
        seed = "3" if name != "c" else "4"
        out = tmp_path / name
        assert run_cli("--floor", "default", "--seed", seed, "--out", str(out),
                       "--set", "scenario.duration=10",
                       "--set", "scenario.initial_state=[0.5, 1.5, 0, 0, 0, 0, 0]") == 0
        files.append((out / "timeseries.csv").read_bytes())
    assert files[0] == files[1]
    assert files[0] != files[2]


def write_png(path, size, mode="I;16", value=1000):
    Image.new(mode, size, value if mode != "RGB" else (value, 0, 0)).save(path)


@pytest.mark.parametrize(
    "make, fragment",
    [
        (lambda p: write_png(p, (512, 512)), "2^N+1"),
        (lambda p: write_png(p, (513, 257)), "square"),
        (lambda p: p.write_bytes(b"not a png at all"), "floor map"),
        (lambda p: write_png(p, (65, 65), mode="RGB", value=10), "grayscale"),
        (lambda p: None, "no such file"),
    ],
)
def test_bad_height_map_is_a_one_line_error_and_writes_nothing(tmp_path, capsys, make, fragment):
    png = tmp_path / "map.png"
    make(png)
    out = tmp_path / "out"
    assert run_cli("--floor", str(png), "--out", str(out)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err and "map.png" in err
    assert "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--set", "platform.mass=-3"], "platform.mass"),
        (["--set", "plant.valve_dealy=0.01"], "did you mean 'valve_delay'"),
        (["--set", "sensors.rate=fast"], "sensors.rate"),
        (["--set", "scenario.initial_state=[9, 0, 0, 0, 0, 0, 0]"], "outside"),
        (["--config", "/nonexistent/cfg.yaml"], "cannot read config"),
    ],
)
def test_bad_config_is_a_one_line_error(tmp_path, capsys, args, fragment):
    out = tmp_path / "out"
    assert run_cli("--out", str(out), *args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err
    assert not out.exists()


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert run_cli("--floor", "flat", "--out", str(blocker / "sub")) == 2
    assert "cannot write" in capsys.readouterr().err


def test_exit_status_through_the_installed_command(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "flatfloor.cli", "run", "coast", "--set", "platform.mass=0",
         "--out", str(tmp_path / "o")],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("flatfloor: error: ") and proc.stderr.count("\n") == 1
    debug = subprocess.run(
        [sys.executable, "-m", "flatfloor.cli", "run", "coast", "--set", "platform.mass=0",
         "--debug", "--out", str(tmp_path / "o")],
        capture_output=True, text=True,
    )
    assert debug.returncode != 0 and "Traceback" in debug.stderr


def test_help_imports_no_heavy_module():
    """`flatfloor --help` stays fast: building the parser imports neither numpy nor pydantic."""
    code = (
        "import sys\n"
        "from flatfloor.cli import build_parser\n"
        "build_parser().format_help()\n"
        "heavy = [m for m in ('numpy', 'pydantic', 'numba', 'casadi', 'matplotlib', 'zenoh')"
        " if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
