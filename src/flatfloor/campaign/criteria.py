"""Success criteria: ``METRIC OP NUMBER`` (``e_xy_m<0.05``), several ANDed.

``METRIC`` is a key of ``metrics.json`` (:data:`flatfloor.analysis.metrics.METRIC_KEYS`),
``OP`` one of ``< <= > >= ==``. A run succeeds when it finished without an error and meets
every criterion; a metric without a value (``null``) fails its criterion. With no criteria, a
run succeeds when it finished without an error.
"""

from __future__ import annotations

import difflib
import math
import operator
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from flatfloor.analysis.metrics import METRIC_KEYS
from flatfloor.campaign.errors import CampaignError

__all__ = ["Criterion", "parse_criterion", "succeeded"]

_OPS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le,
    ">=": operator.ge,
    "==": operator.eq,
    "<": operator.lt,
    ">": operator.gt,
}
_FORM = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|==|<|>)\s*(\S+)\s*")


@dataclass(frozen=True)
class Criterion:
    """``metric op bound``, e.g. ``Criterion("e_xy_m", "<", 0.05)``."""

    metric: str
    op: str
    bound: float

    def passed(self, metrics: Mapping[str, Any] | None) -> bool:
        """Whether a run's metrics meet the criterion (a missing value does not)."""
        if metrics is None:
            return False
        v = metrics.get(self.metric)
        if v is None or not math.isfinite(v):
            return False
        return _OPS[self.op](float(v), self.bound)

    def __str__(self) -> str:
        return f"{self.metric}{self.op}{self.bound!r}"


def parse_criterion(text: str) -> Criterion:
    """Parse ``METRIC OP NUMBER``; a one-line :class:`CampaignError` if it does not read."""
    m = _FORM.fullmatch(text)
    if m is None:
        raise CampaignError(
            f"--success {text!r}: expected METRIC OP NUMBER with OP one of < <= > >= ==, "
            "e.g. e_xy_m<0.05"
        )
    metric, op, bound_text = m.groups()
    if metric not in METRIC_KEYS:
        close = difflib.get_close_matches(metric, METRIC_KEYS, n=1, cutoff=0.5)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise CampaignError(f"--success {text!r}: unknown metric {metric}{hint}")
    try:
        bound = float(bound_text)
    except ValueError:
        raise CampaignError(f"--success {text!r}: {bound_text!r} is not a number") from None
    if not math.isfinite(bound):
        raise CampaignError(f"--success {text!r}: the bound must be a finite number")
    return Criterion(metric, op, bound)


def succeeded(
    metrics: Mapping[str, Any] | None, error: str | None, criteria: Sequence[Criterion]
) -> bool:
    """A run's success: no error and every criterion met."""
    return error is None and metrics is not None and all(c.passed(metrics) for c in criteria)
