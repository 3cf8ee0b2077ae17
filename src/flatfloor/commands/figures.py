"""``flatfloor figures LOG.mcap [--format png|svg|pdf] --out DIR``: a run's figures for a
paper, drawn with matplotlib from its MCAP log (a run's ``log.mcap`` or a recording of the
platform), the same figures ``flatfloor run --figures`` draws, in the format asked for."""

from __future__ import annotations

import argparse
from typing import Any

from flatfloor.commands import add_overwrite

FORMATS = ("png", "svg", "pdf")
"""The formats of ``--format`` (:data:`flatfloor.analysis.figures.FIGURE_FORMATS`)."""


def add_figures_parser(sub: Any) -> None:
    """Add the ``figures`` subcommand to the CLI's subparsers."""
    p = sub.add_parser(
        "figures", help="a run's figures (PNG, SVG or PDF) from its MCAP log",
        description="Rebuild a run from its MCAP log (or from a recording of the platform "
                    "that has the reference and the motion-capture pose) and draw its "
                    "figures with matplotlib into --out: ground_track, coordinates, "
                    "velocities, wheel, errors, thrusters and floor_wheel (when the floor is "
                    "known), as FORMAT files.",
    )
    p.add_argument("log", metavar="LOG.mcap", help="the MCAP log")
    p.add_argument("--format", choices=FORMATS, default="png",
                   help="file format: png (110 dpi), or the vector svg or pdf (default png)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_overwrite(p)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")


def run_figures(args: argparse.Namespace) -> int:
    """``flatfloor figures``: read the log (every check), then draw into ``--out``, built
    whole as every command's output folder."""
    from flatfloor.analysis.figures import save_figures
    from flatfloor.io.folder import OutputFolder, check_path
    from flatfloor.io.report import figure_label, run_from_log

    out = check_path(args.out, "--out")
    check_path(args.log, "LOG")
    run = run_from_log(args.log)
    with OutputFolder(out, f"figures {args.log}", overwrite=args.overwrite) as folder:
        paths = save_figures(run.result, folder.building, run.geometry.wheel_speed_limit,
                             load=run.load, fmt=args.format, label=figure_label(run))
        folder.commit()
    if not args.quiet:
        print(f"wrote {out}/: " + ", ".join(p.name for p in paths))
    return 0
