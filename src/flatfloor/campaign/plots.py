"""Campaign figures (matplotlib, Agg): histograms of the metrics and scatter plots of the
errors against each dispersed parameter, each axis on its data (a success bound far off is
noted above the axes rather than stretching the axis to it). The ``plot_*`` functions only
draw onto axes; :func:`save_campaign_figures` writes the PNGs (each to a temporary name, then
renamed)."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flatfloor.atomic import atomic_write_with
from flatfloor.campaign.criteria import Criterion
from flatfloor.campaign.dispersion import format_value
from flatfloor.campaign.stats import CampaignTable

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "HISTOGRAM_METRICS",
    "SCATTER_METRICS",
    "plot_histogram",
    "plot_scatter",
    "save_campaign_figures",
]

HISTOGRAM_METRICS = (
    "e_xy_m", "max_e_xy_m", "e_theta_deg", "e_x_m", "e_y_m", "firings_per_s",
    "valve_open_s", "impulse_Ns", "wheel_saturated_s", "wall_time_s", "plan_time_s",
)
"""Metrics drawn in ``histograms.png`` (``duration_s`` is the same for every run)."""

SCATTER_METRICS = ("e_xy_m", "max_e_xy_m", "e_theta_deg")
"""Errors drawn against each dispersed parameter."""

_LABELS = {
    "e_x_m": "mean |x error| [m]", "e_y_m": "mean |y error| [m]",
    "e_xy_m": "mean position error [m]", "max_e_xy_m": "max position error [m]",
    "e_theta_deg": "mean heading error [deg]", "firings_per_s": "firings per s",
    "valve_open_s": "valve open time [s]", "impulse_Ns": "impulse [N s]",
    "wheel_saturated_s": "wheel saturated [s]", "wall_time_s": "wall time [s]",
    "plan_time_s": "planning time [s]",
}


def _axes(ax: Axes | None) -> Axes:
    if ax is not None:
        return ax
    from matplotlib.figure import Figure  # only when drawing: a sweep without figures skips it

    return Figure(figsize=(5, 3.5)).add_subplot()


BOUND_NEAR = 0.25
"""A criterion's bound is drawn as a line, the axis stretched to it, when it lies within the
data's range or at most this fraction of that range beyond it; a bound farther off is noted
at the axis's edge instead, so the data keep the axis (:func:`plot_histogram`)."""


def _data_span(v: np.ndarray) -> tuple[float, float]:
    """The axis span of the finite values ``v``, with a 5 % margin (a constant: ±5 % of it,
    or ±0.5 around 0, as matplotlib bins one value)."""
    lo, hi = float(np.min(v)), float(np.max(v))
    pad = 0.05 * (hi - lo) if hi > lo else 0.05 * abs(hi) if hi else 0.5
    return lo - pad, hi + pad


def _ticks(ax: Axes, vertical: bool) -> None:
    """At most five ticks on the data's axis, small and large values with a ×10ⁿ offset, so
    that a narrow span's labels do not overlap."""
    from matplotlib.ticker import MaxNLocator  # only when drawing

    axis = ax.xaxis if vertical else ax.yaxis
    axis.set_major_locator(MaxNLocator(nbins=5))
    ax.ticklabel_format(axis="x" if vertical else "y", style="sci", scilimits=(-2, 4),
                        useOffset=False)


def _bounds(ax: Axes, criteria: Sequence[Criterion], metric: str, vertical: bool,
            span: tuple[float, float] | None = None) -> None:
    """The bounds of the criteria on ``metric``: lines across the axis (x if ``vertical``,
    else y) when near the data's ``span`` (:data:`BOUND_NEAR`), the axis then reaching them;
    noted above the axes with an arrow to where they lie when farther. ``span`` None: lines,
    the axis left to matplotlib."""
    lo, hi = span if span is not None else (-math.inf, math.inf)
    reach = BOUND_NEAR * (hi - lo)
    far: list[str] = []
    for c in criteria:
        if c.metric != metric:
            continue
        text = f"{c.op} {c.bound:g}"
        if lo - reach <= c.bound <= hi + reach:
            line = ax.axvline if vertical else ax.axhline
            line(c.bound, color="tab:red", ls="--", lw=1, label=text)
            lo, hi = min(lo, c.bound), max(hi, c.bound)
        else:
            far.append(f"{text} {'→' if c.bound > hi else '←'}" if vertical else
                       f"{text} {'↑' if c.bound > hi else '↓'}")
    if span is not None:
        pad = 0.03 * (hi - lo)
        (ax.set_xlim if vertical else ax.set_ylim)(lo - pad, hi + pad)
        _ticks(ax, vertical)
    if far:  # above the axes, clear of the bars, the points and the legend
        ax.set_title("bound off the axis: " + ", ".join(far), loc="right", fontsize=7,
                     color="tab:red")


