"""Bad inputs and faults, class by class, through the command line: each is one line on
stderr naming what is wrong, a documented exit status (2 bad input, 1 fault, 130 Ctrl-C,
143 SIGTERM), and an output folder that is either complete or untouched."""

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flatfloor.cli import main

COAST = ["run", "coast", "--quiet", "--set", "scenario.duration=1"]
LINE = ["run", "line", "--quiet", "--set", "scenario.line_to=[0.3, 1.5]",
        "--set", "scenario.line_duration=8", "--set", "scenario.hold=0"]


def one_line_error(capsys, status: int, expect_status: int = 2) -> str:
    err = capsys.readouterr().err
    assert status == expect_status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flatfloor: error: "), err
    assert "Traceback" not in err
    return lines[0]


def siblings(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --------------------------------------------------------------- 1. derived constraints


@pytest.mark.parametrize("override, fragment", [
    ("sensors.rate=120", "sensors.rate: 120 Hz gives a period of 8.33333 ms"),
    ("controller.rate=3", "controller.rate: 3 Hz gives a period of 333.333 ms"),
    ("controller.rate=5000", "controller.rate: 5000 Hz is faster than the physics step"),
    ("sim.dt=1.0e-10", "sim.dt: must be 1e-06 s (1 MHz) or coarser"),
    ("sim.dt=0.0003333333", "sim.dt: must be a whole number of nanoseconds"),
    ("scenario.duration=1.0e+300", "scenario.duration: the run would last 1e+300 s"),
    ("scenario.laps=100000000", "scenario.laps"),
    ("planner.knots=10001", "planner.knots: Input should be less than or equal to 2001"),
    ("scenario.initial_state=[0, 0, 0, 1.0e+308, 0, 0, 0]", "a speed of 1e+308 m/s"),
])
def test_derived_constraints_are_checked_before_anything_is_created(
        tmp_path, capsys, override, fragment):
    scenario = "circle" if "laps" in override else "coast"
    line = one_line_error(capsys, main(["run", scenario, "--quiet", "--set", override,
                                        "--out", str(tmp_path / "o")]))
    assert fragment in line
    assert siblings(tmp_path) == []  # no folder, no lock, no partial


def test_imu_rate_is_checked_when_the_imu_is_on(tmp_path, capsys):
    line = one_line_error(capsys, main([*COAST, "--set", "sensors.imu.enabled=true",
                                        "--set", "sensors.imu.rate=33",
                                        "--out", str(tmp_path / "o")]))
    assert "sensors.imu.rate: 33 Hz" in line and "nearest: 33.3333 Hz" in line


def test_a_sweep_whose_draws_break_a_derived_constraint_is_refused_up_front(tmp_path, capsys):
    line = one_line_error(capsys, main(["sweep", "coast", "--runs", "4", "--out",
                                        str(tmp_path / "s"), "--disperse",
                                        "sensors.rate=uniform(50,150)"]))
    assert "sensors.rate" in line and "not a whole number of physics steps" in line
    assert siblings(tmp_path) == []


def test_unbounded_counts_are_refused(tmp_path, capsys):
    line = one_line_error(capsys, main(["sweep", "coast", "--runs", "1000000000", "--out",
                                        str(tmp_path / "s")]))
    assert "--runs 1000000000: at most 100000 runs" in line
    line = one_line_error(capsys, main(["plan", "--from", "0,1,0,0,0,0,0", "--to",
                                        "1,1,0,0,0,0,0", "--duration", "30", "--knots",
                                        "10001", "--out", str(tmp_path / "p.json")]))
    assert "knots must be at most 2001" in line


# --------------------------------------------------------------- 2. malformed logs


def _rewrite_log(src: Path, dst: Path, metadata: dict[str, dict[str, str]]) -> None:
    """A copy of the MCAP log ``src`` with some metadata records replaced."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        writer = Writer(g)
        header = reader.get_header()
        writer.start(header.profile, header.library)
        schemas = {i: writer.register_schema(s.name, s.encoding, s.data)
                   for i, s in summary.schemas.items()}
        channels = {i: writer.register_channel(c.topic, c.message_encoding,
                                               schemas[c.schema_id], c.metadata)
                    for i, c in summary.channels.items()}
        for _, channel, m in reader.iter_messages():
            writer.add_message(channels[channel.id], m.log_time, m.data, m.publish_time,
                               m.sequence)
        for md in reader.iter_metadata():
            writer.add_metadata(md.name, metadata.get(md.name, dict(md.metadata)))
        writer.finish()


@pytest.fixture(scope="module")
def good_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("log") / "run"
    assert main([*LINE, "--out", str(out)]) == 0
    return out / "log.mcap"


def _six_thrusters() -> str:
    from flatfloor.config import Config, config_to_dict

    cfg = config_to_dict(Config())
    specs = [{"position": list(p), "direction": list(d), "force": f}
             for p, d, f in Config().platform.thruster_specs()]
    cfg["platform"]["thrusters"] = cfg["plant"]["thrusters"] = specs[:6]
    return json.dumps(cfg)


@pytest.mark.parametrize("name, record, fragment", [
    ("config", {"json": "{not json"}, "its metadata 'config' is not JSON"),
    ("config", {"json": "[1, 2]"}, "its metadata 'config' is not a mapping of sections"),
    ("flatfloor.events", {"json": "{oops"}, "its metadata 'flatfloor.events' is not JSON"),
    ("flatfloor.events", {"json": '[1, {"t": "x"}]'}, "is not a list of events"),
    ("config", {"json": "SIX"}, "its thruster commands hold 8 valves, but its platform has 6"),
])
def test_report_on_a_malformed_log_is_one_line_and_writes_nothing(
        good_log, tmp_path, capsys, name, record, fragment):
    if record["json"] == "SIX":
        record = {"json": _six_thrusters()}
    bad = tmp_path / "bad.mcap"
    _rewrite_log(good_log, bad, {name: record})
    line = one_line_error(capsys, main(["report", str(bad), "--out", str(tmp_path / "r")]))
    assert fragment in line
    assert not (tmp_path / "r").exists() and not (tmp_path / "r.partial").exists()


def test_report_reads_a_config_whose_sections_are_not_mappings(good_log, tmp_path, capsys):
    bad = tmp_path / "odd.mcap"
    _rewrite_log(good_log, bad, {"config": {"json": json.dumps({"platform": "x", "floor": 3})}})
    assert main(["report", str(bad), "--out", str(tmp_path / "r")]) == 0
    assert "platform, floor not read" in capsys.readouterr().out
    assert (tmp_path / "r" / "report.html").exists()


# --------------------------------------------------------------- 3, 9. one command per folder


def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "flatfloor.cli", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.02)


def test_two_runs_on_one_folder_the_second_is_refused_and_the_first_completes(tmp_path):
    out = tmp_path / "o"
    first = _cli("run", "circle", "--quiet", "--set", "scenario.laps=3", "--out", str(out))
    _wait_for(tmp_path / f".o.building-{first.pid}" / "log.partial.mcap", first)
    second = subprocess.run([sys.executable, "-m", "flatfloor.cli", *COAST, "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert second.returncode == 2
    assert second.stderr.strip().splitlines() == [
        f"flatfloor: error: --out {out}: another flatfloor command is writing there "
        f"(pid {first.pid}); wait for it, or choose another folder"]
    assert first.wait(timeout=300) == 0, first.stderr.read()
    meta = json.loads((out / ".flatfloor.json").read_text())
    assert meta["command"] == "run circle" and meta["pid"] == first.pid
    assert json.loads((out / "metrics.json").read_text())["duration_s"] == 600.0
    assert siblings(tmp_path) == ["o"]  # the lock is gone with its holder


def test_an_earlier_result_is_refused_without_overwrite_and_replaced_whole_with_it(
        tmp_path, capsys):
    out = tmp_path / "o"
    assert main([*COAST, "--out", str(out)]) == 0
    before = (out / "metrics.json").read_bytes()
    line = one_line_error(capsys, main([*COAST, "--seed", "4", "--out", str(out)]))
    assert "holds an earlier result (flatfloor run coast," in line and "--overwrite" in line
    assert (out / "metrics.json").read_bytes() == before
    assert main([*COAST, "--seed", "4", "--out", str(out), "--overwrite"]) == 0
    assert (out / "metrics.json").read_bytes() != before
    assert siblings(tmp_path) == ["o"]


def test_a_folder_of_other_files_is_never_written(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    line = one_line_error(capsys, main([*COAST, "--out", str(out), "--overwrite"]))
    assert "holds files that flatfloor did not write" in line
    assert siblings(out) == ["notes.txt"]


def test_a_rerun_interrupted_while_writing_its_report_leaves_the_old_run_whole(
        tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    assert main([*COAST, "--out", str(out)]) == 0
    old = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    import flatfloor.running.record as record

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(record, "write_report", interrupted)
    assert main([*COAST, "--seed", "9", "--out", str(out), "--overwrite"]) == 130
    err = capsys.readouterr().err
    assert f"what ran is in {out}.partial/ (interrupted)" in err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == old
    kept = tmp_path / "o.partial"
    assert {"log.mcap", "metrics.json", "timeseries.csv"} <= set(siblings(kept))
    assert json.loads((kept / ".flatfloor.json").read_text())["status"] == "interrupted"
    assert not [p for p in kept.rglob("*.tmp")]


def test_a_one_log_report_replaces_a_two_log_report_whole(good_log, tmp_path):
    out = tmp_path / "r"
    assert main(["report", str(good_log), str(good_log), "--out", str(out), "--quiet"]) == 0
    assert (out / "metrics_2.json").exists() and list(out.glob("figures/compare_*.png"))
    assert main(["report", str(good_log), "--out", str(out), "--quiet", "--overwrite"]) == 0
    assert not (out / "metrics_2.json").exists() and not list(out.glob("figures/compare_*"))


@pytest.mark.parametrize("runtime", ["inproc", "zenoh"])
def test_sigterm_keeps_what_ran_and_leaves_no_temporaries(tmp_path, runtime):
    out = tmp_path / "o"
    before = set(Path("/tmp").glob("flatfloor-zenoh-*"))
    args = ["run", "circle", "--quiet", "--out", str(out), "--runtime", runtime,
            "--set", "scenario.laps=3"]
    if runtime == "zenoh":
        args += ["--realtime", "--set", "scenario.states=6", "--set", "scenario.duration=60"]
    proc = _cli(*args)
    if runtime == "zenoh":
        deadline = time.monotonic() + 120
        while "all nodes up" not in (line := proc.stderr.readline()):
            assert line or proc.poll() is None and time.monotonic() < deadline
        time.sleep(1.0)
    else:
        log = tmp_path / f".o.building-{proc.pid}" / "log.partial.mcap"
        deadline = time.monotonic() + 120
        while not (log.exists() and log.stat().st_size > 200_000):  # planned and running
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    last = err.strip().splitlines()[-1]
    assert last == "flatfloor: terminated" or last.startswith("flatfloor: error: terminated")
    kept = tmp_path / "o.partial"
    assert not out.exists() and (kept / "log.partial.mcap").exists()
    assert siblings(tmp_path) == ["o.partial"]
    assert not [p for p in kept.rglob("*.tmp")]
    assert set(Path("/tmp").glob("flatfloor-zenoh-*")) <= before
    assert main(["report", str(kept / "log.partial.mcap"), "--out", str(tmp_path / "r"),
                 "--quiet"]) == 0
    assert "terminated (SIGTERM)" in (tmp_path / "r" / "report.html").read_text()


# --------------------------------------------------------------- 4. bad input beside a crash


def test_a_bad_input_never_touches_a_crashed_runs_partial_outputs(tmp_path, capsys):
    kept = tmp_path / "o.partial"
    kept.mkdir()
    (kept / "log.partial.mcap").write_bytes(b"what the crashed run wrote")
    # a planning error: found after the folder is locked, before anything is kept
    line = one_line_error(capsys, main(["run", "line", "--quiet", "--out", str(tmp_path / "o"),
                                        "--set", "scenario.line_duration=2"]))
    assert "cannot be covered in 2 s" in line
    assert siblings(tmp_path) == ["o.partial"]
    assert (kept / "log.partial.mcap").read_bytes() == b"what the crashed run wrote"


# --------------------------------------------------------------- 5, 12. config reading


def _bomb() -> str:
    rows = ['a: &a ["x","x","x","x","x","x","x","x","x"]']
    for prev, name in zip("abcdef", "bcdefg", strict=True):
        rows.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    rows.append("controller: {type: tvlqr, params: *g}")
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("make, fragment", [
    (lambda p: p.write_text(_bomb()), "once its aliases are expanded"),
    (lambda p: p.write_text("&a [*a]\n"), "an alias refers to a collection that holds it"),
    (lambda p: p.write_text("x: " + "[" * 5000 + "]" * 5000 + "\n"), "nested"),
    (lambda p: os.mkfifo(p), "not a regular file"),
    (lambda p: p.write_text("seed: 1\n", encoding="utf-16"), "is UTF-16 or UTF-32 text"),
    (lambda p: p.write_bytes(b"seed: \xff\xfe\x00\x01\n"), "holds NUL bytes"),
    (lambda p: p.write_bytes(b"seed: caf\xe9\n"), "is not UTF-8 text (byte 9 is 0xe9)"),
    (lambda p: p.write_text("seed: 1\nsensors: {}\nseed: 2\n"),
     "line 3: duplicate key 'seed' (first on line 1)"),
    (lambda p: p.write_text("sensors:\n  latency: 1:30\n"),
     "sensors.latency: Input should be a valid number (got '1:30')"),
    (lambda p: p.write_text("sensors:\n  imu:\n    enabled: yes\n"),
     "sensors.imu.enabled: Input should be a valid boolean (got 'yes')"),
    (lambda p: p.write_text("seed: 1\n" * 0 + "x" * (1 << 20) + "\n"), "at most 1048576 bytes"),
])
def test_config_files_are_read_safely(tmp_path, capsys, make, fragment):
    path = tmp_path / "c.yaml"
    make(path)
    t0 = time.monotonic()
    line = one_line_error(capsys, main([*COAST, "--config", str(path),
                                        "--out", str(tmp_path / "o")]))
    assert time.monotonic() - t0 < 10
    assert fragment in line and str(path) in line
    assert not (tmp_path / "o").exists()


def test_devices_are_not_read_as_configs(tmp_path, capsys):
    line = one_line_error(capsys, main([*COAST, "--config", "/dev/zero",
                                        "--out", str(tmp_path / "o")]))
    assert line == "flatfloor: error: /dev/zero: not a regular file (a config must be a file)"


def test_yaml_1_2_numbers(tmp_path):
    from flatfloor.config import load_config

    path = tmp_path / "c.yaml"
    path.write_text("plant:\n  mass: 1e308\nscenario:\n  duration: 1e2\nseed: 012\n")
    cfg = load_config([path])
    assert cfg.plant.mass == 1e308 and cfg.scenario.duration == 100.0 and cfg.seed == 12
    assert load_config(overrides=["plant.mass=2.5e2"]).plant.mass == 250.0


# --------------------------------------------------------------- 6. path lengths

LONG = "a" * 300


@pytest.mark.parametrize("args, option", [
    ([*COAST, "--floor", f"{LONG}.png", "--out", "OUT"], "floor.map"),
    ([*COAST, "--out", f"OUT/{LONG}"], "--out"),
    ([*COAST, "--out", "OUT/" + "b" * 240], "--out"),  # its building sibling would not fit
    (["plan", "--from", "0,1,0,0,0,0,0", "--to", "0,1,0,0,0,0,0", "--duration", "5",
      "--out", f"{LONG}.json"], "--out"),
    (["report", f"{LONG}.mcap", "--out", "OUT"], "LOG"),
])
def test_path_components_too_long_are_one_line(tmp_path, capsys, args, option):
    args = [a.replace("OUT", str(tmp_path / "o")) for a in args]
    line = one_line_error(capsys, main(args))
    assert option in line and "bytes long" in line


# --------------------------------------------------------------- 7. dispersion expressions


@pytest.mark.parametrize("expr, fragment", [
    ("plant.mass=choice(" + "[" * 10000 + "1" + "]" * 10000 + ")", "characters long"),
    ("plant.mass=choice(" + "[" * 20 + "1" + "]" * 20 + ")", "lists nested more than 8 deep"),
    ("seed=randint(0, 99999999999999999999)", "outside the 64-bit integers"),
    ("seed=randint(-9223372036854775808, 9223372036854775807)", "wider than 2^63"),
])
def test_dispersion_expressions_are_bounded(tmp_path, capsys, expr, fragment):
    line = one_line_error(capsys, main(["sweep", "coast", "--runs", "2", "--disperse", expr,
                                        "--out", str(tmp_path / "s")]))
    assert fragment in line and len(line) < 400


# --------------------------------------------------------------- 8. obstacles, a full disk


def test_obstacles_in_the_output_folder(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "figures").write_text("a file where a folder goes")
    line = one_line_error(capsys, main([*COAST, "--out", str(out)]))
    assert "holds files that flatfloor did not write" in line
    (out / "figures").unlink()
    (out / "metrics.json").mkdir()  # a folder where a file goes: an old result, damaged
    line = one_line_error(capsys, main([*COAST, "--out", str(out)]))
    assert "holds an earlier result" in line
    assert main([*COAST, "--out", str(out), "--overwrite"]) == 0
    assert (out / "metrics.json").is_file()
    (tmp_path / "f").write_text("")
    line = one_line_error(capsys, main([*COAST, "--out", str(tmp_path / "f")]))
    assert "is a file, not a folder" in line


def test_a_full_disk_is_one_line_and_keeps_what_ran(tmp_path, capsys, monkeypatch):
    import flatfloor.running.record as record

    def full(path, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(record, "write_json", full)
    out = tmp_path / "o"
    status = main([*COAST, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1 and err[-1].endswith("metrics.json: No space left on device"), err
    assert err[0] == f"flatfloor: what ran is in {out}.partial/"
    kept = tmp_path / "o.partial"
    assert (kept / "log.mcap").exists() and not [p for p in kept.rglob("*.tmp")]
    assert siblings(tmp_path) == ["o.partial"]


# --------------------------------------------------------------- 10. faults in a module


def test_diverged_values_do_not_stop_the_figures(tmp_path):
    from flatfloor.analysis.figures import plottable, save_figures
    from flatfloor.analysis.result import SimResult

    m = 50
    x = np.zeros((m, 7))
    x[10:, 0] = 1e308
    x[20:, 1] = np.inf
    result = SimResult(np.arange(m) * 0.1, x, np.full((m, 7), np.nan), np.zeros((m, 7)),
                       np.zeros((m, 7)), np.zeros((m, 9)))
    clean = plottable(result)
    assert np.isnan(clean.x[10:, 0]).all() and np.isfinite(clean.x[:10]).all()
    paths = save_figures(result, tmp_path / "figures", speed_limit=62.8)
    assert paths and all(p.stat().st_size > 1000 for p in paths)


# --------------------------------------------------------------- 11. node options


@pytest.mark.parametrize("args, fragment", [
    (["--connect", "garbage"], "--connect 'garbage': not a Zenoh endpoint"),
    (["--listen", "tcp/127.0.0.1:0x"], "expected tcp/HOST:PORT"),
    (["--initial-state", "nan,0,0,0,0,0,0"], "every number must be finite"),
    (["--start-time", "nan"], "--start-time nan"),
    (["--duration", "inf"], "--duration inf"),
    (["--report", "/proc/nowhere/r.json"], "--report /proc/nowhere/r.json"),
    (["--report", "/"], "is a folder"),
])
def test_node_options_are_checked_before_it_runs(capsys, args, fragment):
    line = one_line_error(capsys, main(["node", "controller", *args]))
    assert fragment in line


# --------------------------------------------------------------- 12. said, not silent


def test_a_truncated_png_is_refused(tmp_path, capsys):
    import struct
    import zlib

    n = 129
    rows = b"".join(b"\0" + bytes(n) for _ in range(100))  # 100 of the 129 rows

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", n, n, 8, 0, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))
    (tmp_path / "short.png").write_bytes(png)
    line = one_line_error(capsys, main([*COAST, "--floor", str(tmp_path / "short.png"),
                                        "--out", str(tmp_path / "o")]))
    assert "is a corrupt or truncated PNG (its pixel data holds 100 rows; the header says 129)" \
        in line


def test_debug_keeps_the_exit_status(tmp_path, capsys):
    status = main([*COAST, "--set", "sensors.rate=120", "--debug", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and "Traceback" in err
    assert err.strip().splitlines()[-1].startswith("flatfloor: error: sensors.rate")


def test_a_plugin_that_exits_at_import_is_an_error(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "quits.py").write_text("import sys\nsys.exit(0)\n")
    line = one_line_error(capsys, main(["run", "line", "--quiet", "--set",
                                        "controller.type=quits.py:C", "--out", "o"]))
    assert "importing quits.py called sys.exit(0)" in line
    assert siblings(tmp_path) == ["quits.py"]


def test_a_signal_inside_a_log_write_waits_for_the_end_of_the_record():
    from flatfloor.errors import Terminated
    from flatfloor.interrupts import checkpoint, deferred, handle

    with deferred(until_checkpoint=True):
        handle(signal.SIGTERM, None)  # as if the signal came while a chunk was written
        written = True
    assert written
    with pytest.raises(Terminated):
        checkpoint()
    checkpoint()  # raised once
    with pytest.raises(KeyboardInterrupt), deferred():
        handle(signal.SIGINT, None)
        reached_end_of_section = True
    assert reached_end_of_section
    with pytest.raises(KeyboardInterrupt):
        handle(signal.SIGINT, None)
