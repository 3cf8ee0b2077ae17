"""A run killed with SIGKILL leaves a log that reads back up to its last chunk and says so."""

import json
import os
import signal
import subprocess
import sys
import time

from flatfloor.cli import main


def test_sigkilled_run_leaves_a_readable_partial_log(tmp_path, capsys):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "flatfloor.cli", "run", "circle", "--floor", "flat", "--quiet",
         "--set", "scenario.laps=20", "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    partial = out / "log.partial.mcap"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            if partial.exists() and partial.stat().st_size > 1_500_000:  # a few chunks
                break
            assert proc.poll() is None, "the run ended before it could be killed"
            time.sleep(0.1)
        else:
            raise AssertionError("the log did not grow")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not (out / "log.mcap").exists()  # the complete name only for a finished run
    report = tmp_path / "report"
    assert main(["report", str(partial), "--out", str(report)]) == 0
    said = capsys.readouterr()
    assert "did not finish" in said.out + said.err
    metrics = json.loads((report / "metrics.json").read_text())
    assert 10.0 < metrics["duration_s"] < 20 * 200.0
    assert metrics["e_xy_m"] < 0.02
