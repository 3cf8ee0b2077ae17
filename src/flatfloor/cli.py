"""The ``flatfloor`` command line. Heavy modules are imported only by the command that runs."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import traceback
from collections.abc import Sequence

from flatfloor.commands import add_overwrite
from flatfloor.scenarios import registry


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config", action="append", default=[], metavar="FILE.yaml",
        help="config file (repeatable; later files override earlier ones)",
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="override one config key, e.g. --set plant.mass=225 (value parsed as YAML)",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flatfloor",
        description="Simulate and control air-bearing platforms on a flat-floor testbed.",
    )
    from flatfloor._version import __version__

    parser.add_argument("--version", action="version", version=f"flatfloor {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    run = sub.add_parser("run", help="run a scenario and write metrics, timeseries, log and report")
    scenarios = registry.names()
    run.add_argument("scenario", choices=scenarios, metavar="SCENARIO",
                     help="one of: " + ", ".join(scenarios))
    run.add_argument("mission_file", nargs="?", metavar="FILE.yaml",
                     help="mission: the mission file (sets scenario.mission_file)")
    run.add_argument("--trajectory", metavar="FILE",
                     help="track: the plan to follow, a flatfloor plan JSON or a CSV "
                          "t,x,y,theta[,vx,vy,omega] (sets scenario.trajectory_file)")
    run.add_argument("--floor", metavar="flat|default|PATH.png",
                     help="floor height map (sets floor.map)")
    run.add_argument("--seed", type=int, help="random seed (sets seed)")
    run.add_argument("--out", metavar="DIR",
                     help="output folder (default: a new out/SCENARIO-YYYYmmdd-HHMMSS)")
    add_overwrite(run)
    from flatfloor.commands.run import add_run_output_options

    add_run_output_options(run)
    from flatfloor.commands.node import add_node_parser, add_runtime_options

    add_runtime_options(run)
    _common(run)

    plan = sub.add_parser("plan", help="plan an optimal trajectory between two states")
    plan.add_argument("--from", dest="from_state", required=True, metavar="S",
                      help="start state: 7 comma-separated numbers x,y,θ,ẋ,ẏ,θ̇,ω_w")
    plan.add_argument("--to", dest="to_state", required=True, metavar="S",
                      help="final state, as --from")
    plan.add_argument("--duration", type=float, required=True, metavar="T", help="[s]")
    plan.add_argument("--knots", type=int, metavar="N", help="knots (default planner.knots)")
    plan.add_argument("--out", required=True, metavar="FILE.json", help="trajectory file")
    _common(plan)

    from flatfloor.commands.report import add_report_parser

    add_report_parser(sub)
    from flatfloor.commands.identify import add_identify_parser

    add_identify_parser(sub)
    from flatfloor.commands.figures import add_figures_parser

    add_figures_parser(sub)

    from flatfloor.commands.sweep import add_sweep_parser

    add_sweep_parser(sub, scenarios, _common)
    add_node_parser(sub, _common)
    return parser


EXIT_STATUS = {"ok": 0, "fault": 1, "bad input": 2, "interrupted": 130, "terminated": 143}
"""The exit statuses (README, "Faults and bad input"): 1 a fault while running (a module
failed, a node was lost, the system refused a write, e.g. a full disk), 2 a bad input, 130
Ctrl-C, 143 SIGTERM."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (:data:`EXIT_STATUS`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = {}
    if threading.current_thread() is threading.main_thread():
        from flatfloor.interrupts import handle

        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) is not signal.SIG_IGN:  # e.g. nohup's: left alone
                previous[sig] = signal.signal(sig, handle)
    try:
        return _dispatch(parser, args)
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _dispatch(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    try:
        return _command(parser, args)
    except Exception as e:
        from flatfloor.errors import Terminated
        from flatfloor.interrupts import interrupt_in

        interrupt = interrupt_in(e)
        if interrupt is None:
            raise

        if isinstance(interrupt, Terminated):
            print("flatfloor: terminated", file=sys.stderr)
            return EXIT_STATUS["terminated"]
        print("flatfloor: interrupted", file=sys.stderr)
        return EXIT_STATUS["interrupted"]


def _command(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    from flatfloor.errors import FlatfloorError, Terminated

    try:
        if args.command == "run":
            from flatfloor.commands.run import run_run

            return run_run(args)
        if args.command == "plan":
            from flatfloor.commands.plan import run_plan

            return run_plan(args)
        if args.command == "identify":
            from flatfloor.commands.identify import run_identify

            return run_identify(args)
        if args.command == "report":
            from flatfloor.commands.report import run_report

            return run_report(args)
        if args.command == "figures":
            from flatfloor.commands.figures import run_figures

            return run_figures(args)
        if args.command == "sweep":
            from flatfloor.commands.sweep import run_sweep

            return run_sweep(args)
        if args.command == "node":
            from flatfloor.commands.node import run_node

            return run_node(args)
    except FlatfloorError as e:
        if args.debug:
            traceback.print_exc()
        print(f"flatfloor: error: {e}", file=sys.stderr)
        return e.exit_status
    except OSError as e:  # the system refused: a full disk, a folder that went away, …
        if args.debug:
            traceback.print_exc()
        where = f"{e.filename}: " if e.filename else ""
        print(f"flatfloor: error: {where}{e.strerror or e}", file=sys.stderr)
        return EXIT_STATUS["fault"]
    except Terminated:
        print("flatfloor: terminated", file=sys.stderr)
        return EXIT_STATUS["terminated"]
    except KeyboardInterrupt:
        print("flatfloor: interrupted", file=sys.stderr)
        return EXIT_STATUS["interrupted"]
    parser.error(f"unknown command {args.command}")
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
