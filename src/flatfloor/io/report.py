"""The run report: metrics, figures and ``report.html`` from a run or from MCAP logs.

``report.html`` is one self-contained file (no network needed to view it): the metrics beside
the paper's Table 2, an animated replay of the run on the floor's height map (platform
outline and heading, thruster firings, reference and actual track; play, pause, speed,
scrub), the run's plots drawn in the browser from its samples (``report_plot.js``, a small
canvas plotting library of this package: zoom by dragging or with the wheel, double-click to
reset, values under the cursor), and the configuration used. The PNG figures
(:func:`~flatfloor.analysis.figures.save_figures`) are separate files, drawn only when asked.

From a log (:func:`run_from_log`) the run is rebuilt as the recorder sampled it: at each
sample time (the truth's stamps on the controller's period; in a hardware recording without
truth, the reference's stamps, and the truth is then the motion capture) every other topic
holds its latest message by log time. So a simulated run's log gives back the run's metrics:
the tracking errors exactly, the actuator statistics from ``/plant/stats`` (estimated from the
commands where a recording has none) and the timings from the ``flatfloor.run`` metadata.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml
from numpy.typing import NDArray
from PIL import Image

from flatfloor.analysis.effort import EffortModel, FloorLoad
from flatfloor.analysis.figures import (
    FigureLabel,
    decimation,
    plot_thrusters,
    plottable,
    save_figures,
    track_errors,
    valve_labels,
)
from flatfloor.analysis.metrics import METRIC_KEYS, compute_metrics
from flatfloor.analysis.result import SimResult
from flatfloor.atomic import atomic_write, atomic_write_with
from flatfloor.config import Config, build_config
from flatfloor.errors import FlatfloorError
from flatfloor.io.mcap_log import LogData, LogError, TopicData, read_log
from flatfloor.io.outputs import write_json
from flatfloor.messages.topics import (
    CMD_THRUSTERS,
    CMD_WHEEL,
    CONTROLLER_REFERENCE,
    MOCAP_POSE,
    OBSERVER_ESTIMATE,
    PLANNER_TRAJECTORY,
    PLANT_STATS,
    TRUTH_STATE,
    WHEEL_ENCODER,
)
from flatfloor.messages.types import (
    MocapPose,
    PlannedTrajectory,
    PlatformState,
    ReferenceState,
    StateEstimate,
    ThrusterCommand,
    WheelCommand,
    WheelEncoder,
)
from flatfloor.model.se2 import wrap
from flatfloor.sim.actuators import GasSupply
from flatfloor.sim.floor import load_floor

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FIGURE_NAMES = ("ground_track", "coordinates", "velocities", "wheel", "thrusters")

PLOTS: tuple[tuple[str, str], ...] = (
    ("ground_track", "ground track"), ("coordinates", "coordinates"),
    ("velocities", "velocities"), ("wheel", "reaction wheel"),
    ("errors", "tracking errors"), ("thrusters", "thruster firings"),
)
"""The report's plots (``report_plot.js`` draws each by name), in order, with captions;
``floor_wheel`` is drawn in its own section."""

PAPER_TABLE2: tuple[dict[str, Any], ...] = (
    {"label": "Simulated circle, flat floor", "group": "simulated circle", "short": "flat floor",
     "scenario": "circle", "floor": "flat",
     "e_x_m": 0.0238, "e_y_m": 0.0224, "e_xy_paper_m": 0.0327, "e_theta_deg": 4.52},
    {"label": "Simulated circle, with the floor map", "group": "simulated circle",
     "short": "with floor map", "scenario": "circle", "floor": "map",
     "e_x_m": 0.0566, "e_y_m": 0.0506, "e_xy_paper_m": 0.0759, "e_theta_deg": 4.36},
    {"label": "Hardware, straight line", "group": "hardware", "short": "straight line",
     "scenario": "line", "floor": "hardware",
     "e_x_m": 0.256, "e_y_m": 0.200, "e_xy_paper_m": 0.325, "e_theta_deg": 23.8},
    {"label": "Hardware, semicircle", "group": "hardware", "short": "semicircle",
     "scenario": "semicircle", "floor": "hardware",
     "e_x_m": 0.317, "e_y_m": 0.311, "e_xy_paper_m": 0.444, "e_theta_deg": 51.2},
)
"""The paper's Table 2 (Bredenbeck et al.): mean tracking errors. Its e_|x,y| is
√(e_x² + e_y²) of the per-axis mean errors (all four columns agree to three digits), so it is
``e_xy_paper_m`` here; the paper gives no mean of ‖e‖ (``e_xy_m``)."""

_ROWS: tuple[tuple[str, str, float, str], ...] = (
    # key, label, scale, format
    ("e_x_m", "e<sub>x</sub> [cm]", 100.0, "{:.2f}"),
    ("e_y_m", "e<sub>y</sub> [cm]", 100.0, "{:.2f}"),
    ("e_xy_paper_m", "e<sub>|x,y|</sub> = √(e<sub>x</sub>² + e<sub>y</sub>²) [cm]", 100.0,
     "{:.2f}"),
    ("e_xy_m", "e<sub>xy</sub> = mean ‖e‖ [cm]", 100.0, "{:.2f}"),
    ("e_theta_deg", "e<sub>θ</sub> [°]", 1.0, "{:.2f}"),
    ("max_e_xy_m", "max e<sub>xy</sub> [cm]", 100.0, "{:.2f}"),
    ("firings_per_s", "firings [1/s]", 1.0, "{:.2f}"),
    ("valve_open_s", "valve-open time [s]", 1.0, "{:.1f}"),
    ("impulse_Ns", "impulse [N s]", 1.0, "{:.1f}"),
    ("impulse_lower_bound_Ns", "least impulse for the plan [N s]", 1.0, "{:.1f}"),
    ("impulse_ratio", "impulse / least impulse", 1.0, "{:.2f}"),
    ("wheel_saturated_s", "wheel saturated [s]", 1.0, "{:.1f}"),
    ("duration_s", "duration [s]", 1.0, "{:.1f}"),
    ("wall_time_s", "wall time [s]", 1.0, "{:.2f}"),
    ("plan_time_s", "planning time [s]", 1.0, "{:.2f}"),
)

MAX_REPLAY_FRAMES = 6000
MAX_PLOT_POINTS = 4000
"""Samples a report's plot draws at most per series (every k-th of a longer run)."""


