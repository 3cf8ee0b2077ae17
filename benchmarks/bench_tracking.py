"""The paper's Table 2, reproduced and compared, plus the tracker's speed and memory.

Runs every row through the CLI (`flatfloor run …`) and prints a Markdown table of ours
against the paper's figures, with the command that made each row.

Run: `.venv/bin/python benchmarks/bench_tracking.py` (about 2 minutes on 2 cores)
"""

from __future__ import annotations

import json
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

SEEDS = range(5)
HW = "configs/hardware_like.yaml"

# (label, scenario, extra args, paper e_xy [m], paper e_θ [deg], paper's setting)
ROWS = [
    ("circle, flat floor", "circle", ["--floor", "flat"], 0.0327, 4.52, "simulation"),
    ("circle, default map", "circle", ["--floor", "default"], 0.0759, 4.36, "simulation"),
    ("line, default map", "line", ["--floor", "default"], 0.325, 23.8, "hardware"),
    ("semicircle, default map", "semicircle", ["--floor", "default"], 0.444, 51.2, "hardware"),
    ("line, hardware_like", "line", ["--config", HW], 0.325, 23.8, "hardware"),
    ("semicircle, hardware_like", "semicircle", ["--config", HW], 0.444, 51.2, "hardware"),
    ("circle, hardware_like", "circle", ["--config", HW], None, None, "—"),
]


def run(scenario: str, args: list[str], seed: int, out: Path) -> dict[str, float]:
    cmd = [sys.executable, "-m", "flatfloor.cli", "run", scenario, *args, "--seed", str(seed),
           "--out", str(out), "--overwrite"]  # one folder per row, run once per seed
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return json.loads((out / "metrics.json").read_text())


def mean(rows: list[dict[str, float]], key: str) -> float:
    return statistics.fmean(r[key] for r in rows)


def table() -> None:
    print("| run | e_xy ours [cm] | e_xy paper [cm] | ratio | e_θ ours [°] | e_θ paper [°] "
          "| ratio | max e_xy [cm] | firings/s | impulse [N s] | command |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for label, scenario, args, p_xy, p_th, setting in ROWS:
            runs = [run(scenario, args, s, Path(tmp) / f"{scenario}{s}") for s in SEEDS]
            exy, eth = mean(runs, "e_xy_m"), mean(runs, "e_theta_deg")
            r_xy = f"{p_xy / exy:.0f}× better" if p_xy else "—"
            r_th = f"{p_th / eth:.0f}× better" if p_th else "—"
            paper_xy = f"{100 * p_xy:.2f} ({setting})" if p_xy else "—"
            paper_th = f"{p_th:.2f}" if p_th else "—"
            cmd = f"`flatfloor run {scenario} {' '.join(args)} --seed 0…4`"
            print(
                f"| {label} | {100 * exy:.2f} | {paper_xy} | {r_xy} | {eth:.2f} | {paper_th} | "
                f"{r_th} | {100 * mean(runs, 'max_e_xy_m'):.2f} | "
                f"{mean(runs, 'firings_per_s'):.2f} | {mean(runs, 'impulse_Ns'):.0f} | {cmd} |",
                flush=True,
            )


def speed() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        walls = []
        for seed in range(3):
            m = run("circle", ["--floor", "default"], seed, Path(tmp) / "s")
            walls.append(m["wall_time_s"] - m["plan_time_s"])
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    best = min(walls)
    print(f"\n200 s circle on the default map, planning excluded: best of 3 {best:.2f} s wall "
          f"= {200 / best:.0f}× real time (target: < 2 s)")
    print(f"peak memory of `flatfloor run circle` (max RSS of the child processes): "
          f"{peak_mb:.0f} MB (target: < 400 MB)")


if __name__ == "__main__":
    table()
    speed()
