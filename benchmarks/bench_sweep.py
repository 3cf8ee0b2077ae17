"""Monte Carlo campaign throughput: runs per minute of the full circle campaign, local worker
processes against a Dask LocalCluster (on 127.0.0.1), same machine, same campaign, same run.

The campaign: the 200 s circle on the default floor map, N runs (default 12) dispersing the
plant's mass, each thruster's force scale and the sensor-noise seed; success e_xy < 5 cm.
Both backends get the same number of workers (default: the usable cores) with one thread
each. Runs per minute count the whole campaign call (worker start-up, every run, journaling;
figures off); the Dask cluster's own start-up is timed separately. The rounds alternate the
backends and the best round counts (a shared machine's load varies); the CPU time per run
(the worker's own, insensitive to other jobs) gives the contention-free steady state; the
first run of each worker process is the costly one (imports, compiled kernels, NLP build).
The two per-run tables must agree byte for byte (wall-time columns aside), which the script
checks.

Run: `.venv/bin/python benchmarks/bench_sweep.py [--runs N] [--workers W] [--rounds R]`
(about two minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from machine import describe_machine

from flatfloor.campaign import (
    Campaign,
    CampaignReport,
    DaskBackend,
    LocalBackend,
    run_campaign,
)
from flatfloor.campaign.backends import default_workers

DISPERSE = ["plant.mass=normal(221.67,5)", "plant.thruster_force_scale=normal(1,0.03)", "seed"]


def deterministic(path: Path) -> list[str]:
    return [line.rsplit(",", 2)[0] for line in path.read_text().splitlines()]


def local_round(campaign: Campaign, out: Path, workers: int) -> tuple[float, CampaignReport]:
    t0 = time.perf_counter()
    rep = run_campaign(campaign, out, backend=LocalBackend(workers), figures=False, fresh=True)
    return time.perf_counter() - t0, rep


def dask_round(campaign: Campaign, out: Path, workers: int) -> tuple[float, float, CampaignReport]:
    from distributed import LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster:
        t_cluster = time.perf_counter() - t0
        t0 = time.perf_counter()
        rep = run_campaign(campaign, out, backend=DaskBackend(cluster.scheduler_address),
                           figures=False, fresh=True)
        return t_cluster, time.perf_counter() - t0, rep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12)
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--rounds", type=int, default=2,
                    help="alternate local and Dask this many times; the best round counts")
    args = ap.parse_args()
    campaign = Campaign.from_text("circle", args.runs, DISPERSE, ["e_xy_m<0.05"], seed=1,
                                  overrides=["floor.map=default"])
    load = os.getloadavg()[0]  # before we start: what else the machine is doing
    times: dict[str, list[float]] = {"local processes": [], "Dask LocalCluster": []}
    walls: dict[str, list[float]] = {k: [] for k in times}
    cpus: dict[str, list[float]] = {k: [] for k in times}
    cluster_start: list[float] = []
    reports: dict[str, CampaignReport] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.rounds):
            t, rep = local_round(campaign, Path(tmp) / "local", args.workers)
            times["local processes"].append(t)
            reports["local processes"] = rep
            tc, t, rep = dask_round(campaign, Path(tmp) / "dask", args.workers)
            cluster_start.append(tc)
            times["Dask LocalCluster"].append(t)
            reports["Dask LocalCluster"] = rep
            for name, r in reports.items():
                walls[name] += [x.metrics["wall_time_s"] for x in r.table.records]
                cpus[name] += [x.cpu_s for x in r.table.records]
        same = deterministic(Path(tmp) / "local" / "runs.csv") == \
            deterministic(Path(tmp) / "dask" / "runs.csv")

    print(f"machine: {describe_machine()}, load average {load:.2f} at start; "
          f"{args.runs} runs of the 200 s circle, default map, {args.workers} workers × 1 "
          f"thread, {args.rounds} alternating rounds")
    print(f"Dask LocalCluster start-up: {min(cluster_start):.2f} s best (not counted below)")
    print("| backend | campaign wall time, best / each round [s] | runs per minute (best) "
          "| run wall time, median / min [s] | run CPU time, median / first [s] "
          "| success rate |")
    print("|---|---|---|---|---|---|")
    for name, ts in times.items():
        each = ", ".join(f"{t:.1f}" for t in ts)
        rate = reports[name].summary["success_rate"]
        w, c = walls[name], cpus[name]
        print(f"| {name} | {min(ts):.1f} / {each} | {60 * args.runs / min(ts):.1f} "
              f"| {statistics.median(w):.2f} / {min(w):.2f} "
              f"| {statistics.median(c):.2f} / {max(c):.2f} | {rate:.0%} |")
    steady = statistics.median(c for cs in cpus.values() for c in cs)
    print(f"steady state without contention (workers × 60 s / median run CPU time): "
          f"{60 * args.workers / steady:.1f} runs per minute")
    print(f"per-run tables identical (wall-time columns aside): {same}")
    if not same:
        raise SystemExit("the two backends disagree")


if __name__ == "__main__":
    main()
