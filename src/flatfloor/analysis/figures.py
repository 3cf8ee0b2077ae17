"""The paper's figures of a run. Plots only observe a :class:`SimResult`: each ``plot_*``
draws on the given axes (or new ones) and returns them; nothing here steps a simulation or
calls ``plt.show()``."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from flatfloor.analysis.effort import FloorLoad
from flatfloor.analysis.result import SimResult
from flatfloor.atomic import atomic_write_with
from flatfloor.model.platform import Platform
from flatfloor.model.se2 import wrap

if TYPE_CHECKING:
    from collections.abc import Callable

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def _axes(ax: Axes | None, figsize: tuple[float, float] = (6, 4)) -> Axes:
    if ax is not None:
        return ax
    from matplotlib.figure import Figure  # only when drawing: every run imports this module

    return Figure(figsize=figsize, layout="constrained").add_subplot()


@dataclasses.dataclass(frozen=True)
class FigureLabel:
    """Which run a figure belongs to, and the names of its valves.

    Attributes
    ----------
    scenario : the scenario's name
    config_files : the names of the YAML files the config was loaded from, in order (empty:
        the embedded defaults)
    seed : the run's seed
    valves : one label per thruster, e.g. ``f0 +y ↺`` (:func:`valve_labels`); empty: ``f0``…
    """

    scenario: str = ""
    config_files: tuple[str, ...] = ()
    seed: int | None = None
    valves: tuple[str, ...] = ()

    META_KEY = "figure_label"
    """The key of ``SimResult.meta`` that holds a run's label (:meth:`of_meta`)."""

    @property
    def text(self) -> str:
        """The title line: ``circle · config a.yaml, b.yaml · seed 7`` (``no config file``
        when the config is the embedded defaults, with any ``--set``, or given in Python)."""
        configs = ("config " + ", ".join(self.config_files) if self.config_files
                   else "no config file")
        parts = [self.scenario or "run", configs]
        if self.seed is not None:
            parts.append(f"seed {self.seed}")
        return " · ".join(parts)

    @classmethod
    def of_meta(cls, meta: Mapping[str, Any]) -> FigureLabel | None:
        """The label a run's ``meta`` holds under :attr:`META_KEY`; else one from its
        ``scenario`` and ``seed`` (None if it has neither)."""
        label = meta.get(cls.META_KEY)
        if isinstance(label, FigureLabel):
            return label
        if "scenario" not in meta and "seed" not in meta:
            return None
        seed = meta.get("seed")
        return cls(scenario=str(meta.get("scenario", "")),
                   seed=int(seed) if isinstance(seed, int | np.integer) else None)

    @classmethod
    def of_run(cls, scenario: str, config_files: Sequence[str | Path], seed: int | None,
               platform: Platform | None = None) -> FigureLabel:
        """The label of a run: the files' names (not their folders) and, given the
        ``platform``, its valves' labels."""
        return cls(scenario=scenario, config_files=tuple(Path(f).name for f in config_files),
                   seed=seed, valves=tuple(valve_labels(platform)) if platform else ())


def _direction_text(dx: float, dy: float) -> str:
    """``+x``, ``−y`` for a body axis; otherwise the angle from +x, e.g. ``∠45°``."""
    for name, (ux, uy) in (("+x", (1, 0)), ("−x", (-1, 0)), ("+y", (0, 1)), ("−y", (0, -1))):
        if abs(dx - ux) < 1e-6 and abs(dy - uy) < 1e-6:
            return name
    return f"∠{math.degrees(math.atan2(dy, dx)):.0f}°"


def valve_labels(platform: Platform) -> list[str]:
    """One label per thruster of ``platform``: its index, the body-frame direction of its
    push (``+x``, ``−y``, or ``∠30°`` off the axes) and the sense of its torque about the
    centre of mass (``↺`` counter-clockwise, ``↻`` clockwise, nothing if none), e.g.
    ``f0 +y ↺``."""
    w = platform.wrench_matrix
    out = []
    for i in range(platform.n_thrusters):
        d = platform.directions[i]
        tz = float(w[2, 1 + i])
        turn = " ↺" if tz > 1e-9 else " ↻" if tz < -1e-9 else ""
        out.append(f"f{i} {_direction_text(float(d[0]), float(d[1]))}{turn}")
    return out


