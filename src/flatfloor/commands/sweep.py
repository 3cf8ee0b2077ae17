"""``flatfloor sweep SCENARIO --runs N``: a Monte Carlo campaign (see :mod:`flatfloor.campaign`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flatfloor.campaign import CampaignReport

SWEEP_HELP = """\
Run SCENARIO N times with dispersed parameters, on local processes or a Dask cluster.

dispersions (--disperse KEY=EXPR, repeatable; KEY any config key, KEY[i] one element,
  a.b.c a key inside a sub-section, e.g. floor.roughness.seed):
  normal(mean, std)   truncnormal(mean, std, low, high)   uniform(low, high)
  randint(low, high)  choice(a, b, ...)   seed  (each run its own config seed)
  a numeric distribution on a list key (plant.thruster_force_scale) draws every element.
success criteria (--success METRIC<BOUND, repeatable, ANDed): e.g. e_xy_m<0.05

The campaign is journaled in runs.jsonl (in DIR.partial/ until every run is done, then the
whole folder moves to DIR): the same command resumes it (finished runs are not recomputed);
a folder holding another campaign is refused unless --fresh.
"""


def add_sweep_parser(
    sub: argparse._SubParsersAction[Any],
    scenarios: tuple[str, ...],
    common: Callable[[argparse.ArgumentParser], None],
) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to the CLI's subparsers (``common`` adds --config,
    --set and --debug)."""
    p = sub.add_parser(
        "sweep", help="Monte Carlo campaign: run a scenario many times with dispersions",
        description=SWEEP_HELP, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", choices=scenarios, metavar="SCENARIO",
                   help="one of: " + ", ".join(scenarios))
    p.add_argument("--runs", type=int, required=True, metavar="N", help="number of runs")
    p.add_argument("--disperse", action="append", default=[], metavar="KEY=EXPR",
                   help="disperse a config key, e.g. plant.mass=normal(221.67,5) (repeatable)")
    p.add_argument("--success", action="append", default=[], metavar="EXPR",
                   help="success criterion, e.g. e_xy_m<0.05 (repeatable; all must hold)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="campaign seed: every run's draws derive from it (default 0)")
    p.add_argument("--floor", metavar="flat|default|PATH.png",
                   help="floor height map of the base config (sets floor.map)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="W",
                       help="local worker processes (default: the usable cores)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="run on this Dask distributed scheduler instead")
    p.add_argument("--fresh", "--overwrite", dest="fresh", action="store_true",
                   help="discard the campaign journaled in --out and start over (it is "
                        "replaced once the new one is complete)")
    p.add_argument("--retry-failed", action="store_true",
                   help="when resuming, run again the runs that ended in an error")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    common(p)
    return p


def _summary_line(report: CampaignReport) -> str:
    s = report.summary
    assert s is not None
    e = s["metrics"]["e_xy_m"]
    parts = [f"{s['finished']} runs ({s['errors']} errors)"]
    if s["success_rate"] is not None:
        crit = " and ".join(s["criteria"]) or "no error"
        parts.append(f"success {s['success_rate']:.1%} ({crit})")
    if e["count"]:
        parts.append(f"e_xy_m mean {e['mean']:.4g} p95 {e['p95']:.4g} worst {e['worst']:.4g} "
                     f"(run {e['worst_run']})")
    return ", ".join(parts)


def run_sweep(args: argparse.Namespace) -> int:
    from flatfloor.campaign import Campaign, DaskBackend, LocalBackend, run_campaign
    from flatfloor.campaign.journal import JOURNAL_NAME

    overrides = list(args.set or [])
    if args.floor is not None:
        overrides.append(f"floor.map={args.floor}")
    campaign = Campaign.from_text(
        args.scenario, args.runs, args.disperse, args.success, args.seed,
        args.config or [], overrides,
    )
    backend = DaskBackend(args.scheduler) if args.scheduler else LocalBackend(args.workers)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr)

    try:
        report = run_campaign(
            campaign, args.out, backend=backend, fresh=args.fresh,
            retry_failed=args.retry_failed, progress=sys.stderr.isatty(),
            figures=not args.no_figures, log=log,
        )
    except KeyboardInterrupt:
        print(f"flatfloor: interrupted; the finished runs are in {args.out}.partial/"
              f"{JOURNAL_NAME}: run the same command to resume", file=sys.stderr)
        return 130
    out = report.out
    print(f"{args.scenario}: {_summary_line(report)}")
    print(f"wrote {out}/runs.csv, {out}/summary.json, {out}/summary.html"
          + ("" if args.no_figures else f", {out}/figures/*.png"))
    return 0
