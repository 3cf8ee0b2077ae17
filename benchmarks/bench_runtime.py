"""The multi-process runtime against the in-process one (issue 5).

1. The 200 s circle (default floor map, seed 0) in one process and over Zenoh in lock-step:
   the two runs must be the same bit for bit (every timeseries value, every metric but the
   wall times); the per-tick overhead of the Zenoh runtime is the difference of the two runs'
   tick loops (after start-up and planning) divided by the ticks.
2. A 60 s run at 10 Hz over Zenoh paced to the wall clock (``--realtime``): the deadline
   misses of each node.

Run: ``.venv/bin/python benchmarks/bench_runtime.py`` (about a minute and a half on 2 cores;
``--quick`` for a 60 s circle and a 20 s real-time run).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from machine import describe_machine

from flatfloor.config import load_config
from flatfloor.io.outputs import timeseries_table
from flatfloor.running.execute import run_scenario
from flatfloor.running.zenoh_node import summarize_deadlines

WALL_KEYS = ("wall_time_s", "plan_time_s")


def inproc(sets: list[str]) -> tuple[dict, np.ndarray, float, int]:
    """Metrics, timeseries table, tick-loop wall time [s] and ticks of an in-process run."""
    cfg = load_config([], sets)
    marks: list[float] = []

    def on_tick(t_ns: int, executor: object) -> None:
        marks.append(time.perf_counter())

    out = run_scenario("circle", cfg, on_tick=on_tick)
    return out.metrics, timeseries_table(out.result), marks[-1] - marks[0], len(marks) - 1


def zenoh(sets: list[str]) -> tuple[dict, np.ndarray, float, int, dict]:
    cfg = load_config([], [*sets, "sim.runtime.type=zenoh"])
    out = run_scenario("circle", cfg)
    rt = out.result.meta["runtime"]
    return out.metrics, timeseries_table(out.result), rt["run_wall_s"], rt["ticks"], rt


def machine() -> str:
    import zenoh as z

    return describe_machine(f"eclipse-zenoh {getattr(z, '__version__', '1.x')}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    duration = "60" if args.quick else "200"
    base = ["floor.map=default", "seed=0"]
    if args.quick:
        base.append(f"scenario.duration={duration}")

    print(f"machine: {machine()}\n")
    m_in, ts_in, loop_in, ticks_in = inproc(base)
    wall_in = m_in["wall_time_s"]
    m_z, ts_z, loop_z, ticks_z, rt = zenoh(base)
    same_ts = ts_in.shape == ts_z.shape and np.array_equal(ts_in, ts_z, equal_nan=True)
    same_m = {k: v for k, v in m_in.items() if k not in WALL_KEYS} == {
        k: v for k, v in m_z.items() if k not in WALL_KEYS}
    print(f"## circle {duration} s, default floor, seed 0: in-process vs Zenoh lock-step\n")
    print("| | in-process | Zenoh (5 processes) |")
    print("|---|---|---|")
    print(f"| ticks (10 Hz) | {ticks_in} | {ticks_z} |")
    print(f"| tick loop [s] | {loop_in:.2f} | {loop_z:.2f} |")
    print(f"| per tick [ms] | {1e3 * loop_in / ticks_in:.3f} | {1e3 * loop_z / ticks_z:.3f} |")
    print(f"| whole run, wall [s] (start-up, planning, loop) | {wall_in:.2f} | "
          f"{m_z['wall_time_s']:.2f} |")
    print(f"| e_xy [m] | {m_in['e_xy_m']!r} | {m_z['e_xy_m']!r} |")
    print(f"| e_θ [°] | {m_in['e_theta_deg']!r} | {m_z['e_theta_deg']!r} |")
    print(f"\nper-tick overhead of the Zenoh runtime: "
          f"{1e3 * (loop_z / ticks_z - loop_in / ticks_in):.3f} ms")
    print(f"same timeseries bit for bit: {same_ts}; same metrics (but wall times): {same_m}")
    steps = {k: v for k, v in rt["deadlines"].items()}
    print("mean step per node [ms]: " + ", ".join(
        f"{k} {1e3 * v.get('mean_step_s', 0):.3f}" for k, v in steps.items()))

    rt_duration = "20" if args.quick else "60"
    cfg = load_config([], ["floor.map=default", "seed=0", f"scenario.duration={rt_duration}",
                           "sim.runtime.type=zenoh", "sim.runtime.realtime=true"])
    t0 = time.perf_counter()
    out = run_scenario("circle", cfg)
    wall = time.perf_counter() - t0
    rt = out.result.meta["runtime"]
    print(f"\n## {rt_duration} s at 10 Hz over Zenoh, --realtime\n")
    print(f"ticks {rt['ticks']}, tick loop {rt['run_wall_s']:.2f} s (whole run {wall:.1f} s)")
    print("deadline misses (misses/steps, longest step): "
          f"{summarize_deadlines(rt['deadlines'])}")
    late = [d.get("worst_late_s", 0.0) for d in rt["deadlines"].values()]
    print(f"worst lateness past a deadline: {1e3 * max(late):.2f} ms")
    mean_steps = [d.get("mean_step_s", 0.0) for d in rt["deadlines"].values()]
    print(f"mean step over the nodes: {1e3 * statistics.fmean(mean_steps):.3f} ms")


if __name__ == "__main__":
    main()