class ReportError(FlatfloorError):
    """A log that has too little in it for a report."""


@dataclass
class Geometry:
    """What the replay draws of the platform: radius [m], thruster positions (n, 2) [m] and
    force directions (n, 2), body frame; the wheel's speed limit [rad/s]."""

    radius: float
    positions: NDArray[np.float64]
    directions: NDArray[np.float64]
    forces: NDArray[np.float64]
    wheel_speed_limit: float


@dataclass
class ReportRun:
    """One run as the report shows it.

    result : the sampled run; metrics : the ``metrics.json`` keys; config : the configuration
    as plain data (None if unknown); info : scenario, source, versions, … (strings);
    geometry : the platform drawn in the replay; figures : name → PNG path of the figures
    written beside the report (:func:`write_report` draws them if empty and asked to)
    """

    label: str
    result: SimResult
    metrics: dict[str, Any]
    config: dict[str, Any] | None
    info: dict[str, str]
    geometry: Geometry
    figures: dict[str, Path] = field(default_factory=dict)
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)
    """topic → (ROS 2 type, message count) for a run read from a log."""
    floor: Any = None
    """The run's :class:`~flatfloor.sim.floor.FloorMap` if loaded (else loaded from the
    config for the replay's background)."""
    load: FloorLoad | None = None
    """The floor's wrench and the wheel's momentum along the run (the "Floor and wheel"
    section and figure), None if unknown."""

    @property
    def scenario(self) -> str:
        return self.info.get("scenario", "")

    @property
    def floor_map(self) -> str:
        return str(((self.config or {}).get("floor") or {}).get("map", "unknown"))


# ----------------------------------------------------------------------------- config


def _config_model(config: dict[str, Any] | None) -> Any:
    """The :class:`~flatfloor.config.Config` of logged config data (defaults if None or
    if it no longer validates). Only the sections the report reads (``platform``, ``plant``,
    ``floor``) are validated; the others are left at their defaults, so that a log whose
    other sections this version no longer reads (e.g. a ``modulator:`` with the keys of
    every type) still gives its own platform."""
    if config is None:
        return Config()
    raw = {k: v for k, v in config.items() if k in ("platform", "floor") and isinstance(v, dict)}
    platform = raw.get("platform") or {}
    plant_raw = config.get("plant")
    plant_raw = plant_raw if isinstance(plant_raw, dict) else {}
    plant = {k: v for k, v in plant_raw.items() if platform.get(k) != v}
    raw["plant"] = plant
    try:
        return build_config(raw, "logged config")
    except FlatfloorError:
        return Config()


def figure_label(run: ReportRun) -> FigureLabel:
    """The title line and valve names of a run's figures: its scenario, the config files
    its command line named (``--config``), its seed, and its platform's valves."""
    words = run.info.get("command", "").split()
    files = [w.split("=", 1)[1] if w.startswith("--config=") else words[i + 1]
             for i, w in enumerate(words)
             if w.startswith("--config=") or (w == "--config" and i + 1 < len(words))]
    seed = (run.config or {}).get("seed")
    return FigureLabel.of_run(run.scenario, files, seed if isinstance(seed, int) else None,
                              _config_model(run.config).platform.to_platform())


def geometry_of(config: dict[str, Any] | None) -> Geometry:
    """The platform of a configuration (as the controller models it; the default platform
    when there is no configuration)."""

    cfg = _config_model(config)
    p = cfg.platform.to_platform()
    return Geometry(p.radius, np.array(p.positions), np.array(p.directions),
                    np.array(p.forces), float(cfg.plant.wheel_speed_limit))


# ----------------------------------------------------------------------------- from a log


def _zoh(rows_ns: NDArray[np.int64], td: TopicData | None, width: int,
         extract: Callable[[Any], Any], fill: float) -> NDArray[np.float64]:
    """Each row's latest message of a topic by log time (zero-order hold), shape (M, width)."""
    out = np.full((len(rows_ns), width), fill, dtype=float)
    if td is None or not td.messages:
        return out
    idx = np.searchsorted(td.log_times, rows_ns, side="right") - 1
    ok = idx >= 0
    if ok.any():
        values = np.array([extract(m) for m in td.messages], dtype=float).reshape(-1, width)
        out[ok] = values[idx[ok]]
    return out


