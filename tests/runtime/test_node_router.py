"""``flatfloor node ROLE`` on its own: it joins a router or starts one on loopback; the planner
honours --duration and --report; the simulator with --out records a wall-clock run like any
run. Loopback only, multicast scouting off."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flatfloor.cli import main
from flatfloor.io.mcap_log import read_log
from flatfloor.runtime.zenoh_transport import (
    TransportError,
    free_loopback_port,
    join_or_host_router,
    loopback_endpoint,
)

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "flatfloor.cli", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_the_first_hosts_the_router_and_the_next_joins_it() -> None:
    endpoint = loopback_endpoint(free_loopback_port())
    host, hosting = join_or_host_router(endpoint)
    try:
        assert hosting
        guest, joined_own = join_or_host_router(endpoint)
        try:
            assert not joined_own
            got: list[bytes] = []
            sub = guest.declare_subscriber("probe/x", lambda s: got.append(
                bytes(s.payload.to_bytes())))
            end = time.monotonic() + 5
            while not got and time.monotonic() < end:  # the subscription takes a moment
                host.put("probe/x", b"hello")
                time.sleep(0.05)
            assert got and got[0] == b"hello"
            sub.undeclare()
        finally:
            guest.close()
    finally:
        host.close()


def test_no_router_is_started_for_an_endpoint_off_127_0_0_1() -> None:
    # 127.0.0.2 is loopback too, but not where a router may be started: joining it fails
    with pytest.raises(TransportError, match="cannot open a client session"):
        join_or_host_router(f"tcp/127.0.0.2:{free_loopback_port()}", attempts=1)


def test_the_planner_alone_starts_a_router_stops_after_its_duration_and_reports(
        tmp_path: Path) -> None:
    report = tmp_path / "planner.json"
    endpoint = loopback_endpoint(free_loopback_port())
    proc = _cli("node", "planner", "--scenario", "line", "--connect", endpoint,
                "--duration", "1", "--report", str(report))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert f"no router on {endpoint}; started one there" in err
    seen = json.loads(report.read_text())
    assert seen["role"] == "planner" and seen["knots"] > 10 and seen["plan_time_s"] > 0
    assert seen["requests_answered"] == 0
    assert "planner: planned" in err


@pytest.mark.parametrize(("argv", "message"), [
    (["node", "planner", "--out", "X"], "--out: only the simulator records a run"),
    (["node", "simulator", "--overwrite"], "--overwrite: only with --out DIR"),
])
def test_recording_options_refused_where_they_do_not_apply(
        argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []  # nothing created


def test_lockstep_is_hidden_in_usage_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["node", "--help"])
    out = capsys.readouterr().out
    assert "--lockstep" not in out and "--run-dir" not in out
    assert "--out DIR" in out


def test_a_wall_clock_simulator_with_out_records_log_and_metrics(tmp_path: Path) -> None:
    endpoint = loopback_endpoint(free_loopback_port())
    out = tmp_path / "run"
    planner = _cli("node", "planner", "--scenario", "line", "--connect", endpoint,
                   "--duration", "60")
    try:
        sim = _cli("node", "simulator", "--scenario", "line", "--connect", endpoint,
                   "--duration", "2", "--out", str(out))
        _, err = sim.communicate(timeout=120)
        assert sim.returncode == 0, err
    finally:
        planner.terminate()
        planner.communicate(timeout=30)
    assert f"simulator: recorded the run in {out}/" in err
    names = {p.name for p in out.iterdir()}
    assert {"log.mcap", "metrics.json", "timeseries.csv", "events.json"} <= names
    assert "log.partial.mcap" not in names
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["plan_time_s"] > 0 and metrics["wall_time_s"] > 1.5
    log = read_log(out / "log.mcap")
    assert log.metadata["flatfloor.run"]["clock"] == "wall"
    assert log.metadata["flatfloor.run"]["status"] == "complete"
    truth = log.topics["/truth/state"].messages
    assert len(truth) >= 15  # 2 s at the controller's 10 Hz
    assert len(log.topics["/planner/trajectory"].messages) == 1
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert len(rows) - 1 >= 15
    # the folder is built whole: a second recording into it is refused without --overwrite
    proc = _cli("node", "simulator", "--scenario", "line", "--connect", endpoint,
                "--duration", "1", "--out", str(out))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "--overwrite" in err
