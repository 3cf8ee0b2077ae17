"""What ``flatfloor identify`` writes: ``identified.yaml``, ``identification.json``, the learnt
floor (``floor_height.png``, ``floor_confidence.png``) and the fits (``fits.png``)."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from PIL import Image
from scipy.signal import savgol_filter

from flatfloor.identification.estimate import NONLINEAR, Estimate, Fit
from flatfloor.identification.floor import FloorBasis

SLOPE_SIGMA_CONFIDENT = 3e-4
"""A point of the floor is confident where the slope's 1σ is below this [rad]."""


def _value(est: dict[str, Estimate], key: str, nominal: float) -> float:
    e = est.get(key)
    return float(e.value) if e is not None and e.value is not None else float(nominal)


def identified_config(fit: Fit, est: dict[str, Estimate], nominal_platform: dict[str, Any]
                      ) -> dict[str, Any]:
    """The ``platform:`` and ``plant:`` sections of the identified platform: the nominal
    ``platform:`` with every identified value in its place (a value the logs did not
    excite keeps its nominal)."""
    setup = fit.problem.setup
    platform = dict(nominal_platform)
    for key in ("thruster_force", "thruster_arm"):
        platform.pop(key, None)
    platform["mass"] = _value(est, "mass", setup.mass)
    platform["inertia"] = _value(est, "inertia", setup.inertia)
    platform["wheel_inertia"] = _value(est, "wheel_inertia", setup.wheel_inertia)
    platform["com_offset"] = [_value(est, "com_offset_x", 0.0), _value(est, "com_offset_y", 0.0)]
    thrusters = []
    for i in range(setup.n):
        ang = _value(est, f"thruster{i}_angle",
                     math.atan2(setup.directions[i, 1], setup.directions[i, 0]))
        thrusters.append({
            "position": [float(v) for v in setup.positions[i]],
            "direction": [round(math.cos(ang), 12), round(math.sin(ang), 12)],
            "force": _value(est, f"thruster{i}_force", float(setup.forces[i])),
        })
    platform["thrusters"] = thrusters
    plant: dict[str, Any] = copy.deepcopy(platform)
    nl = dict(zip(NONLINEAR, fit.nonlinear, strict=True))
    plant["valve_delay"] = [float(nl["valve_delay_open"]), float(nl["valve_delay_close"])]
    plant["wheel_motor_time_constant"] = float(nl["wheel_motor_time_constant"])
    plant["wheel_friction_viscous"] = max(_value(est, "wheel_friction_viscous", 0.0), 0.0)
    plant["wheel_friction_coulomb"] = max(_value(est, "wheel_friction_coulomb", 0.0), 0.0)
    if float(nl["droop"]) > 0:
        plant["gas"] = {"enabled": True, "droop": float(nl["droop"])}
    return {"platform": platform, "plant": plant}


def floor_maps(fit: Fit, step: float = 0.05) -> dict[str, Any] | None:
    """The learnt height map and slope field on a grid, with the slope's 1σ (from the fit's
    covariance) and the confidence mask; None without a floor model."""
    basis: FloorBasis | None = fit.problem.floor
    if basis is None:
        return None
    idx = [j for j, n in enumerate(fit.names) if n.startswith("h")]
    eta = fit.x[idx]
    cov = np.nan_to_num(fit.cov[np.ix_(idx, idx)])
    xs, ys = basis.grid(step)
    gx_pts, gy_pts = np.meshgrid(xs, ys, indexing="xy")
    h, dx, dy = basis.design(gx_pts.ravel(), gy_pts.ravel())
    height = (h @ eta).reshape(gx_pts.shape)
    sx = (dx @ eta).reshape(gx_pts.shape)
    sy = (dy @ eta).reshape(gx_pts.shape)
    var_x = np.einsum("ij,jk,ik->i", dx, cov, dx).reshape(gx_pts.shape)
    var_y = np.einsum("ij,jk,ik->i", dy, cov, dy).reshape(gx_pts.shape)
    sigma = np.sqrt(np.maximum(var_x + var_y, 0.0))
    confident = sigma < SLOPE_SIGMA_CONFIDENT
    return {"xs": xs, "ys": ys, "height": height - float(np.mean(height[confident]))
            if confident.any() else height, "slope_x": sx, "slope_y": sy,
            "slope_sigma": sigma, "confident": confident, "basis": basis}


def _png16(values: NDArray[np.float64], path: Path) -> tuple[float, float]:
    lo, hi = float(np.min(values)), float(np.max(values))
    span = hi - lo if hi > lo else 1.0
    img = np.round((values - lo) / span * 65535).astype(np.uint16)[::-1]  # north up
    Image.fromarray(img).save(path)
    return lo, hi