def _last_per_stamp(td: TopicData) -> tuple[NDArray[np.int64], list[Any]]:
    stamps = np.array([m.stamp_ns for m in td.messages], dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    stamps = stamps[order]
    msgs = [td.messages[i] for i in order]
    keep = np.append(stamps[1:] != stamps[:-1], True)
    return stamps[keep], [m for m, k in zip(msgs, keep, strict=True) if k]


def result_from_log(log: LogData) -> tuple[SimResult, dict[str, Any]]:
    """Rebuild the sampled run of a log.

    Returns the :class:`SimResult` and what else the metrics need: ``stats`` (the last
    ``/plant/stats`` values or None), ``trajectory_end_s``, ``truth_from`` (the topic the
    truth came from).

    Raises
    ------
    ReportError : no truth and no motion-capture pose in the log
    """
    truth = log.first_of(PlatformState, preferred=TRUTH_STATE)
    mocap = log.first_of(MocapPose, preferred=MOCAP_POSE)
    ref = log.first_of(ReferenceState, preferred=CONTROLLER_REFERENCE)
    est = log.first_of(StateEstimate, preferred=OBSERVER_ESTIMATE)
    enc = log.first_of(WheelEncoder, preferred=WHEEL_ENCODER)
    thr = log.first_of(ThrusterCommand, preferred=CMD_THRUSTERS)
    whl = log.first_of(WheelCommand, preferred=CMD_WHEEL)
    traj = log.first_of(PlannedTrajectory, preferred=PLANNER_TRAJECTORY)
    if truth is None and mocap is None:
        found = ", ".join(sorted({*log.topics, *log.other_topics})) or "no topics"
        raise ReportError(
            f"{log.path}: no flatfloor topics to report on: needs {TRUTH_STATE} "
            f"(nav_msgs/Odometry or flatfloor_msgs/PlatformState) or {MOCAP_POSE} "
            f"(geometry_msgs/PoseStamped), found {found}"
        )
    end_ns: int | None = int(ref.log_times[-1]) if ref is not None and ref.messages else None
    if truth is not None:
        rows, truth_msgs = _last_per_stamp(truth)
        if end_ns is not None:
            keep = rows <= end_ns
            rows = rows[keep]
            truth_msgs = [m for m, k in zip(truth_msgs, keep, strict=True) if k]
        x = np.array([m.x for m in truth_msgs], dtype=float).reshape(-1, 7)
        truth_from = truth.topic
    else:
        assert mocap is not None
        rows = (np.unique(ref.log_times) if ref is not None else np.unique(mocap.log_times))
        x = np.full((len(rows), 7), np.nan)
        x[:, :6] = _zoh(rows, mocap, 6, lambda m: m.as_vector(), np.nan)
        truth_from = mocap.topic
        x[:, 6] = _zoh(rows, enc, 1, lambda m: m.speed, np.nan)[:, 0]
        if len(rows) > 2 and not np.isfinite(x[:, 3]).any():
            t = rows / 1e9
            ok = np.isfinite(x[:, 0])
            if ok.sum() > 2:
                for i in range(3):
                    xi = np.unwrap(x[ok, i]) if i == 2 else x[ok, i]
                    x[ok, 3 + i] = np.gradient(xi, t[ok])
    if len(rows) == 0:
        raise ReportError(f"{log.path}: the log holds no samples")
    result = SimResult(
        t=rows / 1e9,
        x=x,
        x_ref=_zoh(rows, ref, 7, lambda m: m.x, np.nan),
        x_est=_zoh(rows, est, 7, lambda m: m.x, np.nan),
        y=np.column_stack([
            _zoh(rows, mocap, 6, lambda m: m.as_vector(), np.nan),
            _zoh(rows, enc, 1, lambda m: m.speed, np.nan),
        ]),
        u=np.column_stack([
            _zoh(rows, whl, 1, lambda m: m.torque, 0.0),
            _zoh(rows, thr, _n_thrusters(thr), lambda m: m.on, 0.0),
        ]),
    )
    stats_td = log.topics.get(PLANT_STATS)
    stats = None
    if stats_td is not None and stats_td.messages:
        s = stats_td.messages[-1]
        stats = {"impulse_Ns": s.impulse_Ns, "valve_open_s": s.valve_open_s,  # type: ignore[attr-defined]
                 "wheel_saturated_s": s.wheel_saturated_s,  # type: ignore[attr-defined]
                 "gas_used_kg": s.gas_used_kg, "gas_usable_kg": s.gas_usable_kg}  # type: ignore[attr-defined]
    traj_end = None
    if traj is not None and traj.messages:
        tr = traj.messages[-1]
        traj_end = float(tr.t[-1]) if len(tr.t) else None  # type: ignore[attr-defined]
        result.meta["trajectory_knots"] = tr
    return result, {"stats": stats, "trajectory_end_s": traj_end, "truth_from": truth_from}


def _n_thrusters(td: TopicData | None) -> int:
    """The valves per thruster command (8 without any); a ReportError if the commands do
    not all have the same number."""
    if td is None or not td.messages:
        return 8
    sizes = {len(m.on) for m in td.messages}  # type: ignore[attr-defined]
    if len(sizes) > 1:
        raise ReportError(f"{td.topic}: the commands hold {min(sizes)} to {max(sizes)} valves; "
                          "every command must hold one per thruster")
    return sizes.pop()


def _float_or_none(v: str | None) -> float | None:
    if v is None or v in ("", "None", "null"):
        return None
    try:
        return float(v)
    except ValueError:
        return None


def metrics_from_log(log: LogData, result: SimResult, extra: dict[str, Any],
                     geometry: Geometry, bound: EffortModel | None = None) -> dict[str, Any]:
    """``metrics.json`` of a log: tracking errors from the rebuilt run; impulse, valve time,
    wheel saturation and gas from ``/plant/stats`` (else from the commands and the encoder,
    and the gas as the impulse over the config's ``plant.gas.isp``);
    duration and timings from the ``flatfloor.run`` metadata (else the plan's end and None);
    the impulse's lower bound from ``bound`` (:func:`effort_of_log`; None: null)."""
    run = log.metadata.get("flatfloor.run", {})
    duration = _float_or_none(run.get("duration_s"))
    t_last = float(result.t[-1])
    if duration is None:
        end = extra.get("trajectory_end_s")
        duration = min(end, t_last) if end is not None else t_last
    stats = extra.get("stats")
    if stats is None:
        dt = np.diff(result.t, append=result.t[-1] + (np.median(np.diff(result.t))
                                                       if len(result.t) > 1 else 0.0))
        on = result.u[:, 1:] > 0.5
        forces = geometry.forces if len(geometry.forces) == on.shape[1] else np.full(
            on.shape[1], 10.0)
        speed = result.x[:, 6] if np.isfinite(result.x[:, 6]).any() else result.y[:, 6]
        sat = np.abs(np.nan_to_num(speed)) >= 0.999 * geometry.wheel_speed_limit
        stats = {
            "valve_open_s": float(np.sum(on.sum(axis=1) * dt)),
            "impulse_Ns": float(np.sum((on * forces).sum(axis=1) * dt)),
            "wheel_saturated_s": float(np.sum(sat * dt)),
        }
    if not stats.get("gas_usable_kg"):  # no gas in the log: the ideal supply of its config
        gas = GasSupply.from_config(_config_model(log.config()).plant.gas)
        stats = {**stats, "gas_used_kg": gas.mass_of_impulse(stats["impulse_Ns"]),
                 "gas_usable_kg": gas.usable_kg}
    wall = _float_or_none(run.get("wall_time_s"))
    plan = _float_or_none(run.get("plan_time_s"))
    m = compute_metrics(result, duration_s=duration, wall_time_s=wall or 0.0,
                        plan_time_s=plan or 0.0, bound=bound, **stats)
    m["wall_time_s"] = wall
    m["plan_time_s"] = plan
    return {k: m[k] for k in METRIC_KEYS}


def run_from_log(path: str | Path, label: str | None = None) -> ReportRun:
    """A :class:`ReportRun` from an MCAP log (of a run, or a recording of the platform).

    Raises
    ------
    LogError, ReportError : the log cannot be read, or what it holds is not what a
        flatfloor log holds (one line naming it).
    """
    try:
        return _run_from_log(path, label)
    except FlatfloorError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, AttributeError) as e:
        raise LogError(f"{path}: not a log flatfloor can read ({type(e).__name__}: {e})"
                       ) from e


