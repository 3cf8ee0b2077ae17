"""``flatfloor run SCENARIO``: run a scenario and write its outputs.

Outputs (DESIGN §7): ``metrics.json``, ``timeseries.csv``, ``events.json``, ``log.mcap``
(every topic, ROS 2 encoding; written as the run goes, as ``log.partial.mcap`` until the run
is complete), ``figures/*.png`` and ``report.html``. ``--live`` streams the run to Foxglove.
On a terminal a progress bar shows on runs longer than a second (stderr; ``--quiet`` turns it
and the summary table off).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flatfloor.config import Config

LOG_NAME = "log.mcap"
PARTIAL_LOG_NAME = "log.partial.mcap"
PROGRESS_AFTER_S = 1.0


def add_run_output_options(p: argparse.ArgumentParser) -> None:
    """The options of ``flatfloor run`` about what it shows: ``--live``, ``--quiet``."""
    p.add_argument("--live", action="store_true",
                   help="stream the run to Foxglove (ws://127.0.0.1:PORT), paced to "
                        "--live-speed × real time (needs the 'live' extra)")
    p.add_argument("--live-port", type=int, default=8765, metavar="PORT",
                   help="port of the live view on 127.0.0.1 (default 8765)")
    p.add_argument("--live-speed", type=float, default=1.0, metavar="X",
                   help="simulated seconds per second in the live view (0: no pacing)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar and no summary table")


class Progress:
    """A rich progress bar on stderr that appears once a run has taken a second, if stderr
    is a terminal. ``update(t_ns)`` with the simulated time."""

    def __init__(self, duration_s: float, label: str, enabled: bool) -> None:
        self.duration_s = max(duration_s, 1e-9)
        self.label = label
        self.enabled = enabled
        self._start = time.perf_counter()
        self._next_check = 0.0
        self._bar: Any = None
        self._task: Any = None

    def update(self, t_ns: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now < self._next_check:
            return
        self._next_check = now + 0.05
        if self._bar is None:
            if now - self._start < PROGRESS_AFTER_S:
                return
            from rich.console import Console
            from rich.progress import BarColumn, TextColumn, TimeRemainingColumn
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(
                TextColumn("[bold]{task.description}"), BarColumn(),
                TextColumn("{task.completed:.0f}/{task.total:.0f} s simulated"),
                TimeRemainingColumn(), console=Console(stderr=True), transient=True,
            )
            self._bar.start()
            self._task = self._bar.add_task(self.label, total=self.duration_s)
        self._bar.update(self._task, completed=min(t_ns / 1e9, self.duration_s))

    def stop(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


def print_summary(scenario: str, cfg: Config, metrics: dict[str, Any], out: Path,
                  written: list[str]) -> None:
    """The summary table: the metrics beside the paper's comparable Table 2 column."""
    from rich.console import Console
    from rich.table import Table

    from flatfloor.io.report import PAPER_TABLE2, paper_column

    col = paper_column(scenario, cfg.floor.map)
    paper = PAPER_TABLE2[col] if col is not None else None
    from rich.markup import escape

    heading = f"[bold]flatfloor run {escape(scenario)}[/bold] · floor {escape(cfg.floor.map)}" \
        f" · seed {cfg.seed}"
    if paper is not None:
        heading += f" · paper column: Table 2, {escape(paper['label'].lower())}"
    table = Table()
    table.add_column("metric", no_wrap=True)
    table.add_column("this run", justify="right", style="bold", no_wrap=True)
    if paper is not None:
        table.add_column("paper", justify="right", style="dim", no_wrap=True)
    rows = (("e_x_m", "e_x [cm]", 100), ("e_y_m", "e_y [cm]", 100), ("e_xy_m", "e_xy [cm]", 100),
            ("e_theta_deg", "e_θ [°]", 1), ("max_e_xy_m", "max e_xy [cm]", 100),
            ("firings_per_s", "firings [1/s]", 1), ("impulse_Ns", "impulse [N s]", 1),
            ("valve_open_s", "valve-open time [s]", 1),
            ("wheel_saturated_s", "wheel saturated [s]", 1), ("duration_s", "duration [s]", 1),
            ("wall_time_s", "wall time [s]", 1), ("plan_time_s", "planning time [s]", 1))
    for key, label, scale in rows:
        v = metrics.get(key)
        cells = [escape(label), "–" if v is None else f"{v * scale:#.3g}".rstrip(".")]
        if paper is not None:
            p = paper.get(key)
            cells.append("" if p is None else f"{p * scale:#.3g}".rstrip("."))
        table.add_row(*cells)
    console = Console()
    console.print(heading)
    console.print(table)
    console.print(f"wrote {escape(str(out))}/: " + ", ".join(written), highlight=False)


