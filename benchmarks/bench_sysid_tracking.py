"""Tracking with the identified model against the nominal one, on random plants.

For each plant of ``bench_sysid.py``'s dispersions (the same draws): ``flatfloor run sysid``,
``flatfloor identify``, then the line and the semicircle flown by ``paper_tracker`` and by the
default tracker, each with the nominal ``platform:`` (the peer) and with the identified
``platform:`` (``identified.yaml``'s platform section; the truth plant stays the random one).

Run: ``.venv/bin/python benchmarks/bench_sysid_tracking.py [N_PLANTS]`` (default 3, about
6 minutes on 2 cores)
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sysid import CLI, draw  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TRACKERS = {"paper_tracker": ["--config", str(ROOT / "configs" / "paper_tracker.yaml")],
            "default": []}
SCENARIOS = ("line", "semicircle")
FLOOR = {"map": "default", "height_range": 0.0008, "contact": "pads"}


def _run(args: list[str]) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as d:
        proc = subprocess.run([*CLI, "run", *args, "--quiet", "--out", d], capture_output=True,
                              text=True)
        if proc.returncode:
            raise SystemExit(f"flatfloor run {' '.join(args)}:\n{proc.stderr[-1500:]}")
        return json.loads((Path(d) / "metrics.json").read_text())


def plant(seed: int, root: str) -> dict[str, Any]:
    work = Path(root) / f"plant{seed}"
    work.mkdir()
    cfg = work / "plant.yaml"
    cfg.write_text(yaml.safe_dump({"plant": draw(seed), "floor": FLOOR, "seed": seed},
                                  sort_keys=False))
    sysid = subprocess.run([*CLI, "run", "sysid", "--config", str(cfg), "--quiet", "--out",
                            str(work / "sysid")], capture_output=True, text=True)
    assert sysid.returncode == 0, sysid.stderr[-1500:]
    ident = subprocess.run([*CLI, "identify", str(work / "sysid" / "log.mcap"), "--quiet",
                            "--out", str(work / "id")], capture_output=True, text=True)
    assert ident.returncode == 0, ident.stderr[-1500:]
    identified = yaml.safe_load((work / "id" / "identified.yaml").read_text())
    model = work / "identified_platform.yaml"
    model.write_text(yaml.safe_dump({"platform": identified["platform"]}, sort_keys=False))
    out: dict[str, Any] = {"seed": seed}
    for tracker, extra in TRACKERS.items():
        for scenario in SCENARIOS:
            base = [scenario, "--config", str(cfg), *extra]
            out[(tracker, scenario, "nominal")] = _run(base)
            out[(tracker, scenario, "identified")] = _run([*base, "--config", str(model)])
    return out


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    with tempfile.TemporaryDirectory() as root, ProcessPoolExecutor(2) as pool:
        results = list(pool.map(plant, range(n), [root] * n))
    print(f"## {n} random plants: the nominal model (peer) against the identified one\n")
    print("| tracker | scenario | plant | e_xy_paper nominal → identified [cm] | ratio "
          "| impulse nominal → identified [N s] | ratio |")
    print("|---|---|---|---|---|---|---|")
    for tracker in TRACKERS:
        for scenario in SCENARIOS:
            for r in results:
                a, b = r[(tracker, scenario, "nominal")], r[(tracker, scenario, "identified")]
                ea, eb = a["e_xy_paper_m"], b["e_xy_paper_m"]
                ia, ib = a["impulse_Ns"], b["impulse_Ns"]
                print(f"| {tracker} | {scenario} | {r['seed']} | {100 * ea:.2f} → "
                      f"{100 * eb:.2f} | {ea / eb:.2f}× | {ia:.0f} → {ib:.0f} | "
                      f"{ia / ib:.2f}× |")


if __name__ == "__main__":
    main()