def _run_from_log(path: str | Path, label: str | None) -> ReportRun:
    log = read_log(path)
    result, extra = result_from_log(log)
    config = log.config()
    dropped = []
    if config is not None:  # sections that are not mappings are not read (and said so)
        dropped = [k for k, v in config.items() if not isinstance(v, dict) and k != "seed"]
        config = {k: v for k, v in config.items() if k not in dropped}
    geometry = geometry_of(config)
    n_valves = result.u.shape[1] - 1
    if log.first_of(ThrusterCommand, preferred=CMD_THRUSTERS) is not None and \
            n_valves != len(geometry.positions):
        raise ReportError(f"{path}: its thruster commands hold {n_valves} valves, but its "
                          f"platform has {len(geometry.positions)} thrusters")
    effort = effort_of_log(config)
    bound = effort if "trajectory_knots" in result.meta else None  # free motion: no plan
    metrics = metrics_from_log(log, result, extra, geometry, bound)
    info = dict(log.metadata.get("flatfloor", {}))
    info.setdefault("scenario", log.metadata.get("flatfloor.run", {}).get("scenario", ""))
    info["source"] = str(path)
    info["truth"] = extra["truth_from"]
    notes = []
    if not log.complete:
        notes.append("the log ends without its summary: the run that wrote it did not finish")
    status = log.metadata.get("flatfloor.run", {}).get("status", "")
    if status and status != "complete":
        notes.append(f"the run was {status}" if status.startswith(("interrupted", "terminated"))
                     else f"the run {status}")
    if dropped:
        notes.append(f"the logged config's {', '.join(dropped)} not read (not mappings)")
    if notes:
        info["note"] = "; ".join(notes)
    events = log.metadata.get("flatfloor.events", {}).get("json")
    if events:
        result.meta["events"] = logged_events(events, path)
    topics = {t: (td.type_name, len(td.messages)) for t, td in sorted(log.topics.items())}
    topics.update({t: (ty, 0) for t, ty in log.other_topics.items()})
    return ReportRun(label or Path(path).parent.name or Path(path).stem, result, metrics,
                     config, info, geometry, topics=topics,
                     floor=effort.floor if effort is not None else None,
                     load=FloorLoad.of_run(effort, result.t, result.x) if effort else None)


def logged_events(text: str, path: str | Path) -> list[dict[str, Any]]:
    """The events of a log's ``flatfloor.events`` metadata: a JSON list of entries with a
    time ``t`` [s], a ``source`` and an ``event``; a one-line LogError otherwise."""
    try:
        events = json.loads(text)
    except ValueError:
        raise LogError(f"{path}: its metadata 'flatfloor.events' is not JSON") from None
    ok = isinstance(events, list) and all(
        isinstance(e, dict) and isinstance(e.get("t"), int | float)
        and not isinstance(e.get("t"), bool) and math.isfinite(e["t"])
        and isinstance(e.get("source"), str) and isinstance(e.get("event"), str)
        for e in events)
    if not ok:
        raise LogError(f"{path}: its metadata 'flatfloor.events' is not a list of events "
                       "{t, source, event}")
    return events


def effort_of_log(config: dict[str, Any] | None) -> EffortModel | None:
    """The least-thrust model of a logged run: its plant and floor, from the logged
    configuration (the defaults without one); None when the floor cannot be loaded. A log
    with a planned trajectory gets its ``impulse_lower_bound_Ns`` from it."""
    try:
        return EffortModel.from_config(_config_model(config))
    except (FlatfloorError, OSError):
        return None


# ----------------------------------------------------------------------------- figures


def _save(fig: Figure, path: Path) -> Path:
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    return path