REST_SPEED = 1e-3
"""Reference speed [m/s] below which the reference is taken as at rest (:func:`track_errors`)."""


def track_errors(result: SimResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Along-track and cross-track position errors [m] of the truth against the reference.

    The position error e = (x, y) − (x_ref, y_ref) is split along the reference's direction
    of motion t̂ = v_ref / ‖v_ref‖ (along: e · t̂, positive ahead of the reference) and across
    it (cross: e · n̂ with n̂ = t̂ turned +90°, positive to the left of the motion). Where the
    reference is at rest (‖v_ref‖ < :data:`REST_SPEED`) t̂ is the reference's heading (its
    body x axis), so a hold splits the error into the reference pose's body axes. NaN where
    there is no reference."""
    d = result.x[:, :2] - result.x_ref[:, :2]
    v = result.x_ref[:, 3:5]
    speed = np.hypot(v[:, 0], v[:, 1])
    moving = np.nan_to_num(speed) >= REST_SPEED
    theta = result.x_ref[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        tx = np.where(moving, v[:, 0] / np.where(moving, speed, 1.0), np.cos(theta))
        ty = np.where(moving, v[:, 1] / np.where(moving, speed, 1.0), np.sin(theta))
    along = d[:, 0] * tx + d[:, 1] * ty
    cross = -d[:, 0] * ty + d[:, 1] * tx
    return along, cross


def plot_ground_track(result: SimResult, ax: Axes | None = None, radius: float = 0.35) -> Axes:
    """Ground track (x, y) of the truth, the estimate and the reference [m]."""
    ax = _axes(ax, (6, 6))
    if np.isfinite(result.x_ref[:, 0]).any():
        ax.plot(result.x_ref[:, 0], result.x_ref[:, 1], "k--", lw=1.2, label="reference")
    ax.plot(result.x[:, 0], result.x[:, 1], color="C0", lw=1.5, label="truth")
    if np.isfinite(result.x_est[:, 0]).any():
        ax.plot(result.x_est[:, 0], result.x_est[:, 1], color="C1", lw=0.8, alpha=0.8,
                label="estimate")
    ax.plot(result.x[0, 0], result.x[0, 1], "o", color="C0", ms=5)
    # heading arrows every tenth of the run
    step = max(1, len(result.t) // 12)
    k = np.arange(0, len(result.t), step)
    ax.quiver(result.x[k, 0], result.x[k, 1], np.cos(result.x[k, 2]), np.sin(result.x[k, 2]),
              color="C0", width=0.004, scale=18, alpha=0.7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("ground track")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return ax


def _series(
    axes: np.ndarray, result: SimResult, idx: tuple[int, ...], labels: tuple[str, ...],
    scales: tuple[float, ...],
) -> None:
    for ax, i, label, scale in zip(axes, idx, labels, scales, strict=True):
        if np.isfinite(result.x_ref[:, i]).any():
            ax.plot(result.t, scale * result.x_ref[:, i], "k--", lw=1.0, label="reference")
        ax.plot(result.t, scale * result.x[:, i], color="C0", lw=1.2, label="truth")
        if np.isfinite(result.x_est[:, i]).any():
            ax.plot(result.t, scale * result.x_est[:, i], color="C1", lw=0.7, alpha=0.8,
                    label="estimate")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")


def plot_coordinates(result: SimResult, fig: Figure | None = None) -> Figure:
    """x, y [m] and θ [deg] (unwrapped) against time, with the reference."""
    from matplotlib.figure import Figure  # only when drawing: every run imports this module

    fig = fig or Figure(figsize=(8, 6), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    _series(axes, _unwrapped(result), (0, 1, 2), ("x [m]", "y [m]", "θ [deg]"),
            (1.0, 1.0, 180 / np.pi))
    return fig


def _unwrapped(result: SimResult) -> SimResult:
    x = result.x.copy()
    ref = result.x_ref.copy()
    est = result.x_est.copy()
    x[:, 2] = np.unwrap(x[:, 2])
    ok = np.isfinite(ref[:, 2])
    if ok.any():
        ref[ok, 2] = np.unwrap(ref[ok, 2])
        # put the reference on the truth's branch
        ref[:, 2] += 2 * np.pi * np.round((x[ok, 2][0] - ref[ok, 2][0]) / (2 * np.pi))
    ok = np.isfinite(est[:, 2])
    if ok.any():
        est[ok, 2] = np.unwrap(est[ok, 2])
        est[:, 2] += 2 * np.pi * np.round((x[ok, 2][0] - est[ok, 2][0]) / (2 * np.pi))
    return SimResult(result.t, x, ref, est, result.y, result.u, result.meta)


def plot_velocities(result: SimResult, fig: Figure | None = None) -> Figure:
    """ẋ, ẏ [m/s] and θ̇ [deg/s] against time, with the reference."""
    from matplotlib.figure import Figure  # only when drawing: every run imports this module

    fig = fig or Figure(figsize=(8, 6), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    _series(axes, result, (3, 4, 5), ("ẋ [m/s]", "ẏ [m/s]", "θ̇ [deg/s]"),
            (1.0, 1.0, 180 / np.pi))
    return fig


WHEEL_LIMIT_NEAR = 2.0
"""The wheel-speed axis shows the limit lines ±ω_max when the speeds reach at least
1/this of ω_max; otherwise it spans the data and notes the limit (:func:`plot_wheel`)."""


def _finite_span(*arrays: NDArray[np.float64]) -> tuple[float, float] | None:
    values = np.concatenate([np.ravel(a) for a in arrays])
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    return float(values.min()), float(values.max())


def plot_wheel(result: SimResult, fig: Figure | None = None, speed_limit: float | None = None
               ) -> Figure:
    """Wheel torque command [N m] and wheel speed (truth, raw encoder, estimate) [rad/s].

    The speed axis spans the data (with a margin). With ``speed_limit`` ω_max the lines
    ±ω_max are drawn (and in the legend) when the speeds come within a factor
    :data:`WHEEL_LIMIT_NEAR` of it; otherwise the axis stays on the data and its corner
    notes the limit, off the scale."""
    from matplotlib.figure import Figure  # only when drawing: every run imports this module

    fig = fig or Figure(figsize=(8, 5), layout="constrained")
    ax_t, ax_w = fig.subplots(2, 1, sharex=True)
    ax_t.step(result.t, result.u[:, 0], where="post", color="C2", lw=1.0)
    ax_t.set_ylabel("τ [N m]")
    ax_t.grid(True, alpha=0.3)
    ax_t.set_title("reaction wheel")
    ax_w.plot(result.t, result.y[:, 6], ".", color="C7", ms=2, label="encoder (raw)")
    if np.isfinite(result.x_est[:, 6]).any():
        ax_w.plot(result.t, result.x_est[:, 6], color="C1", lw=1.0, label="estimate")
    ax_w.plot(result.t, result.x[:, 6], color="C0", lw=1.0, label="truth")
    span = _finite_span(result.x[:, 6], result.x_est[:, 6], result.y[:, 6])
    lo, hi = span if span is not None else (-1.0, 1.0)
    reach = max(abs(lo), abs(hi))
    if speed_limit is not None and reach * WHEEL_LIMIT_NEAR >= speed_limit:
        for k, s in enumerate((-speed_limit, speed_limit)):
            ax_w.axhline(s, color="r", ls=":", lw=1.0,
                         label=f"limit ±{speed_limit:.3g} rad/s" if k == 0 else None)
        lo, hi = min(lo, -speed_limit), max(hi, speed_limit)
    elif speed_limit is not None:
        ax_w.text(0.01, 0.97, f"limit ±{speed_limit:.3g} rad/s (off the scale)",
                  transform=ax_w.transAxes, ha="left", va="top", fontsize=8, color="r")
    pad = 0.08 * (hi - lo) if hi > lo else max(0.05, 0.1 * abs(hi))
    ax_w.set_ylim(lo - pad, hi + pad)
    ax_w.set_ylabel("ω_w [rad/s]")
    ax_w.set_xlabel("t [s]")
    ax_w.grid(True, alpha=0.3)
    ax_w.legend(loc="best", fontsize=8, ncol=4)
    return fig


def plot_errors(result: SimResult, fig: Figure | None = None) -> Figure:
    """Tracking errors against time: ‖(x, y) − (x_ref, y_ref)‖ [cm], the along-track and
    cross-track errors [cm] (:func:`track_errors`) and |θ − θ_ref| [deg]."""
    from matplotlib.figure import Figure  # only when drawing: every run imports this module

    fig = fig or Figure(figsize=(8, 6), layout="constrained")
    ax_p, ax_a, ax_h = fig.subplots(3, 1, sharex=True)
    d = result.x[:, :3] - result.x_ref[:, :3]
    ax_p.plot(result.t, 100 * np.hypot(d[:, 0], d[:, 1]), color="C3", lw=1.0)
    ax_p.set_ylabel("e_xy [cm]")
    ax_p.set_title("tracking error (truth against the plan)")
    ax_p.set_ylim(bottom=0)
    along, cross = track_errors(result)
    ax_a.axhline(0.0, color="k", lw=0.6, alpha=0.5)
    ax_a.plot(result.t, 100 * along, color="C0", lw=1.0, label="along-track (+ ahead)")
    ax_a.plot(result.t, 100 * cross, color="C1", lw=1.0, label="cross-track (+ left)")
    ax_a.set_ylabel("error [cm]")
    ax_a.legend(loc="upper right", fontsize=8, ncol=2)
    ax_h.plot(result.t, np.degrees(np.abs(wrap(d[:, 2]))), color="C4", lw=1.0)
    ax_h.set_ylabel("e_θ [deg]")
    ax_h.set_xlabel("t [s]")
    ax_h.set_ylim(bottom=0)
    for ax in (ax_p, ax_a, ax_h):
        ax.grid(True, alpha=0.3)
    return fig


def plot_thrusters(result: SimResult, ax: Axes | None = None,
                   valves: Sequence[str] = ()) -> Axes:
    """Raster of the valve commands: one row per thruster, a bar while it is commanded open.
    A thinned run (long runs, see :func:`decimated`) has the fraction of each sample's
    window the valve was open; the bar's height shows it (the duty cycle). ``valves``: the
    rows' labels (:func:`valve_labels`; default ``f0``…)."""
    ax = _axes(ax, (8, 3.5))
    n = result.n_thrusters
    names = list(valves) if len(valves) == n else [f"f{i}" for i in range(n)]
    h = np.median(np.diff(result.t)) if len(result.t) > 1 else 0.1
    duty = np.clip(result.u[:, 1:], 0.0, 1.0)
    binary = bool(np.all((duty == 0.0) | (duty == 1.0)))
    for i in range(n):
        if binary:
            on = np.concatenate(([False], duty[:, i] > 0.5, [False]))
            edges = np.flatnonzero(np.diff(on.astype(np.int8)))
            starts, ends = edges[::2], edges[1::2]  # runs of consecutive open ticks
            bars = [(result.t[a], (b - a) * h) for a, b in zip(starts, ends, strict=True)]
            ax.broken_barh(bars, (i - 0.4, 0.8), facecolors=f"C{i % 10}")
        else:
            t = np.append(result.t, result.t[-1] + h)
            top = np.append(duty[:, i], duty[-1, i])
            ax.fill_between(t, i - 0.4, i - 0.4 + 0.8 * top, step="post", color=f"C{i % 10}",
                            linewidth=0)
    ax.set_yticks(range(n), names)
    ax.set_ylabel("valve: push (body frame), torque", fontsize=8)
    ax.set_ylim(-0.6, n - 0.4)
    ax.set_xlim(result.t[0], result.t[-1] + h)
    ax.set_xlabel("t [s]")
    ax.set_title("thruster firings" if binary else
                 f"thruster duty cycle (fraction open per {h:.3g} s)")
    ax.grid(True, axis="x", alpha=0.3)
    return ax


