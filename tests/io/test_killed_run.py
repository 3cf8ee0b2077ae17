"""A run killed with SIGKILL leaves a log that reads back up to its last chunk and says so;
the next command on the same folder moves it to ``DIR.partial/`` and says so."""

import json
import os
import signal
import subprocess
import sys
import time

from flatfloor.cli import main


def test_sigkilled_run_leaves_a_readable_partial_log(tmp_path, capsys):
    out = tmp_path / "run"
    stderr = (tmp_path / "stderr.txt").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "flatfloor.cli", "run", "circle", "--floor", "flat", "--quiet",
         "--set", "scenario.laps=20", "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=stderr,
    )
    building = tmp_path / f".run.building-{proc.pid}"
    partial = building / "log.partial.mcap"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            if partial.exists() and partial.stat().st_size > 1_500_000:  # a few chunks
                break
            assert proc.poll() is None, (
                f"the run ended (status {proc.returncode}) before it could be killed: "
                f"{(tmp_path / 'stderr.txt').read_text()[-2000:]}")
            time.sleep(0.1)
        else:
            raise AssertionError("the log did not grow")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        stderr.close()
    assert not out.exists()  # the folder appears only when the run is complete
    assert not (building / "log.mcap").exists()
    # the next run on the folder finds what the killed one left, and keeps it beside
    assert main(["run", "line", "--quiet", "--out", str(out), "--set", "scenario.hold=0",
                 "--set", "scenario.line_to=[0.3, 1.5]", "--set", "scenario.line_duration=10"]) == 0
    said = capsys.readouterr()
    assert "was killed before it finished" in said.err and f"{out}.partial/" in said.err
    assert not building.exists() and (out / "log.mcap").exists()
    partial = tmp_path / "run.partial" / "log.partial.mcap"
    report = tmp_path / "report"
    assert main(["report", str(partial), "--out", str(report)]) == 0
    said = capsys.readouterr()
    assert "did not finish" in said.out + said.err
    metrics = json.loads((report / "metrics.json").read_text())
    assert 10.0 < metrics["duration_s"] < 20 * 200.0
    assert metrics["e_xy_m"] < 0.02


def test_repeated_laps_log_every_tick(tmp_path):
    from flatfloor.io.mcap_log import read_log

    out = tmp_path / "laps"
    assert main(["run", "circle", "--floor", "flat", "--quiet", "--out", str(out),
                 "--set", "scenario.states=6", "--set", "scenario.laps=4"]) == 0
    log = read_log(out / "log.mcap", topics=["/truth/state"])
    assert log.complete
    stamps = [m.stamp_ns for m in log.topics["/truth/state"].messages]
    ticks = {k * 100_000_000 for k in range(4 * 6 * 50 + 1)}  # 4 laps of 30 s at 10 Hz
    assert ticks <= set(stamps)
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["duration_s"] == 120.0 and metrics["e_xy_m"] < 0.01