def comparison_figures(runs: Sequence[ReportRun], out_dir: Path) -> dict[str, Path]:
    """Figures with the runs overlaid: ground track, coordinates, tracking errors, wheel and
    thruster firings. Returns name → PNG path."""
    # matplotlib only when a figure is drawn: the report's reader stays light
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure  # after use("Agg"), for the same reason

    out_dir.mkdir(parents=True, exist_ok=True)
    colors = ("C0", "C3", "C2", "C4")
    figs: dict[str, Figure] = {}

    fig = Figure(figsize=(6.5, 6), layout="constrained")
    ax = fig.add_subplot()
    for k, run in enumerate(runs):
        r, c = run.result, colors[k % 4]
        if np.isfinite(r.x_ref[:, 0]).any():
            ax.plot(r.x_ref[:, 0], r.x_ref[:, 1], "--", color=c, lw=0.9, alpha=0.6,
                    label=f"{run.label}: reference")
        ax.plot(r.x[:, 0], r.x[:, 1], color=c, lw=1.5, label=f"{run.label}: actual")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="ground track")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    figs["compare_ground_track"] = fig

    fig = Figure(figsize=(8, 6), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for k, run in enumerate(runs):
        r, c = run.result, colors[k % 4]
        for i, (ax, scale) in enumerate(zip(axes, (1.0, 1.0, 180 / np.pi), strict=True)):
            xi = np.unwrap(r.x[:, i]) if i == 2 else r.x[:, i]
            ax.plot(r.t, scale * xi, color=c, lw=1.2, label=run.label)
            ok = np.isfinite(r.x_ref[:, i])
            if ok.any():
                ri = r.x_ref[:, i].copy()
                if i == 2:
                    ri[ok] = np.unwrap(ri[ok])
                    ri += 2 * np.pi * np.round((xi[ok][0] - ri[ok][0]) / (2 * np.pi))
                ax.plot(r.t, scale * ri, "--", color=c, lw=0.8, alpha=0.6)
    for ax, lab in zip(axes, ("x [m]", "y [m]", "θ [deg]"), strict=True):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title("coordinates (dashed: reference)")
    axes[-1].set_xlabel("t [s]")
    figs["compare_coordinates"] = fig

    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax_xy, ax_th = fig.subplots(2, 1, sharex=True)
    for k, run in enumerate(runs):
        r, c = run.result, colors[k % 4]
        d = r.x[:, :3] - r.x_ref[:, :3]
        ax_xy.plot(r.t, 100 * np.hypot(d[:, 0], d[:, 1]), color=c, lw=1.0, label=run.label)
        ax_th.plot(r.t, np.degrees(np.abs(wrap(d[:, 2]))), color=c, lw=1.0)
    ax_xy.set(ylabel="e_xy [cm]", title="tracking errors")
    ax_th.set(ylabel="|e_θ| [deg]", xlabel="t [s]")
    for ax in (ax_xy, ax_th):
        ax.grid(True, alpha=0.3)
    ax_xy.legend(fontsize=8)
    figs["compare_errors"] = fig

    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax_t, ax_w = fig.subplots(2, 1, sharex=True)
    for k, run in enumerate(runs):
        r, c = run.result, colors[k % 4]
        ax_t.step(r.t, r.u[:, 0], where="post", color=c, lw=0.9, label=run.label)
        w = r.x[:, 6] if np.isfinite(r.x[:, 6]).any() else r.y[:, 6]
        ax_w.plot(r.t, w, color=c, lw=1.0)
    lim = runs[0].geometry.wheel_speed_limit
    for s in (-lim, lim):
        ax_w.axhline(s, color="r", ls=":", lw=1.0)
    ax_t.set(ylabel="τ [N m]", title="reaction wheel")
    ax_w.set(ylabel="ω_w [rad/s]", xlabel="t [s]")
    for ax in (ax_t, ax_w):
        ax.grid(True, alpha=0.3)
    ax_t.legend(fontsize=8)
    figs["compare_wheel"] = fig

    fig = Figure(figsize=(8, 1.2 + 1.6 * len(runs)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(runs), 1, sharex=True))
    for ax, run in zip(axes, runs, strict=True):
        plot_thrusters(run.result, ax)
        ax.set_title(f"thruster firings: {run.label}", fontsize=9)
    figs["compare_thrusters"] = fig

    return {name: _save(f, out_dir / f"{name}.png") for name, f in figs.items()}


# ----------------------------------------------------------------------------- floor image


def floor_image(config: dict[str, Any] | None, px_per_m: float = 20.0, upsample: int = 4,
                floor: Any = None) -> tuple[str, list[float], list[float]] | None:
    """The floor's height map over its usable area as a PNG data URI, the area's extent
    ``[x_min, x_max, y_min, y_max]`` [m] and the height range shown ``[lo, hi]`` [mm]; None
    for a flat floor or a map that cannot be loaded.

    The height is evaluated every 1/``px_per_m`` m (the map is smooth over centimetres) and
    the image upsampled ``upsample`` times (bicubic). ``floor``: the
    :class:`~flatfloor.sim.floor.FloorMap` if it is loaded already."""
    cfg = _config_model(config)
    if cfg.floor.map == "flat" and not cfg.floor.featured:
        return None
    if floor is None:
        try:
            floor = load_floor(cfg.floor)
        except (FlatfloorError, OSError):
            return None
    if floor.flat:
        return None
    ax, ay = (float(v) for v in cfg.floor.area)
    nx, ny = max(2, int(ax * px_per_m)), max(2, int(ay * px_per_m))
    xs = (np.arange(nx) + 0.5) / nx * ax - ax / 2
    ys = ay / 2 - (np.arange(ny) + 0.5) / ny * ay  # image row 0 is the top (max y)
    h = np.asarray(floor.height(xs[None, :], ys[:, None]), dtype=float) * 1000.0
    lo, hi = float(np.min(h)), float(np.max(h))
    v = (h - lo) / (hi - lo) if hi > lo else np.zeros_like(h)
    rgb = _colormap(v)
    image = Image.fromarray(rgb, "RGB").resize((nx * upsample, ny * upsample),
                                               Image.Resampling.BICUBIC)
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    uri = "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()
    return uri, [-ax / 2, ax / 2, -ay / 2, ay / 2], [lo, hi]


_CMAP_STOPS = np.array([  # low → high: grey-green, sage, sand, warm white
    [0.00, 96, 116, 104],
    [0.35, 140, 158, 136],
    [0.70, 206, 196, 160],
    [1.00, 249, 243, 228],
])


def _colormap(v: NDArray[np.float64]) -> NDArray[np.uint8]:
    """A muted height colour map (RGB uint8) for values in [0, 1]."""
    s = _CMAP_STOPS
    out = np.empty((*v.shape, 3))
    for c in range(3):
        out[..., c] = np.interp(v, s[:, 0], s[:, 1 + c])
    return np.clip(out, 0, 255).astype(np.uint8)


def colormap_css() -> str:
    """The height colour map as a CSS gradient (for the legend)."""
    stops = ", ".join(f"rgb({int(r)},{int(g)},{int(b)}) {p * 100:.0f}%" for p, r, g, b in
                      _CMAP_STOPS)
    return f"linear-gradient(to right, {stops})"


# ----------------------------------------------------------------------------- HTML


def _replay_data(run: ReportRun) -> dict[str, Any]:
    r = run.result
    n = len(r.t)
    step = max(1, math.ceil(n / MAX_REPLAY_FRAMES))
    k = np.arange(0, n, step)

    def arr(a: NDArray[np.float64], digits: int = 4) -> list[float | None]:
        a = np.round(np.asarray(a, dtype=float), digits)
        return [None if not math.isfinite(v) else float(v) for v in a]

    on = r.u[:, 1:] > 0.0  # (a thinned run has the fraction of its window a valve was open)
    if step > 1:  # a firing anywhere in a frame's window shows in that frame
        on = np.array([on[i:i + step].any(axis=0) for i in k]).reshape(len(k), -1)
    else:
        on = on[k]
    bits = (on * (1 << np.arange(on.shape[1]))).sum(axis=1).astype(int).tolist()
    wheel = r.x[:, 6] if np.isfinite(r.x[:, 6]).any() else r.y[:, 6]
    g = run.geometry
    return {
        "label": run.label,
        "t": arr(r.t[k], 3),
        "x": arr(r.x[k, 0]), "y": arr(r.x[k, 1]), "th": arr(r.x[k, 2]),
        "rx": arr(r.x_ref[k, 0]), "ry": arr(r.x_ref[k, 1]), "rth": arr(r.x_ref[k, 2]),
        "ex": arr(r.x_est[k, 0]), "ey": arr(r.x_est[k, 1]),
        "on": bits,
        "wheel": arr(wheel[k], 2),
        "tau": arr(r.u[k, 0], 3),
        "radius": g.radius,
        "thrusters": [[float(p[0]), float(p[1]), float(d[0]), float(d[1])]
                      for p, d in zip(g.positions, g.directions, strict=True)],
        "wheel_limit": g.wheel_speed_limit,
    }


def _numbers(a: Any, digits: int) -> list[float | None]:
    """``a`` rounded to ``digits`` decimals as JSON numbers (None where not finite)."""
    a = np.round(np.asarray(a, dtype=float), digits)
    return [v if math.isfinite(v) else None for v in a.tolist()]


def _intervals(t: NDArray[np.float64], on: NDArray[np.bool_], h: float) -> list[list[float]]:
    """The spans [start, end] [s] where ``on`` holds, each sample standing for ``h`` s."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], on.astype(np.int8), [0]))))
    return [[round(float(t[a]), 4), round(float(t[b - 1]) + h, 4)]
            for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _valve_names(run: ReportRun, n: int) -> list[str]:
    """The valves' names (:func:`~flatfloor.analysis.figures.valve_labels`) of the run's
    logged platform; ``f0`` … where its thrusters are not the commands' valves."""
    names = valve_labels(_config_model(run.config).platform.to_platform())
    return names if len(names) == n else [f"f{i}" for i in range(n)]


def plot_data(run: ReportRun, max_points: int = MAX_PLOT_POINTS) -> dict[str, Any]:
    """What the report's plots draw of ``run`` (``report_plot.js``): its samples (every k-th
    of at most ``max_points``; values beyond the plottable range as gaps) in SI units, but
    angles [deg] and errors [cm]; each valve's open spans [s] from every sample; the floor's
    force [N], torque [N m] and the wheel's momentum [N m s] when the load is known."""
    r = plottable(run.result)
    n = len(r.t)
    k = slice(None, None, decimation(n, max_points))
    deg = 180.0 / np.pi

    def unwrapped(a: NDArray[np.float64], like: NDArray[np.float64] | None) -> NDArray[np.float64]:
        a = a.copy()
        ok = np.isfinite(a)
        if ok.any():
            a[ok] = np.unwrap(a[ok])
            if like is not None and np.isfinite(like).any():
                first = like[np.isfinite(like)][0]
                a += 2 * np.pi * np.round((first - a[ok][0]) / (2 * np.pi))
        return a

    th = unwrapped(r.x[:, 2], None)
    d = r.x[:, :3] - r.x_ref[:, :3]
    along, cross = track_errors(r)
    h = float(np.median(np.diff(r.t))) if n > 1 else 0.1
    duty = np.nan_to_num(r.u[:, 1:])
    series: dict[str, Any] = {
        "t": _numbers(r.t[k], 4),
        "x": _numbers(r.x[k, 0], 5), "y": _numbers(r.x[k, 1], 5), "th": _numbers(deg * th[k], 3),
        "rx": _numbers(r.x_ref[k, 0], 5), "ry": _numbers(r.x_ref[k, 1], 5),
        "rth": _numbers(deg * unwrapped(r.x_ref[:, 2], th)[k], 3),
        "ex": _numbers(r.x_est[k, 0], 5), "ey": _numbers(r.x_est[k, 1], 5),
        "eth": _numbers(deg * unwrapped(r.x_est[:, 2], th)[k], 3),
        "vx": _numbers(r.x[k, 3], 5), "vy": _numbers(r.x[k, 4], 5),
        "om": _numbers(deg * r.x[k, 5], 4),
        "rvx": _numbers(r.x_ref[k, 3], 5), "rvy": _numbers(r.x_ref[k, 4], 5),
        "rom": _numbers(deg * r.x_ref[k, 5], 4),
        "evx": _numbers(r.x_est[k, 3], 5), "evy": _numbers(r.x_est[k, 4], 5),
        "eom": _numbers(deg * r.x_est[k, 5], 4),
        "tau": _numbers(r.u[k, 0], 4),
        "w": _numbers(r.x[k, 6], 3), "ew": _numbers(r.x_est[k, 6], 3),
        "mw": _numbers(r.y[k, 6], 3),
        "exy": _numbers(100 * np.hypot(d[k, 0], d[k, 1]), 4),
        "along": _numbers(100 * along[k], 4), "cross": _numbers(100 * cross[k], 4),
        "eth_err": _numbers(deg * np.abs(wrap(d[k, 2])), 4),
        "valves": [_intervals(r.t, duty[:, i] > 0.0, h) for i in range(duty.shape[1])],
        "valve_labels": _valve_names(run, duty.shape[1]),
        "wheel_limit": float(run.geometry.wheel_speed_limit),
    }
    load = run.load
    if load is not None and len(load.t) == n:
        series["load"] = {
            "fx": _numbers(load.force[k, 0], 4), "fy": _numbers(load.force[k, 1], 4),
            "f": _numbers(np.hypot(load.force[k, 0], load.force[k, 1]), 4),
            "torque": _numbers(load.torque[k], 5), "momentum": _numbers(load.momentum[k], 4),
            "limit": float(load.momentum_limit),
        }
    return series


def paper_column(scenario: str, floor_map: str) -> int | None:
    """Which column of the paper's Table 2 a run compares with (None: none)."""
    if scenario == "circle":
        return 0 if floor_map == "flat" else 1
    if scenario == "line":
        return 2
    if scenario == "semicircle":
        return 3
    return None


def _fmt(v: Any, scale: float, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return fmt.format(v * scale)


def metrics_table_html(runs: Sequence[ReportRun]) -> str:
    """The metrics of the runs with the paper's Table 2 beside them (the comparable paper
    column highlighted)."""
    cols = [paper_column(r.scenario, r.floor_map) for r in runs]
    groups: list[tuple[str, int]] = []
    for p in PAPER_TABLE2:
        if groups and groups[-1][0] == p["group"]:
            groups[-1] = (p["group"], groups[-1][1] + 1)
        else:
            groups.append((p["group"], 1))
    top = (f'<tr class="group"><th></th><th colspan="{len(runs)}">flatfloor</th>'
           + "".join(f'<th colspan="{n}" class="paper">paper · {html.escape(g)}</th>'
                     for g, n in groups) + "</tr>")
    head = "".join(
        f'<th class="run run{i}">{html.escape(r.label)}<br><span class="sub">'
        f'{html.escape(r.scenario or "run")} · {html.escape(r.floor_map)}</span></th>'
        for i, r in enumerate(runs))
    head += "".join(
        f'<th class="paper{" match" if j in cols else ""}">{html.escape(p["short"])}</th>'
        for j, p in enumerate(PAPER_TABLE2))
    body = []
    for key, label, scale, fmt in _ROWS:
        cells = "".join(f'<td class="run run{i}">{_fmt(r.metrics.get(key), scale, fmt)}</td>'
                        for i, r in enumerate(runs))
        for j, p in enumerate(PAPER_TABLE2):
            cls = "paper match" if j in cols else "paper"
            cells += f'<td class="{cls}">{_fmt(p.get(key), scale, "{:#.3g}")}</td>'
        body.append(f"<tr><th>{label}</th>{cells}</tr>")
    return ('<div class="tablewrap"><table class="metrics"><thead>' + top
            + f"<tr><th></th>{head}</tr></thead><tbody>" + "".join(body)
            + "</tbody></table></div>")


def _config_yaml(config: dict[str, Any] | None) -> str:
    if config is None:
        return "(the log holds no configuration)"
    return yaml.safe_dump(config, sort_keys=False, allow_unicode=True)


def _template(name: str) -> str:
    return resources.files("flatfloor.io").joinpath(name).read_text("utf-8")


def _json_for_script(data: Any) -> str:
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return text.replace("</", "<\\/")


def events_html(events: Sequence[Mapping[str, Any]] | None) -> str:
    """The run's faults and other events (``events.json``) as a table, or nothing."""
    if not events:
        return ""
    rows = "".join(
        f"<tr><td>{float(e['t']):.1f}</td><td>{html.escape(str(e['source']))}</td>"
        f"<td>{html.escape(str(e['event']))}"
        + (f" (×{e['count']} until {float(e['until']):.1f} s)" if e.get("count", 1) > 1 else "")
        + "</td></tr>"
        for e in events
    )
    return (f'<h4>faults and events</h4><table class="topics events"><tr><th>t [s]</th>'
            f"<th>source</th><th>event</th></tr>{rows}</table>")


def floor_wheel_stats(load: FloorLoad) -> dict[str, float | None]:
    """What the "Floor and wheel" section tabulates of a run's :class:`FloorLoad`: the
    floor force's RMS and largest magnitude [N], its torque's [N m], the wheel's momentum
    limit [N m s], the time at that limit [s] (samples at 99.9 % of it or more, times the
    sample period) and when it was first reached [s] (None: never)."""
    f = np.hypot(load.force[:, 0], load.force[:, 1])
    ok = np.isfinite(f) & np.isfinite(load.torque)
    t = load.t
    at = np.abs(np.nan_to_num(load.momentum)) >= 0.999 * load.momentum_limit
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0

    def stat(a: NDArray[np.float64], fn: Callable[[Any], Any]) -> float | None:
        return float(fn(a[ok])) if ok.any() else None

    return {
        "force_rms_N": stat(f, lambda a: np.sqrt(np.mean(a * a))),
        "force_max_N": stat(f, np.max),
        "torque_rms_Nm": stat(load.torque, lambda a: np.sqrt(np.mean(a * a))),
        "torque_max_Nm": stat(np.abs(load.torque), np.max),
        "momentum_limit_Nms": float(load.momentum_limit),
        "at_limit_s": float(np.count_nonzero(at) * dt),
        "first_at_limit_s": float(t[np.argmax(at)]) if at.any() else None,
    }


_FLOOR_ROWS: tuple[tuple[str, str, str], ...] = (
    ("force_rms_N", "floor force, RMS [N]", "{:.2f}"),
    ("force_max_N", "floor force, largest [N]", "{:.2f}"),
    ("torque_rms_Nm", "floor torque, RMS [N m]", "{:.3f}"),
    ("torque_max_Nm", "floor torque, largest [N m]", "{:.3f}"),
    ("momentum_limit_Nms", "wheel momentum limit I<sub>w</sub>ω<sub>max</sub> [N m s]",
     "{:.2f}"),
    ("at_limit_s", "wheel at its limit [s]", "{:.1f}"),
    ("first_at_limit_s", "wheel first at its limit [s]", "{:.1f}"),
)


def floor_wheel_html(runs: Sequence[ReportRun]) -> str:
    """The "Floor and wheel" section: what the floor did to each run (its force and torque)
    against what the wheel could hold (its momentum limit), with the least impulse the plan
    needed on this floor (``impulse_lower_bound_Ns``) and the delivered impulse over it; for
    the plot of the floor's force and torque and the wheel's momentum along the runs.
    Empty when no run's load is known."""
    known = [(i, r) for i, r in enumerate(runs) if r.load is not None]
    if not known:
        return ""
    head = "".join(f'<th class="run run{i}">{html.escape(r.label)}</th>' for i, r in known)
    stats = [floor_wheel_stats(r.load) for _, r in known]  # type: ignore[arg-type]
    body = []
    for key, label, fmt in _FLOOR_ROWS:
        cells = "".join(f'<td class="run run{i}">{_fmt(st[key], 1.0, fmt)}</td>'
                        for (i, _), st in zip(known, stats, strict=True))
        body.append(f"<tr><th>{label}</th>{cells}</tr>")
    for key, label, fmt in (("impulse_lower_bound_Ns", "least impulse for the plan [N s]",
                             "{:.1f}"),
                            ("impulse_ratio", "impulse / least impulse", "{:.2f}")):
        cells = "".join(f'<td class="run run{i}">{_fmt(r.metrics.get(key), 1.0, fmt)}</td>'
                        for i, r in known)
        body.append(f"<tr><th>{label}</th>{cells}</tr>")
    table = (f'<div class="tablewrap"><table class="metrics"><thead><tr><th></th>{head}'
             f"</tr></thead><tbody>{''.join(body)}</tbody></table></div>")
    figure = ('<figure class="plot" data-plot="floor_wheel"><figcaption>floor force and '
              "torque, wheel momentum</figcaption></figure>")
    return ('<section><h2 class="section">Floor and wheel</h2><div class="card">'
            f'<div class="figures">{figure}</div>{table}<p class="note">The floor\'s push '
            "and torque at the truth's pose (each pad down its local slope), and the wheel's "
            "angular momentum against the most it can hold: a torque the wheel can no longer "
            "take falls to the thrusters. The least impulse is the thrust the plan's "
            "accelerations needed against this floor, with the wheel taking every torque."
            "</p></div></section>")


def render_html(runs: Sequence[ReportRun], title: str | None = None) -> str:
    """``report.html`` for one run, or several overlaid (their plots drawn in the browser
    from :func:`plot_data`)."""
    first = runs[0]
    if title is None:
        title = " vs ".join(r.label for r in runs) if len(runs) > 1 else (
            f"{first.scenario or 'run'} — {first.label}")
    floor = floor_image(first.config, floor=first.floor)
    data = {
        "runs": [_replay_data(r) for r in runs],
        "plots": [plot_data(r) for r in runs],
        "floor": None if floor is None else {"image": floor[0], "extent": floor[1],
                                             "range_mm": floor[2]},
        "area": list(_config_model(first.config).floor.area),
    }
    fig_html = "".join(
        f'<figure class="plot" data-plot="{name}"><figcaption>{html.escape(caption)}'
        "</figcaption></figure>" for name, caption in PLOTS)
    info_rows = []
    for i, run in enumerate(runs):
        keys = ("scenario", "source", "truth", "seed", "flatfloor", "python", "numpy",
                "scipy", "casadi", "mcap", "created_utc", "command", "note")
        cells = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(run.info[k]))}"
                        "</td></tr>" for k in keys if run.info.get(k))
        topics = "".join(f"<tr><td><code>{html.escape(t)}</code></td><td>{html.escape(ty)}"
                         f"</td><td>{n}</td></tr>" for t, (ty, n) in run.topics.items())
        topics_html = (f'<table class="topics"><tr><th>topic</th><th>ROS 2 type</th>'
                       f"<th>messages</th></tr>{topics}</table>" if topics else "")
        info_rows.append(
            f'<div class="card"><h3 class="run{i}">{html.escape(run.label)}</h3>'
            f'<table class="info">{cells}</table>{events_html(run.result.meta.get("events"))}'
            f"{topics_html}"
            f"<details{' open' if i == 0 else ''}><summary>configuration</summary>"
            f"<pre>{html.escape(_config_yaml(run.config))}</pre></details></div>")
    legend = ""
    if floor is not None:
        lo, hi = floor[2]
        legend = (f'<div class="maplegend"><span>{lo:.2f} mm</span><span class="bar" '
                  f'style="background:{colormap_css()}"></span><span>{hi:.2f} mm</span>'
                  "<span class=\"sub\">floor height</span></div>")
    page = _template("report_template.html")
    subs = {
        "__TITLE__": html.escape(title),
        "__SUBTITLE__": html.escape(
            "  ·  ".join(f"{r.label}: {r.info.get('source', '')}" for r in runs)),
        "__METRICS__": metrics_table_html(runs),
        "__FIGURES__": fig_html,
        "__INFO__": "".join(info_rows),
        "__FLOORWHEEL__": floor_wheel_html(runs),
        "__MAPLEGEND__": legend,
        "__CSS__": _template("report.css"),
        "__JS__": _template("report.js").replace("</", "<\\/"),
        "__PLOTJS__": _template("report_plot.js").replace("</", "<\\/"),
        "__DATA__": _json_for_script(data),
    }
    for key, value in subs.items():
        page = page.replace(key, value)
    return page