def plot_floor_wheel(load: FloorLoad, fig: Figure | None = None) -> Figure:
    """The floor's force on the platform (world x, y and its magnitude) [N] and its torque
    about the centre of mass [N m] along the run, and the wheel's angular momentum I_w ω_w
    [N m s] against its limit ±I_w ω_max (the spans at the limit shaded: there the wheel can
    no longer take the torque)."""
    from matplotlib.figure import Figure  # only when drawing: every run imports this module

    fig = fig or Figure(figsize=(8, 6.5), layout="constrained")
    ax_f, ax_t, ax_h = fig.subplots(3, 1, sharex=True)
    t = load.t
    ax_f.plot(t, load.force[:, 0], color="C0", lw=0.9, label="F_x")
    ax_f.plot(t, load.force[:, 1], color="C1", lw=0.9, label="F_y")
    ax_f.plot(t, np.hypot(load.force[:, 0], load.force[:, 1]), color="k", lw=0.8, alpha=0.6,
              label="|F|")
    ax_f.set_ylabel("floor force [N]")
    ax_f.set_title("the floor's push on the platform, and the wheel's momentum")
    ax_f.legend(loc="upper right", fontsize=8, ncol=3)
    ax_t.plot(t, load.torque, color="C2", lw=0.9)
    ax_t.set_ylabel("floor torque [N m]")
    lim = load.momentum_limit
    ax_h.plot(t, load.momentum, color="C0", lw=1.1, label="I_w ω_w")
    for v in (-lim, lim):
        ax_h.axhline(v, color="r", ls=":", lw=1.0)
    at_limit = np.abs(np.nan_to_num(load.momentum)) >= 0.999 * lim
    if at_limit.any():
        ax_h.fill_between(t, -lim, lim, where=at_limit, color="r", alpha=0.12, lw=0,
                          label="at the limit")
    ax_h.set_ylim(-1.15 * lim, 1.15 * lim)
    ax_h.set_ylabel("wheel momentum [N m s]")
    ax_h.set_xlabel("t [s]")
    ax_h.legend(loc="upper right", fontsize=8)
    for ax in (ax_f, ax_t, ax_h):
        ax.grid(True, alpha=0.3)
    return fig


