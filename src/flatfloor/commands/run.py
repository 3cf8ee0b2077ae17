"""``flatfloor run SCENARIO``: run a scenario and write its outputs.

Outputs (docs/design.md §7): ``metrics.json``, ``timeseries.csv``, ``events.json``, ``log.mcap``
(every topic, ROS 2 encoding; written as the run goes, as ``log.partial.mcap`` until the run
is complete) and ``report.html`` (its plots drawn in the browser); with ``--figures`` also
``figures/*.png`` (matplotlib; ``flatfloor figures LOG.mcap`` draws them later, in any
format). ``--live`` streams the run to Foxglove.
On a terminal a progress bar shows on runs longer than a second (stderr; ``--quiet`` turns it
and the summary table off).

This module is imported to build the command line: like every command, it imports the
scientific stack (numpy, pydantic, CasADi …) only in the function that runs the command, so
``flatfloor --help`` and a mistyped option answer at once.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flatfloor.config import Config

PROGRESS_AFTER_S = 1.0


def add_run_output_options(p: argparse.ArgumentParser) -> None:
    """The options of ``flatfloor run`` about what it shows and writes: ``--figures``,
    ``--live``, ``--quiet``."""
    p.add_argument("--figures", action="store_true",
                   help="also draw figures/*.png with matplotlib (the report draws its plots "
                        "in the browser without them; later: flatfloor figures LOG.mcap)")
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
    from rich.console import Console  # rich only when a summary is printed
    from rich.markup import escape
    from rich.table import Table

    from flatfloor.io.report import PAPER_TABLE2, paper_column

    col = paper_column(scenario, cfg.floor.map)
    paper = PAPER_TABLE2[col] if col is not None else None
    heading = f"[bold]flatfloor run {escape(scenario)}[/bold] · floor {escape(cfg.floor.map)}" \
        f" · seed {cfg.seed}"
    if paper is not None:
        heading += f" · paper column: Table 2, {escape(paper['label'].lower())}"
    table = Table()
    table.add_column("metric", no_wrap=True)
    table.add_column("this run", justify="right", style="bold", no_wrap=True)
    if paper is not None:
        table.add_column("paper", justify="right", style="dim", no_wrap=True)
    rows = (("e_x_m", "e_x [cm]", 100), ("e_y_m", "e_y [cm]", 100),
            ("e_xy_paper_m", "e_|x,y| = √(e_x² + e_y²) [cm]", 100),
            ("e_xy_m", "e_xy = mean ‖e‖ [cm]", 100),
            ("e_theta_deg", "e_θ [°]", 1), ("max_e_xy_m", "max e_xy [cm]", 100),
            ("firings_per_s", "firings [1/s]", 1), ("impulse_Ns", "impulse [N s]", 1),
            ("impulse_ratio", "impulse / least impulse", 1),
            ("valve_open_s", "valve-open time [s]", 1), ("gas_used_kg", "gas used [g]", 1000),
            ("endurance_s", "endurance at this use [s]", 1),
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


def default_out(scenario: str) -> Path:
    """The output folder of a run without ``--out``: a new ``out/SCENARIO-YYYYmmdd-HHMMSS``
    (with ``-2``, ``-3``, … if that exists), so that runs never replace each other."""
    stem = f"out/{scenario}-{time.strftime('%Y%m%d-%H%M%S')}"
    out, k = Path(stem), 1
    while out.exists():
        k += 1
        out = Path(f"{stem}-{k}")
    return out


def run_overrides(args: argparse.Namespace) -> list[str]:
    """The ``--set`` overrides of a run's command line: ``--set``, ``--floor``, ``--seed``,
    ``--runtime``, ``--realtime``."""
    overrides = list(args.set or [])
    if args.floor is not None:
        overrides.append(f"floor.map={args.floor}")
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if getattr(args, "runtime", None):
        overrides.append(f"sim.runtime.type={args.runtime}")
    if getattr(args, "realtime", False):
        overrides.append("sim.runtime.realtime=true")
    from flatfloor.commands.node import ros2_overrides

    return overrides + ros2_overrides(args) + scenario_file_overrides(args)


def scenario_file_overrides(args: argparse.Namespace) -> list[str]:
    """``run mission FILE.yaml`` → ``scenario.mission_file``, ``run track --trajectory FILE``
    → ``scenario.trajectory_file`` (the path as given, quoted so YAML keeps it text); a file
    given to another scenario is a one-line error."""
    import json

    from flatfloor.errors import FlatfloorError
    from flatfloor.paths import check_path

    out = []
    for attr, scenario, key, what in (
        ("mission_file", "mission", "scenario.mission_file", "FILE.yaml"),
        ("trajectory", "track", "scenario.trajectory_file", "--trajectory"),
    ):
        path = getattr(args, attr, None)
        if path is None:
            continue
        if args.scenario != scenario:
            raise FlatfloorError(f"{what}: only flatfloor run {scenario} takes it, not "
                                 f"{args.scenario}")
        out.append(f"{key}={json.dumps(str(check_path(path, what)))}")
    return out


def run_run(args: argparse.Namespace) -> int:
    """``flatfloor run``: describe the run (every check), then record it into ``--out``."""
    from flatfloor.analysis.figure_worker import FigureWorker
    from flatfloor.config import load_config
    from flatfloor.io.folder import OutputFolder, check_path
    from flatfloor.running.description import describe
    from flatfloor.running.record import LOG_NAME, record, write_views
    from flatfloor.sim.floor import load_floor

    out = check_path(args.out, "--out") if args.out else default_out(args.scenario)
    cfg = load_config(args.config or [], run_overrides(args))
    desc = describe(args.scenario, cfg, config_files=args.config or ())
    floor = load_floor(cfg.floor)
    quiet = bool(getattr(args, "quiet", False))
    progress = Progress(desc.duration_s, args.scenario,
                        enabled=not quiet and sys.stderr.isatty())
    live = None

    def on_sample(t_ns: int) -> None:
        progress.update(t_ns)
        if live is not None:
            live.pace(t_ns)

    with OutputFolder(out, f"run {args.scenario}", overwrite=args.overwrite) as folder:
        if getattr(args, "live", False):
            from flatfloor.io.live import LiveView  # needs the optional 'live' extra

            live = LiveView(port=args.live_port, speed=args.live_speed)
            live.advertise_all()
            print(f"live view: {live.url} (Foxglove: Open connection → Foxglove WebSocket; "
                  "layout configs/foxglove_layout.json)", file=sys.stderr)
        # the figures' process: it imports matplotlib while the run goes (None: in-process)
        figures = bool(getattr(args, "figures", False))
        figure_worker = FigureWorker.start() if figures else None
        try:
            run = record(desc, folder.building, floor=floor,
                         sinks=[live] if live is not None else [],
                         on_sample=on_sample if progress.enabled or live is not None else None,
                         figure_worker=figure_worker)
        finally:
            progress.stop()
            if live is not None:
                live.close()
        write_views(run, folder.building, figure_worker, label=folder.path.name,
                    source=out / LOG_NAME, figures=figures)
        folder.commit()
    written = ["metrics.json", "timeseries.csv", "events.json", LOG_NAME,
               *(["figures/*.png"] if figures else []), "report.html"]
    if quiet:
        return 0
    print_summary(args.scenario, cfg, run.outcome.metrics, out, written)
    events = run.events
    if events:
        print(f"{len(events)} events (faults, saturation, …) in {out}/events.json; first: "
              f"t={events[0]['t']:.1f} s {events[0]['source']}: {events[0]['event']}")
    return 0