def write_report(runs: Sequence[ReportRun], out_dir: str | Path, figures: bool = True
                 ) -> dict[str, Path]:
    """Write figures (with ``figures``, those not made yet), metrics and ``report.html``
    into ``out_dir``.

    One run: ``figures/*.png``, ``metrics.json``, ``report.html``. Two or more: the figures
    overlay the runs (``figures/compare_*.png``); ``metrics.json`` is the first run's and
    ``metrics_2.json`` … the others'. Without ``figures`` no PNG is drawn (and matplotlib
    is not imported): the report draws its plots in the browser. Every file is written to a
    temporary name and renamed. Returns name → path of what was written.
    """
    out = Path(out_dir)
    fig_dir = out / "figures"
    written: dict[str, Path] = {}
    if figures and len(runs) == 1:
        run = runs[0]
        if not run.figures:
            paths = save_figures(run.result, fig_dir, run.geometry.wheel_speed_limit,
                                 load=run.load, label=figure_label(run))
            run.figures = {p.stem: p for p in paths}
    elif figures:
        runs[0].figures = comparison_figures(runs, fig_dir)
    for name, p in runs[0].figures.items():
        written[f"figures/{name}.png"] = p
    for i, run in enumerate(runs):
        name = "metrics.json" if i == 0 else f"metrics_{i + 1}.json"
        write_json(out / name, run.metrics)
        written[name] = out / name
    page = render_html(runs)
    atomic_write(out / "report.html", lambda f: f.write(page))
    written["report.html"] = out / "report.html"
    return written
