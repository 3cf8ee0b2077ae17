"""``flatfloor figures LOG.mcap [--format png|svg|pdf] --out DIR``: the paper figures of a
logged run in the format asked for, the folder built whole; and ``flatfloor run`` without
``--figures`` draws none (matplotlib is not even imported)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from flatfloor.cli import main

FIGURES = ("ground_track", "coordinates", "velocities", "wheel", "errors", "thrusters",
           "floor_wheel")
MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-", "svg": b"<?xml"}


@pytest.fixture(scope="module")
def coast_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("coast") / "run"
    assert main(["run", "coast", "--quiet", "--out", str(out), "--set", "scenario.duration=5",
                 "--set", "scenario.initial_state=[0.5, 1.5, 0.2, 0.02, 0, 0.05, 0]"]) == 0
    assert not (out / "figures").exists()
    return out / "log.mcap"


@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_figures_of_a_log_in_each_format(coast_log, tmp_path, capsys, fmt):
    out = tmp_path / fmt
    assert main(["figures", str(coast_log), "--format", fmt, "--out", str(out)]) == 0
    files = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert files == sorted(f"{n}.{fmt}" for n in FIGURES)
    for name in files:
        data = (out / name).read_bytes()
        assert data.startswith(MAGIC[fmt]) and len(data) > 5_000, name
    if fmt == "svg":
        assert b"<svg" in (out / "errors.svg").read_bytes()
    assert (out / ".flatfloor.json").is_file()  # built whole, as every command's folder
    assert f"wrote {out}/" in capsys.readouterr().out


def test_default_format_is_png_and_an_earlier_result_needs_overwrite(coast_log, tmp_path,
                                                                     capsys):
    out = tmp_path / "f"
    assert main(["figures", str(coast_log), "--out", str(out), "--quiet"]) == 0
    assert (out / "wheel.png").is_file()
    capsys.readouterr()
    assert main(["figures", str(coast_log), "--out", str(out), "--format", "svg"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds an earlier result" in err
    assert not (out / "wheel.svg").exists()
    assert main(["figures", str(coast_log), "--out", str(out), "--format", "svg",
                 "--overwrite", "--quiet"]) == 0
    assert (out / "wheel.svg").is_file() and not (out / "wheel.png").exists()


@pytest.mark.parametrize("make, fragment", [
    (lambda p: p.write_bytes(b"no mcap at all"), "not an MCAP"),
    (lambda p: None, "no such file"),
])
def test_a_bad_log_is_one_line_and_creates_nothing(tmp_path, capsys, make, fragment):
    log = tmp_path / "bad.mcap"
    make(log)
    out = tmp_path / "out"
    assert main(["figures", str(log), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err and "Traceback" not in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == (
        ["bad.mcap"] if log.exists() else [])


def test_a_format_not_offered_is_a_usage_error(coast_log, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["figures", str(coast_log), "--format", "jpg", "--out", str(tmp_path / "o")])
    assert e.value.code == 2 and not (tmp_path / "o").exists()


def test_the_command_offers_the_formats_save_figures_writes():
    from flatfloor.analysis.figures import FIGURE_FORMATS
    from flatfloor.commands.figures import FORMATS

    assert FORMATS == FIGURE_FORMATS


def test_run_without_figures_never_imports_matplotlib(tmp_path):
    out = tmp_path / "r"
    code = ("import sys; from flatfloor.cli import main; "
            f"s = main(['run', 'coast', '--quiet', '--out', {str(out)!r}, "
            "'--set', 'scenario.duration=2']); "
            "print(s, 'matplotlib' in sys.modules, 'scipy.stats' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.split() == ["0", "False", "False"], done.stderr
    assert (out / "report.html").is_file() and not (out / "figures").exists()