def run_run(args: argparse.Namespace) -> int:
    from flatfloor.analysis.figure_worker import FigureWorker
    from flatfloor.analysis.recorder import KEEP_SAMPLES
    from flatfloor.config import config_to_dict, load_config
    from flatfloor.errors import FlatfloorError
    from flatfloor.io.mcap_log import McapLog, TopicLogger, start_metadata
    from flatfloor.io.outputs import (
        TimeseriesWriter,
        prepare_out_dir,
        write_json,
        write_timeseries,
    )
    from flatfloor.running.scenario import (
        check_start_on_floor,
        run_scenario,
        run_stream,
        scenario_duration,
    )
    from flatfloor.running.zenoh import NodeFailure
    from flatfloor.runtime.node import period_from_rate
    from flatfloor.sim.floor import load_floor

    overrides = list(args.set or [])
    if args.floor is not None:
        overrides.append(f"floor.map={args.floor}")
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    from flatfloor.commands.node import runtime_overrides

    overrides += runtime_overrides(args)
    cfg = load_config(args.config or [], overrides)
    check_start_on_floor(cfg)
    if args.scenario != "coast":  # the roles' implementations, before anything is written
        from flatfloor.control.roles import resolve_roles

        resolve_roles(cfg)
    elif cfg.sim.runtime.type == "zenoh":
        from flatfloor.errors import ConfigError

        raise ConfigError("sim.runtime.type: coast has no control nodes; run it in one process")
    floor = load_floor(cfg.floor)
    quiet = bool(getattr(args, "quiet", False))
    live = None
    if getattr(args, "live", False):
        from flatfloor.io.live import LiveView

        live = LiveView(port=args.live_port, speed=args.live_speed)
        live.advertise_all()
        print(f"live view: {live.url} (Foxglove: Open connection → Foxglove WebSocket; "
              "layout configs/foxglove_layout.json)", file=sys.stderr)
    out = prepare_out_dir(args.out)
    config = config_to_dict(cfg)

    partial = out / PARTIAL_LOG_NAME
    log = McapLog(partial)
    for name, data in start_metadata(config, args.scenario).items():
        log.add_metadata(name, data)
    progress = Progress(scenario_duration(args.scenario, cfg), args.scenario,
                        enabled=not quiet and sys.stderr.isatty())

    def on_sample(t_ns: int) -> None:
        progress.update(t_ns)
        if live is not None:
            live.pace(t_ns)

    logger = TopicLogger([log] if live is None else [log, live],
                         period_from_rate(cfg.controller.rate),
                         on_sample=on_sample if progress.enabled or live is not None else None)
    # In one process the samples stream to timeseries.csv, the metrics and a bounded keeper
    # as the run goes (memory does not grow with the run); a multi-process run hands over
    # every sample at its end.
    streamed = cfg.sim.runtime.type != "zenoh"
    csv = out / "timeseries.csv"
    stream = run_stream(args.scenario, cfg, keep=KEEP_SAMPLES,
                        timeseries=lambda n: TimeseriesWriter(csv, n, background=True),
                        consumers=[logger.log_reference])
    # the figures' process: it imports matplotlib while the run goes (None: in-process)
    figure_worker = FigureWorker.start()
    complete = False
    try:
        outcome = run_scenario(args.scenario, cfg, floor, on_tick=logger, stream=stream)
        if not streamed:
            logger.log_reference(outcome.result)
        logger.finish()
        m = outcome.metrics
        log.add_metadata("flatfloor.run", {
            "status": "complete", "scenario": args.scenario,
            "duration_s": repr(m["duration_s"]), "wall_time_s": repr(m["wall_time_s"]),
            "plan_time_s": repr(m["plan_time_s"]),
            "sample_period_s": repr(period_from_rate(cfg.controller.rate) / 1e9),
        })
        complete = True
    except NodeFailure as e:  # a node of a multi-process run was lost: keep what ran
        log.add_metadata("flatfloor.run", {"status": f"stopped ({e})"})
        log.close()
        if e.outcome is not None:
            write_timeseries(out / "timeseries.csv", e.outcome.result)
            write_json(out / "metrics.json", e.outcome.metrics)
            write_json(out / "events.json", e.outcome.result.meta.get("events", []))
        raise NodeFailure(f"{e}; what ran is in {out}", e.outcome, e.exit_status) from None
    except FlatfloorError:
        stream.abort()
        log.close()
        partial.unlink(missing_ok=True)  # a bad input leaves nothing half-written
        raise
    except BaseException as e:
        stream.abort()
        log.add_metadata("flatfloor.run", {"status": f"stopped ({type(e).__name__})"})
        log.close()
        print(f"flatfloor: the log of what ran is in {partial}", file=sys.stderr)
        raise
    finally:
        progress.stop()
        if live is not None:
            live.close()
        if not complete and figure_worker is not None:
            figure_worker.close()
    try:
        events = outcome.result.meta.get("events", [])
        log.add_metadata("flatfloor.events", {"json": json.dumps(events)})
        log.close()
        partial.replace(out / LOG_NAME)

        if streamed:
            stream.close()
        else:
            write_timeseries(out / "timeseries.csv", outcome.result)
        write_json(out / "metrics.json", outcome.metrics)
        write_json(out / "events.json", events)
        limit = cfg.plant.wheel_speed_limit
        if figure_worker is not None:
            paths = figure_worker.save(outcome.result, out / "figures", limit)
        else:
            from flatfloor.analysis.figures import save_figures

            paths = save_figures(outcome.result, out / "figures", limit)
    finally:
        if figure_worker is not None:
            figure_worker.close()
    _write_report(args.scenario, cfg, config, outcome, out, paths, floor, log.counts())
    written = ["metrics.json", "timeseries.csv", "events.json", LOG_NAME, "figures/*.png",
               "report.html"]
    if quiet:
        return 0
    print_summary(args.scenario, cfg, outcome.metrics, out, written)
    if events:
        print(f"{len(events)} events (faults, saturation, …) in {out}/events.json; first: "
              f"t={events[0]['t']:.1f} s {events[0]['source']}: {events[0]['event']}")
    return 0


def _write_report(scenario: str, cfg: Config, config: dict[str, Any], outcome: Any, out: Path,
                  figures: list[Path], floor: Any, topics: dict[str, tuple[str, int]]
                  ) -> None:
    from flatfloor.io.mcap_log import versions
    from flatfloor.io.report import ReportRun, geometry_of, write_report

    info = {**versions(), "scenario": scenario, "seed": str(cfg.seed),
            "source": str(out / LOG_NAME), "truth": "/truth/state"}
    run = ReportRun(out.resolve().name or scenario, outcome.result, outcome.metrics, config,
                    info, geometry_of(config), figures={p.stem: p for p in figures},
                    floor=floor, topics=topics)
    write_report([run], out)