MAX_POINTS = 2048
"""Samples a figure draws at most (:func:`decimated`)."""


def decimation(n: int, max_points: int = MAX_POINTS) -> int:
    """The k of :func:`decimated` for ``n`` samples: every k-th is drawn."""
    return max(1, -(-n // max_points))


def decimated(result: SimResult, max_points: int = MAX_POINTS) -> SimResult:
    """At most ``max_points`` samples: every k-th, each standing for the k from it — its
    states and wheel torque those of the sample, its valves the fraction of the k they were
    open (a firing anywhere in the k shows). A figure 880 pixels wide cannot show more, and
    matplotlib's memory grows with the points."""
    n = len(result.t)
    k = decimation(n, max_points)
    if k <= 1:
        return result
    sel = slice(None, None, k)
    starts = np.arange(0, n, k)
    u = result.u[sel].copy()
    u[:, 1:] = np.add.reduceat(result.u[:, 1:], starts, axis=0) / np.diff(starts, append=n)[
        :, None]
    return SimResult(result.t[sel], result.x[sel], result.x_ref[sel], result.x_est[sel],
                     result.y[sel], u, result.meta)


RUN_FIGURES = ("ground_track", "coordinates", "velocities", "wheel", "errors", "thrusters",
               "floor_wheel")
"""The figures of a run (:func:`save_figures`), in order (``floor_wheel`` when the run's
:class:`~flatfloor.analysis.effort.FloorLoad` is known)."""


def figure_names(load: FloorLoad | None, names: Sequence[str] = RUN_FIGURES) -> list[str]:
    """The figures of ``names`` that can be drawn (``floor_wheel`` needs ``load``)."""
    return [n for n in names if load is not None or n != "floor_wheel"]


PLOT_LIMIT = 1e9
"""Values beyond ±this (a state that diverged, e.g. a platform flung off the floor) are left
out of the figures: a plot's axis cannot span them."""


def plottable(result: SimResult) -> SimResult:
    """``result`` with the state, reference, estimate and measurement values that are not
    finite or beyond :data:`PLOT_LIMIT` set to NaN (gaps in the lines)."""

    def clean(a: NDArray[np.float64]) -> NDArray[np.float64]:
        a = np.asarray(a, dtype=float)
        bad = ~np.isfinite(a) | (np.abs(np.nan_to_num(a)) > PLOT_LIMIT)
        if not bad.any():
            return a
        a = a.copy()
        a[bad] = np.nan
        return a

    return dataclasses.replace(result, x=clean(result.x), x_ref=clean(result.x_ref),
                               x_est=clean(result.x_est), y=clean(result.y))


FIGURE_FORMATS = ("png", "svg", "pdf")
"""The file formats :func:`save_figures` writes (``flatfloor figures --format``)."""


def save_figures(result: SimResult, out_dir: Path, speed_limit: float | None = None,
                 names: Sequence[str] = RUN_FIGURES, load: FloorLoad | None = None,
                 fmt: str = "png", *, label: FigureLabel | None = None) -> list[Path]:
    """Write the run's figures (those of ``names``, of :data:`RUN_FIGURES`) into ``out_dir``
    (created) as ``fmt`` (one of :data:`FIGURE_FORMATS`: PNG at 110 dpi, or the vector SVG
    and PDF); return their paths. ``load``: the floor's wrench and the wheel's momentum at
    the samples of ``result``, for ``floor_wheel`` (left out without it). ``label``: each
    figure's title line and the valves' names (default :meth:`FigureLabel.of_meta` of
    ``result.meta``; no title if that says nothing of the run)."""
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"no figure format {fmt!r} (one of {', '.join(FIGURE_FORMATS)})")
    import matplotlib  # only when drawing: every run imports this module

    matplotlib.use("Agg")
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = decimated(plottable(result))
    stride = decimation(len(result.t))
    label = label if label is not None else FigureLabel.of_meta(result.meta)
    valves = label.valves if label is not None else ()
    plots: dict[str, Callable[[], Figure]] = {
        "ground_track": lambda: plot_ground_track(lines).figure,
        "coordinates": lambda: plot_coordinates(lines),
        "velocities": lambda: plot_velocities(lines),
        "wheel": lambda: plot_wheel(lines, speed_limit=speed_limit),
        "errors": lambda: plot_errors(lines),
        "thrusters": lambda: plot_thrusters(lines, valves=valves).figure,
        "floor_wheel": lambda: plot_floor_wheel(load.every(stride)),  # type: ignore[union-attr]
    }
    unknown = set(names) - set(plots)
    if unknown:
        raise ValueError(f"no figure named {sorted(unknown)[0]!r}")
    paths = []
    for name in figure_names(load, names):  # one at a time: a figure is freed once it is saved
        fig = plots[name]()
        if label is not None:
            fig.suptitle(label.text, fontsize=9, color="0.3")
        path = out_dir / f"{name}.{fmt}"
        atomic_write_with(path, lambda tmp, f=fig: f.savefig(tmp, format=fmt, dpi=110))
        paths.append(path)
        fig.clear()
    return paths
