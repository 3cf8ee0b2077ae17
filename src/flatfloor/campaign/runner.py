"""Run a campaign into an output folder: validate, resume from the journal, execute what is
missing, then write the table, the statistics, the figures and the HTML summary.

Output folder::

    runs.jsonl      the journal (header + one line per finished run); what resuming reads
    runs.csv        one row per run (see :mod:`flatfloor.campaign.stats`)
    summary.json    statistics per metric, success rate, notable runs, the campaign
    summary.html    the same with the figures, self-contained
    figures/        histograms.png, scatter_<column>.png

The summary files are written when every run is done, each to a temporary name and renamed;
an interrupted campaign leaves only its journal (and the summary of an earlier, complete
session, if any: it is replaced once the campaign completes again).
"""

from __future__ import annotations

import contextlib
import json
import shlex
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from flatfloor._version import __version__
from flatfloor.atomic import atomic_write_text
from flatfloor.campaign.backends import WORKER_ENVIRONMENT, Backend, LocalBackend
from flatfloor.campaign.definition import Campaign, ResolvedCampaign, RunSpec, resolve
from flatfloor.campaign.errors import CampaignError
from flatfloor.campaign.journal import JOURNAL_NAME, Journal
from flatfloor.campaign.plots import SCATTER_METRICS, save_campaign_figures
from flatfloor.campaign.report import render_summary_html
from flatfloor.campaign.stats import CampaignTable, summarize
from flatfloor.config import config_to_dict
from flatfloor.io.folder import OutputFolder

__all__ = ["CampaignReport", "run_campaign", "reproduce_command", "SUMMARY_FILES"]

SUMMARY_FILES = ("runs.csv", "summary.json", "summary.html")


@dataclass
class CampaignReport:
    """What :func:`run_campaign` did.

    ``computed``: the runs executed by this call, in completion order; ``from_journal``: the
    runs found finished in the journal; ``interrupted``: stopped by ``stop_after`` before
    the campaign was complete (no summary written); ``summary``: the content of
    ``summary.json`` (None when interrupted).
    """

    out: Path
    resolved: ResolvedCampaign
    table: CampaignTable
    computed: list[int] = field(default_factory=list)
    from_journal: int = 0
    interrupted: bool = False
    summary: dict[str, Any] | None = None
    figures: list[Path] = field(default_factory=list)


def _yaml_value(v: Any) -> str:
    text = yaml.safe_dump(v, default_flow_style=True, width=10**6).strip()
    return text.removesuffix("...").strip()


def reproduce_command(resolved: ResolvedCampaign, index: int) -> str:
    """A ``flatfloor run`` command that repeats run ``index`` on its own, bit for bit (with
    the workers' single-threaded BLAS: :data:`~flatfloor.campaign.backends.WORKER_ENVIRONMENT`)."""
    c = resolved.campaign
    spec = resolved.spec(index)
    data = config_to_dict(spec.config)
    args = ["flatfloor", "run", c.scenario]
    for f in c.config_files:
        args += ["--config", f]
    for s in c.overrides:
        args += ["--set", s]
    for key in dict.fromkeys(slot.disp.key for slot in resolved.slots):
        if key == "seed":
            continue
        value: Any = data
        for part in key.split("."):  # section.key, or a key inside a sub-section
            value = value[part]
        args += ["--set", f"{key}={_yaml_value(value)}"]
    args += ["--seed", str(spec.seed), "--out", f"out/run-{index}"]
    env = [f"{k}={v}" for k, v in sorted(WORKER_ENVIRONMENT.items())]
    return shlex.join([*env, *args])


def _notable(resolved: ResolvedCampaign, table: CampaignTable,
             summary: dict[str, Any], limit: int = 10) -> list[dict[str, Any]]:
    why: dict[int, list[str]] = {}
    for m in SCATTER_METRICS:
        st = summary["metrics"][m]
        if st["worst_run"] is not None:
            why.setdefault(st["worst_run"], []).append(f"worst {m} ({st['worst']:.4g})")
    failed = [(r, ok) for r, ok in zip(table.records, table.success, strict=True) if not ok]
    crit = resolved.campaign.criteria
    for rec, _ in failed[:limit]:
        if rec.error is not None:
            why.setdefault(rec.index, []).append(f"error: {rec.error}")
        else:
            missed = [str(c) for c in crit if not c.passed(rec.metrics)]
            why.setdefault(rec.index, []).append("fails " + " and ".join(missed))
    return [
        {"run": i, "why": "; ".join(w), "reproduce": reproduce_command(resolved, i)}
        for i, w in sorted(why.items())
    ]


def _progress(total: int, done: int, failed: int, description: str) -> Any:
    # rich only when a progress bar is shown: a sweep without one never imports it
    from rich.console import Console
    from rich.progress import (  # as above
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    prog = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("[red]{task.fields[failed]} failed"),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=False,
    )
    task = prog.add_task(description, total=total, completed=done, failed=failed)
    return prog, task