def write_outputs(out: Path, fit: Fit, est: dict[str, Estimate], logs: list[str],
                  nominal_platform: dict[str, Any], command: str,
                  known_floor: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write every output into ``out`` (an existing folder); return the JSON written.
    ``known_floor``: the floor taken as known (its file and ``floor:`` section), if any."""
    cfg = identified_config(fit, est, nominal_platform)
    header = (f"# The platform identified by `{command}`.\n"
              "# platform: the controller's model; plant: the same with the valve delays,\n"
              "# the regulator's droop, the wheel's friction and motor lag, for a simulation\n"
              "# of this platform. Use: flatfloor run … --config identified.yaml\n"
              "# Values the logs did not excite keep their nominal (identification.json).\n")
    (out / "identified.yaml").write_text(header + yaml.safe_dump(cfg, sort_keys=False,
                                                                   default_flow_style=None))
    floor = floor_maps(fit)
    floor_info: dict[str, Any] | None = None
    if floor is not None:
        lo, hi = _png16(floor["height"], out / "floor_height.png")
        Image.fromarray((floor["confident"][::-1] * 255).astype(np.uint8)).save(
            out / "floor_confidence.png")
        b = floor["basis"]
        floor_info = {
            "height_png": "floor_height.png", "confidence_png": "floor_confidence.png",
            "height_min_m": lo, "height_max_m": hi, "grid_step_m": float(
                floor["xs"][1] - floor["xs"][0]) if len(floor["xs"]) > 1 else 0.0,
            "x_range_m": [float(floor["xs"][0]), float(floor["xs"][-1])],
            "y_range_m": [float(floor["ys"][0]), float(floor["ys"][-1])],
            "basis": b.to_dict(), "slope_sigma_confident": SLOPE_SIGMA_CONFIDENT,
            "confident_fraction": float(np.mean(floor["confident"])),
        }
    params = {k: {"value": e.value, "sigma": e.sigma, "unit": e.unit, "nominal": e.nominal,
                  "excited": e.excited, **({"note": e.note} if e.note else {})}
              for k, e in est.items()}
    data = {
        "logs": logs,
        "parameters": params,
        "not_excited": sorted(k for k, e in est.items() if not e.excited),
        "residual_rms": fit.rms,
        "noise_sigma": fit.sigmas,
        "samples": fit.samples,
        "window_s": fit.problem.window_s,
        "assumed": {"thruster_positions": "nominal (platform.thrusters): a log identifies "
                    "each thruster's lever arm about the centre of mass, not its position"},
        "floor": floor_info,
        "known_floor": known_floor,
    }
    (out / "identification.json").write_text(json.dumps(data, indent=2, allow_nan=False,
                                                        default=float) + "\n")
    _fits_figure(fit, out / "fits.png")
    return data


def _sg_second(y: NDArray[np.float64], dt: float, half: int = 10) -> NDArray[np.float64]:
    """Savitzky–Golay second derivative (quadratic over 2·half + 1 samples)."""
    if len(y) < 2 * half + 1:
        return np.full_like(y, np.nan)
    return np.asarray(savgol_filter(y, 2 * half + 1, 2, deriv=2, delta=dt))


def _fits_figure(fit: Fit, path: Path) -> None:
    """Predicted against measured accelerations (both smoothed alike: the measured
    positions, and the measured less the fit's residual), per channel, and the
    residuals."""
    import matplotlib  # the figure only: identification itself needs no plotting

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # (as above)

    sol = fit.solution
    fig, axes = plt.subplots(2, 4, figsize=(14, 6.5))
    units = {"x": "m/s²", "y": "m/s²", "theta": "rad/s²", "wheel": "rad/s²"}
    for col, chan in enumerate(("x", "y", "theta", "wheel")):
        meas, pred, res = [], [], []
        rec_i = 0
        for c, sl in zip(sol["chans"], sol["slices"], strict=True):
            if c == "x":
                rec = fit.problem.parts[rec_i]["rec"]
                rec_i += 1
            if c != chan:
                continue
            r = sol["resid"][sl] * fit.sigmas[chan]
            if chan == "wheel":
                t, y = rec.enc_t, rec.enc_w
                dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
                d_meas = savgol_filter(y, 11, 1, deriv=1, delta=dt) if len(y) > 11 else y * 0
                d_pred = savgol_filter(y - r, 11, 1, deriv=1, delta=dt) if len(y) > 11 else (
                    y * 0)
            else:
                t = rec.pose_t
                y = rec.pose[:, {"x": 0, "y": 1, "theta": 2}[chan]]
                dt = float(np.median(np.diff(t)))
                d_meas, d_pred = _sg_second(y, dt), _sg_second(y - r, dt)
            meas.append(d_meas)
            pred.append(d_pred)
            res.append(r)
        ax = axes[0, col]
        if meas:
            m, p = np.concatenate(meas), np.concatenate(pred)
            ax.plot(m, p, ".", ms=1.5, alpha=0.4)
            lim = np.nanpercentile(np.abs(np.concatenate([m, p])), 99.5) or 1.0
            ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.7)
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
        label = "wheel ω̇" if chan == "wheel" else ("θ̈" if chan == "theta" else f"{chan}̈")
        ax.set_title(f"{label}: predicted vs measured")
        ax.set_xlabel(f"measured [{units[chan]}]")
        ax.set_ylabel(f"predicted [{units[chan]}]")
        ax2 = axes[1, col]
        if res:
            rr = np.concatenate(res)
            ax2.hist(rr, bins=60)
            unit = {"x": "m", "y": "m", "theta": "rad", "wheel": "rad/s"}[chan]
            ax2.set_title(f"{chan} residual, RMS {fit.rms.get(chan, float('nan')):.3g} {unit}")
            ax2.set_xlabel(f"[{unit}]")
    fig.suptitle("flatfloor identify: the fit (accelerations smoothed over 2 s alike)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
