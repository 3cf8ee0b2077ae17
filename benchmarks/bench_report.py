"""Logs and report: logging overhead of a run, log size, report generation time.

Measured on the 200 s ``circle`` on the default floor (2001 controller ticks):

- logging overhead: the run with the MCAP logger against the same run without, interleaved,
  best of ``--repeat``;
- log size per simulated minute;
- ``flatfloor report`` on the 200 s log (read + rebuild, figures, HTML), against two peers
  measured in the same process: the run itself, and reading the same log with the ``mcap``
  package and mcap_ros2's decoder (every message decoded, nothing else).

Usage: ``.venv/bin/python benchmarks/bench_report.py [--repeat N]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from machine import describe_machine


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    from flatfloor.config import config_to_dict, load_config
    from flatfloor.io.mcap_log import McapLog, TopicLogger, read_log, start_metadata
    from flatfloor.io.report import run_from_log, write_report
    from flatfloor.running.execute import run_scenario
    from flatfloor.runtime.node import period_from_rate
    from flatfloor.sim.floor import load_floor

    cfg = load_config([], ["floor.map=default"])
    floor = load_floor(cfg.floor)
    period = period_from_rate(cfg.controller.rate)
    tmp = Path(tempfile.mkdtemp(prefix="bench_report_"))
    run_scenario("circle", cfg, floor)  # warm up numba, CasADi

    plain, logged = [], []
    log_path = tmp / "log.mcap"
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        run_scenario("circle", cfg, floor)
        plain.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        log = McapLog(log_path)
        for name, data in start_metadata(config_to_dict(cfg), "circle").items():
            log.add_metadata(name, data)
        logger = TopicLogger([log], period)
        outcome = run_scenario("circle", cfg, floor, on_tick=logger)
        logger.finish()
        m = outcome.metrics
        log.add_metadata("flatfloor.run", {"status": "complete", "scenario": "circle",
                                           "duration_s": repr(m["duration_s"]),
                                           "wall_time_s": repr(m["wall_time_s"]),
                                           "plan_time_s": repr(m["plan_time_s"])})
        log.close()
        logged.append(time.perf_counter() - t0)
    # the logger's own time, without the run's noise: replay the ticks' hook calls
    hook_time = _hook_time(cfg, floor, period, tmp / "hook.mcap", args.repeat)
    size = log_path.stat().st_size
    sim_min = m["duration_s"] / 60.0
    n_msgs = sum(len(td.messages) for td in read_log(log_path).topics.values())

    def ours_read():
        return read_log(log_path)

    def mcap_read():
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        n = 0
        with open(log_path, "rb") as f:
            for _ in make_reader(f, decoder_factories=[DecoderFactory()]
                                 ).iter_decoded_messages():
                n += 1
        return n

    def report():
        run = run_from_log(log_path)
        write_report([run], tmp / "report")
        return run

    def rebuild():
        return run_from_log(log_path)

    t_read, _ = _best(ours_read, args.repeat)
    t_peer, n_peer = _best(mcap_read, args.repeat)
    t_rebuild, _ = _best(rebuild, args.repeat)
    t_report, _ = _best(report, max(2, args.repeat // 2))
    t_run = min(logged)

    print(f"machine: {describe_machine()}")
    print()
    print("| measure (200 s circle, default floor) | value |")
    print("|---|---|")
    print(f"| run without log, best of {args.repeat} | {min(plain):.3f} s |")
    print(f"| run with log, best of {args.repeat} | {t_run:.3f} s |")
    print(f"| difference of the bests (noisy) | {t_run - min(plain):+.3f} s |")
    print(f"| logger's own CPU time in the run (hook calls + file), best of {args.repeat} | "
          f"{hook_time:.3f} s |")
    print(f"| messages in the log | {n_msgs} (+ {n_peer - n_msgs} views: /tf, /planner/path) |")
    print(f"| log size | {size / 1e6:.2f} MB = {size / 1e6 / sim_min:.2f} MB per simulated "
          "minute |")
    print(f"| read + decode the log: ours (`read_log`) | {t_read:.3f} s |")
    print(f"| read + decode the log: peer, `mcap` + mcap_ros2 decoder | {t_peer:.3f} s "
          f"(ours {t_peer / t_read:.1f}× faster) |")
    print(f"| rebuild the run from the log (`run_from_log`) | {t_rebuild:.3f} s |")
    print(f"| `flatfloor report` (rebuild, 6 figures, report.html) | {t_report:.3f} s |")
    print(f"| report / run (the run itself as peer) | {t_report / t_run:.2f} |")


def _hook_time(cfg, floor, period, path, repeat) -> float:
    from flatfloor.io.mcap_log import McapLog, TopicLogger
    from flatfloor.running.execute import run_scenario

    best = float("inf")
    for _ in range(repeat):
        log = McapLog(path)
        logger = TopicLogger([log], period)
        spent = [0.0]

        # CPU time of this process: what other jobs on the machine take is not counted
        def hook(t_ns, ex, logger=logger, spent=spent):
            t0 = time.process_time()
            logger(t_ns, ex)
            spent[0] += time.process_time() - t0

        run_scenario("circle", cfg, floor, on_tick=hook)
        t0 = time.process_time()
        logger.finish()
        log.close()
        spent[0] += time.process_time() - t0
        best = min(best, spent[0])
    return best


if __name__ == "__main__":
    main()