def plot_histogram(values: np.ndarray, metric: str, ax: Axes | None = None,
                   criteria: Sequence[Criterion] = ()) -> Axes:
    """Histogram of one metric over the runs (NaN values left out), with its mean, p95 and
    the bounds of the criteria on it. The axis spans the data: a bound within reach of them
    is drawn as a line and the axis reaches it, a farther one is noted at the edge (see
    :data:`BOUND_NEAR`)."""
    ax = _axes(ax)
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    ax.set_xlabel(_LABELS.get(metric, metric))
    ax.set_ylabel("runs")
    if v.size == 0:
        ax.text(0.5, 0.5, "no finished run", ha="center", va="center", transform=ax.transAxes)
        return ax
    bins = max(5, min(40, int(math.sqrt(v.size)) * 2))
    ax.hist(v, bins=bins, color="tab:blue", alpha=0.8)
    ax.axvline(float(np.mean(v)), color="k", lw=1, label="mean")
    ax.axvline(float(np.percentile(v, 95)), color="k", ls=":", lw=1, label="p95")
    _bounds(ax, criteria, metric, vertical=True, span=_data_span(v))
    ax.legend(fontsize=7, loc="upper right")
    return ax


def _categorical(values: Sequence[Any]) -> bool:
    return any(isinstance(v, bool) or not isinstance(v, int | float) for v in values)


def plot_scatter(x: Sequence[Any], y: np.ndarray, success: Sequence[bool], column: str,
                 metric: str, ax: Axes | None = None,
                 criteria: Sequence[Criterion] = ()) -> Axes:
    """One error against one dispersed parameter, a point per run (successful runs blue,
    the others red). Non-numeric parameters (a choice of maps) get one column per value."""
    ax = _axes(ax)
    y = np.asarray(y, dtype=float)
    ok = np.asarray(success, dtype=bool)
    if _categorical(x):
        labels = sorted({format_value(v) for v in x})
        pos = {lab: i for i, lab in enumerate(labels)}
        # a fixed spread within each category (deterministic: by position in the table)
        jitter = (np.arange(len(x)) * 0.618034 % 1.0 - 0.5) * 0.3
        xs = np.array([pos[format_value(v)] for v in x], dtype=float) + jitter
        ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=7)
    else:
        xs = np.array([math.nan if v is None else float(v) for v in x], dtype=float)
    if np.any(ok):
        ax.scatter(xs[ok], y[ok], s=12, color="tab:blue", label="success")
    if np.any(~ok):
        ax.scatter(xs[~ok], y[~ok], s=14, color="tab:red", marker="x", label="failure")
    finite = y[np.isfinite(y)]
    _bounds(ax, criteria, metric, vertical=False,
            span=_data_span(finite) if finite.size else None)
    ax.set_xlabel(column)
    ax.set_ylabel(_LABELS.get(metric, metric))
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    return ax


def _save(fig: Figure, path: Path) -> None:
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))


def figure_name(key: str) -> str:
    """The PNG name of a dispersed key's scatter plot."""
    return "scatter_" + re.sub(r"[^A-Za-z0-9_.-]", "_", key).strip("_") + ".png"


def _groups(columns: Sequence[str]) -> list[tuple[str, list[str]]]:
    """Columns grouped by config key (``plant.thruster_force_scale[0…7]`` → one group)."""
    groups: dict[str, list[str]] = {}
    for c in columns:
        groups.setdefault(c.split("[")[0], []).append(c)
    return list(groups.items())


def save_campaign_figures(table: CampaignTable, criteria: Sequence[Criterion],
                          folder: Path) -> list[Path]:
    """Write ``histograms.png`` and one ``scatter_<key>.png`` per dispersed key into
    ``folder`` (a key dispersed element-wise: one panel per element); return their paths."""
    from matplotlib.figure import Figure  # only when drawing: a sweep without figures skips it

    folder.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    ncol = 3
    nrow = math.ceil(len(HISTOGRAM_METRICS) / ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.0 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    for ax, metric in zip(axes, HISTOGRAM_METRICS, strict=False):
        plot_histogram(table.metric(metric), metric, ax, criteria)
    for ax in axes[len(HISTOGRAM_METRICS):]:
        ax.set_visible(False)
    fig.suptitle(f"{len(table.records)} runs")
    _save(fig, folder / "histograms.png")
    out.append(folder / "histograms.png")
    for key, columns in _groups(table.columns):
        if len(columns) == 1:
            # one parameter: each error against it
            column = columns[0]
            fig = Figure(figsize=(4.2 * len(SCATTER_METRICS), 3.2), layout="constrained")
            axes = fig.subplots(1, len(SCATTER_METRICS), squeeze=False).ravel()
            x = table.values(column)
            for ax, metric in zip(axes, SCATTER_METRICS, strict=True):
                plot_scatter(x, table.metric(metric), table.success, column, metric, ax,
                             criteria)
        else:
            # the elements of one list key: the position error against each element
            ncol = min(4, len(columns))
            nrow = math.ceil(len(columns) / ncol)
            fig = Figure(figsize=(3.6 * ncol, 2.8 * nrow), layout="constrained")
            axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
            for ax, column in zip(axes, columns, strict=False):
                plot_scatter(table.values(column), table.metric("e_xy_m"), table.success,
                             column, "e_xy_m", ax, criteria)
            for ax in axes[len(columns):]:
                ax.set_visible(False)
            fig.suptitle(key)
        path = folder / figure_name(key)
        _save(fig, path)
        out.append(path)
    return out
