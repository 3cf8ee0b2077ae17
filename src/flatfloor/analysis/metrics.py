"""Tracking metrics as the paper's Table 2 (DESIGN §6)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flatfloor.analysis.result import SimResult
from flatfloor.model.se2 import wrap

METRIC_KEYS = (
    "e_x_m",
    "e_y_m",
    "e_xy_m",
    "e_theta_deg",
    "max_e_xy_m",
    "firings_per_s",
    "valve_open_s",
    "impulse_Ns",
    "wheel_saturated_s",
    "duration_s",
    "wall_time_s",
    "plan_time_s",
)


def _none_if_nan(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def tracking_errors(result: SimResult, t_end: float | None = None) -> dict[str, float | None]:
    """Mean absolute errors of the truth against the reference over the samples with
    t ≤ ``t_end`` (the planned duration) that have a reference."""
    t_end = result.t[-1] if t_end is None else t_end
    sel = (result.t <= t_end + 1e-9) & np.all(np.isfinite(result.x_ref[:, :3]), axis=1)
    if not np.any(sel):
        return {k: None for k in ("e_x_m", "e_y_m", "e_xy_m", "e_theta_deg", "max_e_xy_m")}
    d = result.x[sel, :3] - result.x_ref[sel, :3]
    exy = np.hypot(d[:, 0], d[:, 1])
    return {
        "e_x_m": _none_if_nan(float(np.mean(np.abs(d[:, 0])))),
        "e_y_m": _none_if_nan(float(np.mean(np.abs(d[:, 1])))),
        "e_xy_m": _none_if_nan(float(np.mean(exy))),
        "e_theta_deg": _none_if_nan(float(np.degrees(np.mean(np.abs(wrap(d[:, 2])))))),
        "max_e_xy_m": _none_if_nan(float(np.max(exy))),
    }


def firings(result: SimResult) -> int:
    """Number of valve openings commanded (rising edges over all thrusters)."""
    on = result.u[:, 1:] > 0.5
    if len(on) == 0:
        return 0
    rises = np.count_nonzero(on[1:] & ~on[:-1]) + np.count_nonzero(on[0])
    return int(rises)


def compute_metrics(
    result: SimResult,
    *,
    duration_s: float,
    valve_open_s: float,
    impulse_Ns: float,
    wheel_saturated_s: float,
    wall_time_s: float,
    plan_time_s: float,
) -> dict[str, Any]:
    """The metrics of ``metrics.json`` (keys :data:`METRIC_KEYS`)."""
    out: dict[str, Any] = dict(tracking_errors(result, duration_s))
    out.update(
        firings_per_s=firings(result) / duration_s if duration_s > 0 else 0.0,
        valve_open_s=float(valve_open_s),
        impulse_Ns=float(impulse_Ns),
        wheel_saturated_s=float(wheel_saturated_s),
        duration_s=float(duration_s),
        wall_time_s=float(wall_time_s),
        plan_time_s=float(plan_time_s),
    )
    return {k: out[k] for k in METRIC_KEYS}
