"""The per-run table and the campaign's statistics.

``runs.csv``
------------
One row per finished run, in run order, columns::

    run, seed, <dispersed columns…>, <metrics…>, success, error, wall_time_s, plan_time_s

``seed`` is the run's config seed; the dispersed columns are those of
:attr:`ResolvedCampaign.columns` (a list key dispersed element-wise has one column per
element, ``plant.thruster_force_scale[0]`` …); the metrics are
:data:`~flatfloor.analysis.metrics.METRIC_KEYS` but the two wall-clock ones, which come last:
**every column but the last two is a deterministic function of the campaign** (the same
bytes whatever the workers, machine load or resumes); ``wall_time_s`` and ``plan_time_s``
measure this execution. Floats are written with ``repr`` (exact), a missing value is empty,
``success`` is ``true``/``false``, ``error`` is empty or the run's one-line error.

Statistics
----------
Over the runs that finished without error and have a value of the metric: ``count, mean,
std`` (population), ``median``, ``p95`` (linear interpolation between order statistics,
numpy's default), ``best`` (min), ``worst`` (max: every metric is better low) and
``worst_run`` (its run index). ``success_rate`` is the successful runs over the finished runs
(a run that ended in an error counts as a failure), with a 95 % Wilson score interval.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flatfloor.analysis.metrics import METRIC_KEYS
from flatfloor.campaign.criteria import Criterion, succeeded
from flatfloor.campaign.dispersion import format_value
from flatfloor.campaign.journal import RunRecord

__all__ = [
    "TIMING_KEYS",
    "DETERMINISTIC_METRICS",
    "CampaignTable",
    "metric_statistics",
    "summarize",
    "wilson_interval",
]

TIMING_KEYS = ("wall_time_s", "plan_time_s")
"""Metrics that measure the execution, not the run: the last columns of ``runs.csv``."""

DETERMINISTIC_METRICS = tuple(k for k in METRIC_KEYS if k not in TIMING_KEYS)


@dataclass
class CampaignTable:
    """The finished runs ``0 … runs−1`` of a campaign, in run order, with their success."""

    columns: list[str]  # dispersed columns
    records: list[RunRecord]
    success: list[bool]

    @classmethod
    def build(
        cls,
        records: Mapping[int, RunRecord] | Iterable[RunRecord],
        columns: Sequence[str],
        criteria: Sequence[Criterion],
        runs: int | None = None,
    ) -> CampaignTable:
        """From journal records (those with an index ≥ ``runs`` are left out)."""
        recs = list(records.values()) if isinstance(records, Mapping) else list(records)
        recs = sorted((r for r in recs if runs is None or r.index < runs), key=lambda r: r.index)
        ok = [succeeded(r.metrics, r.error, criteria) for r in recs]
        return cls(list(columns), recs, ok)

    @property
    def header(self) -> list[str]:
        return ["run", "seed", *self.columns, *DETERMINISTIC_METRICS, "success", "error",
                *TIMING_KEYS]

    def rows(self) -> list[list[str]]:
        out = []
        for rec, ok in zip(self.records, self.success, strict=True):
            m = rec.metrics or {}
            out.append([
                str(rec.index),
                str(rec.seed),
                *(_cell(rec.values.get(c)) for c in self.columns),
                *(_cell(m.get(k)) for k in DETERMINISTIC_METRICS),
                "true" if ok else "false",
                rec.error or "",
                *(_cell(m.get(k)) for k in TIMING_KEYS),
            ])
        return out

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.header)
        w.writerows(self.rows())
        return buf.getvalue()

    def metric(self, key: str) -> np.ndarray:
        """A metric over the runs, NaN where a run failed or has no value, shape (runs,)."""
        return np.array([_num((r.metrics or {}).get(key)) if r.ok else math.nan
                         for r in self.records], dtype=float)

    def values(self, column: str) -> list[Any]:
        """A dispersed column over the runs."""
        return [r.values.get(column) for r in self.records]


def _num(v: Any) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, str):
        return v
    return format_value(v)


def metric_statistics(values: Sequence[float | None] | np.ndarray,
                      runs: Sequence[int] | None = None) -> dict[str, Any]:
    """``count, mean, std, median, p95, best, worst, worst_run`` of the finite values
    (``worst_run``: the run index of the worst, from ``runs`` or the position)."""
    v = np.array([math.nan if x is None else float(x) for x in values], dtype=float)
    idx = np.arange(len(v)) if runs is None else np.asarray(runs)
    sel = np.isfinite(v)
    if not np.any(sel):
        return {"count": 0, "mean": None, "std": None, "median": None, "p95": None,
                "best": None, "worst": None, "worst_run": None}
    x = v[sel]
    worst = int(np.argmax(x))
    return {
        "count": int(x.size),
        "mean": float(np.mean(x)),
        "std": float(np.std(x)),
        "median": float(np.median(x)),
        "p95": float(np.percentile(x, 95)),
        "best": float(np.min(x)),
        "worst": float(x[worst]),
        "worst_run": int(idx[sel][worst]),
    }


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % by default); (0, 1) for n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def summarize(table: CampaignTable, criteria: Sequence[Criterion], runs: int) -> dict[str, Any]:
    """The statistics part of ``summary.json``."""
    n = len(table.records)
    n_ok = sum(r.ok for r in table.records)
    n_success = sum(table.success)
    indices = [r.index for r in table.records]
    per_criterion = {
        str(c): (sum(c.passed(r.metrics) for r in table.records if r.ok) / n if n else None)
        for c in criteria
    }
    lo, hi = wilson_interval(n_success, n)
    return {
        "runs": runs,
        "finished": n,
        "errors": n - n_ok,
        "missing": runs - n,
        "successes": n_success,
        "success_rate": n_success / n if n else None,
        "success_rate_ci95": [lo, hi] if n else None,
        "criteria": [str(c) for c in criteria],
        "criterion_pass_rate": per_criterion,
        "metrics": {k: metric_statistics(table.metric(k), indices) for k in METRIC_KEYS},
    }
