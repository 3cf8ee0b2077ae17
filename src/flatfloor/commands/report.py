"""``flatfloor report LOG.mcap [LOG2.mcap] --out DIR``: figures, metrics and ``report.html``
from MCAP logs (a run's ``log.mcap`` or a recording of the real platform)."""

from __future__ import annotations

import argparse
from typing import Any

from flatfloor.commands import add_overwrite


def add_report_parser(sub: Any) -> None:
    """Add the ``report`` subcommand to the CLI's subparsers."""
    p = sub.add_parser(
        "report", help="figures, metrics and report.html from one or two MCAP logs",
        description="Rebuild a run from its MCAP log (or from a recording of the platform "
                    "that has the reference and the motion-capture pose) and write "
                    "figures/*.png, metrics.json and report.html. Two logs: the runs "
                    "overlaid, metrics side by side (metrics.json, metrics_2.json).",
    )
    p.add_argument("logs", nargs="+", metavar="LOG.mcap", help="one or two MCAP logs")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--label", action="append", default=[], metavar="NAME",
                   help="name of a run in the report (repeatable, in the order of the logs)")
    add_overwrite(p)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")


def run_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flatfloor.errors import FlatfloorError
    from flatfloor.io.folder import OutputFolder, check_path
    from flatfloor.io.report import run_from_log, write_report

    out = check_path(args.out, "--out")
    for path in args.logs:
        check_path(path, "LOG")
    if len(args.logs) > 2:
        raise FlatfloorError(f"report: give one or two logs, not {len(args.logs)}")
    labels = list(args.label)
    if len(labels) > len(args.logs):
        raise FlatfloorError(f"--label: {len(labels)} labels for {len(args.logs)} logs")
    runs = []
    for i, path in enumerate(args.logs):
        label = labels[i] if i < len(labels) else None
        if label is None and len(args.logs) > 1:
            label = Path(path).parent.name or Path(path).stem
            if any(r.label == label for r in runs):
                label = f"{label} ({i + 1})"
        runs.append(run_from_log(path, label))
    with OutputFolder(out, "report " + " ".join(args.logs), overwrite=args.overwrite) as folder:
        written = write_report(runs, folder.building)
        folder.commit()
    if not args.quiet:
        for run in runs:
            m = run.metrics
            parts = [f"{k} {m[k]:.4g}" for k in ("e_xy_m", "e_theta_deg") if m[k] is not None]
            print(f"{run.label}: " + (", ".join(parts) or "no reference: no tracking errors"))
            if run.info.get("note"):
                print(f"{run.label}: note: {run.info['note']}")
        print(f"wrote {out}/: " + ", ".join(sorted(written)))
    return 0