def run_campaign(
    campaign: Campaign,
    out: str | Path,
    *,
    backend: Backend | None = None,
    fresh: bool = False,
    retry_failed: bool = False,
    progress: bool = False,
    figures: bool = True,
    stop_after: int | None = None,
    log: Callable[[str], None] | None = None,
) -> CampaignReport:
    """Run (or resume) ``campaign`` into the folder ``out``.

    Parameters
    ----------
    backend : where runs execute; default :class:`LocalBackend` with one process per core.
    fresh : discard a journal of another (or the same) campaign in ``out`` and start over.
    retry_failed : run again the runs that the journal records as ended in an error.
    progress : show a progress bar on stderr.
    figures : write the figures (and inline them in ``summary.html``).
    stop_after : stop after this many runs computed by this call (a campaign in slices;
        the tests' interruption); the next call resumes.
    log : where to say what is being done (one line each).

    Raises
    ------
    CampaignError, ConfigError, FloorMapError : before anything runs, for any bad input or
        any run whose draw the config rejects; afterwards, only for a lost worker.
    KeyboardInterrupt : the finished runs are journaled in ``out.partial/``; run again to
        resume.

    The folder is built whole (:class:`~flatfloor.io.folder.OutputFolder`): a sweep stopped
    part-way (``stop_after``, Ctrl-C, SIGTERM, a kill) leaves its journal in ``out.partial/``,
    and the same call resumes from it (or from the journal of a finished campaign in
    ``out``, to extend it or retry its failed runs); ``out`` is replaced only when complete.
    """
    say = log or (lambda _msg: None)
    resolved = resolve(campaign)
    resolved.validate()
    backend = backend or LocalBackend()
    t0 = time.perf_counter()
    header = resolved.header()
    final = Path(out)

    def same_campaign(folder: Path) -> bool:
        return not fresh and Journal.holds(folder, header)

    report: CampaignReport
    with OutputFolder(final, f"sweep {campaign.scenario} --runs {campaign.runs}",
                      overwrite=fresh, accept=same_campaign, say=say) as folder:
        work = folder.building
        resumed = final
        if not fresh:  # resume: the journal of a stopped sweep, else of the finished one
            for src, shown in ((folder.partial, Path(f"{final}.partial")), (folder.path, final)):
                if (src / JOURNAL_NAME).is_file() and Journal.holds(src, header):
                    shutil.copyfile(src / JOURNAL_NAME, work / JOURNAL_NAME)
                    resumed = shown
                    break
        with Journal.open(work, header) as journal:
            done = {i for i, r in journal.records.items()
                    if i < campaign.runs and (r.ok or not retry_failed)}
            todo = [i for i in range(campaign.runs) if i not in done]
            report = CampaignReport(folder.path, resolved, CampaignTable([], [], []),
                                    from_journal=len(done))
            if done:
                say(f"resuming {resumed / JOURNAL_NAME}: {len(done)} of {campaign.runs} runs "
                    "done")
            if todo:
                say(f"running {len(todo)} run{'s' if len(todo) > 1 else ''} of "
                    f"{campaign.scenario} on {backend.description}")
                specs = (resolved.spec(i) for i in todo)  # made as the backend takes them
                _execute(backend, specs, len(todo), journal, report, campaign, done,
                         progress, stop_after)
            table = CampaignTable.build(journal.records, resolved.columns,
                                        campaign.criteria, campaign.runs)
        report.table = table
        if report.interrupted:
            report.out = folder.abandon("interrupted")
            return report
        elapsed = time.perf_counter() - t0
        summary = _summary(resolved, table, backend, report, elapsed)
        report.summary = summary
        atomic_write_text(work / "runs.csv", table.to_csv())
        if figures:
            report.figures = save_campaign_figures(table, campaign.criteria, work / "figures")
        text = json.dumps(summary, indent=2, allow_nan=False, ensure_ascii=False)
        atomic_write_text(work / "summary.json", text + "\n")
        page = render_summary_html(summary, report.figures)
        atomic_write_text(work / "summary.html", page)
        folder.commit()
    with contextlib.suppress(CampaignError):  # a stopped sweep resumed and finished
        if Journal.holds(folder.partial, header):
            shutil.rmtree(folder.partial, ignore_errors=True)
    report.figures = [folder.path / p.relative_to(work) for p in report.figures]
    return report


def _execute(backend: Backend, specs: Iterator[RunSpec], n_todo: int, journal: Journal,
             report: CampaignReport, campaign: Campaign, done: set[int], progress: bool,
             stop_after: int | None) -> None:
    failed = sum(1 for i in done if not journal.records[i].ok)
    bar = _progress(campaign.runs, len(done), failed, f"sweep {campaign.scenario}") \
        if progress else None
    ctx = bar[0] if bar is not None else contextlib.nullcontext()
    with ctx, contextlib.closing(backend.execute(specs)) as results:
        for rec in results:
            journal.append(rec)
            report.computed.append(rec.index)
            failed += not rec.ok
            if bar is not None:
                bar[0].update(bar[1], advance=1, failed=failed)
            if stop_after is not None and len(report.computed) >= stop_after \
                    and len(report.computed) < n_todo:
                report.interrupted = True
                break


def _summary(resolved: ResolvedCampaign, table: CampaignTable, backend: Backend,
             report: CampaignReport, elapsed: float) -> dict[str, Any]:
    c = resolved.campaign
    stats = summarize(table, c.criteria, c.runs)
    computed = len(report.computed)
    out: dict[str, Any] = {
        "campaign": {
            "scenario": c.scenario,
            "seed": c.seed,
            "fingerprint": resolved.fingerprint,
            "dispersions": [str(d) for d in c.dispersions],
            "columns": resolved.columns,
            "config_files": list(c.config_files),
            "overrides": list(c.overrides),
            "flatfloor_version": __version__,
        },
        **stats,
    }
    out["notable_runs"] = _notable(resolved, table, stats)
    out["execution"] = {
        "backend": backend.description,
        "computed_now": computed,
        "from_journal": report.from_journal,
        "wall_time_s": elapsed,
        "runs_per_minute": 60.0 * computed / elapsed if computed and elapsed > 0 else None,
    }
    return out

