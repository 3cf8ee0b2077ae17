"""Long runs and faults: peak memory against simulated time, and the tracking error with one
thruster failed against none failed on the circle.

Run: `.venv/bin/python benchmarks/bench_long.py` (about 3 minutes on 2 cores)
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

MEASURE = """
import resource, sys, time
from flatfloor.cli import main
t = time.perf_counter()
rc = main(sys.argv[1:])
wall = time.perf_counter() - t
print(rc, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, wall)
"""


def run(args: list[str]) -> tuple[float, float, dict]:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-c", MEASURE, "run", "circle", "--quiet", "--out", tmp, *args]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode:
            raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr}")
        rc, peak_mb, wall = proc.stdout.split()[-3:]
        metrics = json.loads((Path(tmp) / "metrics.json").read_text())
        log = Path(tmp) / "log.mcap"
        metrics["log_mb"] = log.stat().st_size / 1e6 if log.exists() else float("nan")
    return float(peak_mb), float(wall), metrics


def memory() -> None:
    print("| simulated | laps | peak memory [MB] | growth vs 1 min | wall [s] | e_xy [cm] "
          "| log [MB] |")
    print("|---|---|---|---|---|---|---|")
    base = None
    for minutes in (1, 10, 120):
        laps = max(1, round(minutes * 60 / 200))
        peak, wall, m = run(["--floor", "default", "--set", f"scenario.laps={laps}",
                             "--set", f"scenario.duration={minutes * 60}"])
        base = base or peak
        print(f"| {minutes} min | {laps} | {peak:.0f} | {peak / base:.2f}× | {wall:.1f} | "
              f"{100 * m['e_xy_m']:.2f} | {m['log_mb']:.1f} |", flush=True)


def failed_thruster() -> None:
    print("\n| circle, default map, seeds 0–4 | e_xy [cm] | e_θ [°] | firings/s | ratio e_xy |")
    print("|---|---|---|---|---|")
    rows = {}
    for label, extra in (("no thruster failed", []),
                         ("thruster 0 failed", ["--set", "plant.failed_thrusters=[0]"]),
                         ("thruster 2 failed", ["--set", "plant.failed_thrusters=[2]"])):
        ms = [run(["--floor", "default", "--seed", str(s), *extra])[2] for s in range(5)]
        exy = sum(m["e_xy_m"] for m in ms) / 5
        eth = sum(m["e_theta_deg"] for m in ms) / 5
        fps = sum(m["firings_per_s"] for m in ms) / 5
        rows[label] = exy
        ratio = exy / rows["no thruster failed"]
        print(f"| {label} | {100 * exy:.2f} | {eth:.2f} | {fps:.2f} | {ratio:.2f}× |", flush=True)


if __name__ == "__main__":
    memory()
    failed_thruster()
