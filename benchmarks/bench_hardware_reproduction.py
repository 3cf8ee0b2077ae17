"""The paper's hardware runs reproduced: ``configs/paper_hardware.yaml`` (the platform and the
floor as they are) flown by ``configs/paper_tracker.yaml`` (a tracker tuned like the paper's).

Prints, as Markdown for benchmarks/RESULTS.md ("Hardware reproduction"):

- the line and the semicircle, means over 5 seeds × 3 roughness seeds, each figure as a ratio
  against the paper's (the named peer: Table 2 and the text of Bredenbeck et al.), and the
  checks: e_|x,y| within 0.5–2× and e_θ within ⅓–3× of the paper's, the wheel saturating,
  at most 2 firings per second, and on the semicircle the platform ahead of the plan near
  (0, 2) and a loop in its ground track;
- the paper's simulated column: paper_tracker alone on the flat floor and on the default map
  (the 200 s circle, 5 seeds), against 3.27 cm and 7.59 cm;
- flatfloor's default tracker beside paper_tracker on the same plants and seeds: accuracy,
  firings, and the impulse against its lower bound (``impulse_lower_bound_Ns``);
- a few single runs that show why the two configs are what they are (seed 0, roughness
  seed 0);

and draws ``benchmarks/figures/hardware_reproduction.png`` (the paper's hardware figure:
ground track and coordinates, one row per trajectory, plus the tracking errors, with the
mean over every run and the paper's) and ``benchmarks/figures/hardware_actuation.png`` (the
paper's actuation figure: wheel torque, wheel speed against its limit, thruster firings;
and the floor's torque).

Run: ``.venv/bin/python benchmarks/bench_hardware_reproduction.py`` (about 2 minutes on 2
cores; two worker processes). ``--quick`` runs 1 seed × 3 roughness seeds.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one BLAS thread per worker: two processes
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe_machine  # noqa: E402  (a sibling module, after the path)

HARDWARE = [str(ROOT / "configs" / "paper_hardware.yaml"),
            str(ROOT / "configs" / "paper_tracker.yaml")]
TRACKER = [str(ROOT / "configs" / "paper_tracker.yaml")]
PLANT = [str(ROOT / "configs" / "paper_hardware.yaml")]  # with flatfloor's default tracker
FIGURES = ROOT / "benchmarks" / "figures"

# the paper (Bredenbeck et al.): Table 2 and the text about the hardware runs
PAPER = {
    "line": {"e_x_m": 0.256, "e_y_m": 0.200, "e_xy_paper_m": 0.325, "e_theta_deg": 23.8,
             "firings": 1.0},
    "semicircle": {"e_x_m": 0.317, "e_y_m": 0.311, "e_xy_paper_m": 0.444,
                   "e_theta_deg": 51.2, "firings": 2.0},
    "circle flat": {"e_xy_paper_m": 0.0327, "e_theta_deg": 4.52},
    "circle default map": {"e_xy_paper_m": 0.0759, "e_theta_deg": 4.36},
}
DIP = (0.0, 2.0)  # the paper's "local blue minimum" the platform slides into
NEAR = 0.3  # [m] "near" the dip


# ---------------------------------------------------------------------------------- checks


def lead_near_dip(ts: dict[str, np.ndarray], centre: tuple[float, float]) -> tuple[float, float]:
    """How far ahead of the plan the platform got near (0, 2) on the semicircle: the largest
    (φ_truth − φ_ref) × radius [m] over the samples within NEAR of the dip, φ the polar angle
    about the semicircle's centre (the plan's progress); and when [s]. (−inf, nan) if the
    platform never came near."""
    near = np.hypot(ts["x"] - DIP[0], ts["y"] - DIP[1]) < NEAR
    if not near.any():
        return -math.inf, math.nan
    phi = np.unwrap(np.arctan2(ts["y"] - centre[1], ts["x"] - centre[0]))
    ref = np.unwrap(np.arctan2(ts["ref_y"] - centre[1], ts["ref_x"] - centre[0]))
    radius = float(np.median(np.hypot(ts["ref_x"] - centre[0], ts["ref_y"] - centre[1])))
    lead = (phi - ref) * radius
    k = int(np.argmax(np.where(near, lead, -np.inf)))
    return float(lead[k]), float(ts["t"][k])


def self_crossings(x: np.ndarray, y: np.ndarray, min_gap: int = 5) -> int:
    """Times the ground track crosses itself: proper intersections of segments at least
    ``min_gap`` samples apart (a loop crosses once), the track thinned to 2 cm steps so that
    noise does not count."""
    keep = [0]
    for i in range(1, len(x)):
        if math.hypot(x[i] - x[keep[-1]], y[i] - y[keep[-1]]) >= 0.02:
            keep.append(i)
    px, py = x[keep], y[keep]
    ax, ay, bx, by = px[:-1], py[:-1], px[1:], py[1:]
    n = len(ax)
    if n < min_gap + 1:
        return 0

    def orient(ox, oy, p1x, p1y, p2x, p2y):
        return np.sign((p1x - ox) * (p2y - oy) - (p1y - oy) * (p2x - ox))

    i, j = np.triu_indices(n, k=min_gap)
    d1 = orient(ax[i], ay[i], bx[i], by[i], ax[j], ay[j])
    d2 = orient(ax[i], ay[i], bx[i], by[i], bx[j], by[j])
    d3 = orient(ax[j], ay[j], bx[j], by[j], ax[i], ay[i])
    d4 = orient(ax[j], ay[j], bx[j], by[j], bx[i], by[i])
    return int(np.count_nonzero((d1 * d2 < 0) & (d3 * d4 < 0)))


# ---------------------------------------------------------------------------------- runs


COLUMNS = ("t", "x", "y", "theta", "vx", "vy", "omega", "wheel_speed", "ref_x", "ref_y",
           "ref_theta", "tau", "meas_wheel_speed", "est_wheel_speed")


def one_run(job: tuple[str, str, list[str], list[str], bool]) -> dict[str, Any]:
    """Run one scenario; return its metrics, the checks and (``keep``) its time series."""
    import flatfloor
    from flatfloor.analysis.effort import EffortModel, FloorLoad

    label, scenario, files, overrides, keep = job
    cfg = flatfloor.load_config(files, overrides)
    run = flatfloor.run(scenario, cfg, seed=cfg.seed)
    ts = run.timeseries
    out: dict[str, Any] = {"label": label, "scenario": scenario, "overrides": overrides,
                           "metrics": run.metrics}
    out["crossings"] = self_crossings(ts["x"], ts["y"])
    limit = 0.999 * cfg.plant.wheel_speed_limit
    out["wheel_ends"] = int(np.max(ts["wheel_speed"]) >= limit) + int(
        np.min(ts["wheel_speed"]) <= -limit)  # ends of its range the wheel reached
    if scenario == "semicircle":
        out["lead_m"], out["lead_t"] = lead_near_dip(ts, tuple(cfg.scenario.center))
    if keep:
        out["ts"] = {k: np.asarray(ts[k]) for k in COLUMNS}
        out["ts"]["valves"] = np.column_stack([ts[f"f{i}"] for i in range(8)])
        x = np.column_stack([ts[k] for k in ("x", "y", "theta", "vx", "vy", "omega",
                                             "wheel_speed")])
        load = FloorLoad.of_run(EffortModel.from_config(cfg), ts["t"], x)
        out["ts"]["floor_torque"] = load.torque
        out["ts"]["momentum_limit"] = load.momentum_limit
        out["ts"]["wheel_limit"] = cfg.plant.wheel_speed_limit
    return out


def jobs(seeds: range, rough_seeds: range) -> list[tuple[str, str, list[str], list[str], bool]]:
    out = []
    for scenario in ("line", "semicircle"):
        for s in seeds:
            for r in rough_seeds:
                keep = s == seeds[0] and r == rough_seeds[0]
                out.append((scenario, scenario, HARDWARE,
                            [f"seed={s}", f"floor.roughness.seed={r}"], keep))
                out.append((f"default tracker: {scenario}", scenario, PLANT,
                            [f"seed={s}", f"floor.roughness.seed={r}"], False))
    for floor, label in (("flat", "circle flat"), ("default", "circle default map")):
        for s in seeds:
            out.append((label, "circle", TRACKER, [f"seed={s}", f"floor.map={floor}"],
                        False))
            out.append((f"default tracker: {label}", "circle", [],
                        [f"seed={s}", f"floor.map={floor}"], False))
    # single runs behind the choices (seed 0, roughness seed 0)
    stiff = "controller.r=[1,1,1,1,1,1,1,1,1]"
    for scenario in ("line", "semicircle"):
        for label, files, over in (
            ("stiff R = I, 0.8 mm map, no roughness", TRACKER,
             ["floor.map=default", stiff]),
            ("stiff R = I, 2 mm map, no roughness", TRACKER,
             ["floor.map=default", "floor.height_range=0.002", stiff]),
            ("stiff R = I on paper_hardware", HARDWARE, [stiff]),
            ("R = 4 I (the paper's pipeline) on paper_hardware", HARDWARE,
             ["controller.r=[1,4,4,4,4,4,4,4,4]"]),
            ("paper_hardware without roughness", HARDWARE, ["floor.roughness=null"]),
            ("paper_hardware, 0.1 mm roughness", HARDWARE, ["floor.roughness.rms=0.0001"]),
        ):
            out.append((f"ablation: {label}", scenario, files, over, False))
    # the simulated column against the thrusters' weight R_f (paper_tracker's other weights)
    for rf in ("1", "4", "5.5", "8"):
        for floor in ("flat", "default"):
            out.append((f"ablation: paper_tracker with R_f = {rf}, floor {floor}", "circle",
                        TRACKER, [f"floor.map={floor}", f"controller.r=[1{(',' + rf) * 8}]"],
                        False))
    return out


# ---------------------------------------------------------------------------------- tables


def mean(rows: list[dict[str, Any]], key: str) -> float:
    return statistics.fmean(r["metrics"][key] for r in rows)


def ratio(ours: float, paper: float) -> str:
    return f"{ours / paper:.2f}×"


def mark(ok: bool) -> str:
    return "✓" if ok else "✗"


def hardware_table(results: list[dict[str, Any]], n_runs: int) -> list[str]:
    lines = [
        f"| trajectory (mean of {n_runs} runs) | e_x [cm] | e_y [cm] | e_\\|x,y\\| [cm] "
        "(paper, ratio) | e_xy = mean ‖e‖ [cm] | e_θ [°] (paper, ratio) | max e_xy [cm] | "
        "firings/s (paper) | wheel saturated [s] (runs) | impulse [N s] | impulse / least |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    checks = []
    for sc in ("line", "semicircle"):
        rows = [r for r in results if r["label"] == sc]
        p = PAPER[sc]
        exy, eth = mean(rows, "e_xy_paper_m"), mean(rows, "e_theta_deg")
        fire = mean(rows, "firings_per_s")
        fire_max = max(r["metrics"]["firings_per_s"] for r in rows)
        end = 80.0 if sc == "line" else 100.0
        left = sum(r["metrics"]["duration_s"] < end - 1e-6 for r in rows)
        sat = mean(rows, "wheel_saturated_s")
        nsat = sum(r["metrics"]["wheel_saturated_s"] > 0 for r in rows)
        ratios = [r["metrics"]["impulse_ratio"] for r in rows
                  if r["metrics"]["impulse_ratio"] is not None]
        lines.append(
            f"| {sc} | {100 * mean(rows, 'e_x_m'):.1f} ({ratio(mean(rows, 'e_x_m'), p['e_x_m'])}) "
            f"| {100 * mean(rows, 'e_y_m'):.1f} ({ratio(mean(rows, 'e_y_m'), p['e_y_m'])}) "
            f"| **{100 * exy:.1f}** ({100 * p['e_xy_paper_m']:.1f}, "
            f"**{ratio(exy, p['e_xy_paper_m'])}**) | {100 * mean(rows, 'e_xy_m'):.1f} "
            f"| **{eth:.1f}** ({p['e_theta_deg']:.1f}, **{ratio(eth, p['e_theta_deg'])}**) "
            f"| {100 * mean(rows, 'max_e_xy_m'):.1f} "
            f"| {fire:.2f} (< {p['firings']:.0f}; largest {fire_max:.2f}) "
            f"| {sat:.1f} ({nsat}/{len(rows)}) | {mean(rows, 'impulse_Ns'):.0f} "
            f"| {statistics.fmean(ratios):.2f} |")
        checks.append(f"- {sc}: e_|x,y| {ratio(exy, p['e_xy_paper_m'])} of "
                      f"{100 * p['e_xy_paper_m']:.1f} cm, within 0.5–2× "
                      f"{mark(0.5 <= exy / p['e_xy_paper_m'] <= 2)}; e_θ "
                      f"{ratio(eth, p['e_theta_deg'])} of {p['e_theta_deg']}°, within ⅓–3× "
                      f"{mark(1 / 3 <= eth / p['e_theta_deg'] <= 3)}; wheel saturated "
                      f"{sat:.1f} s > 0 {mark(sat > 0)} (in {nsat} of {len(rows)} runs, at both "
                      f"ends of its range in {sum(r['wheel_ends'] == 2 for r in rows)}); "
                      f"{fire:.2f} firings/s ≤ 2 {mark(fire <= 2)}; left the floor in "
                      f"{left} of {len(rows)} runs")
        if sc == "semicircle":
            leads = [r["lead_m"] for r in rows]
            ahead = sum(v > 0 for v in leads)
            looped = sum(r["crossings"] > 0 for r in rows)
            finite = [v for v in leads if math.isfinite(v)]
            checks.append(
                f"- semicircle: ahead of the plan near (0, 2) in {ahead} of {len(rows)} runs "
                f"{mark(ahead > len(rows) / 2)} (largest lead within {NEAR} m of it: mean "
                f"{100 * statistics.fmean(finite):.0f} cm of arc); a loop (the ground track "
                f"crossing itself) in {looped} of {len(rows)} runs {mark(looped > len(rows) / 2)}")
    return lines + [""] + checks


def simulated_table(results: list[dict[str, Any]]) -> list[str]:
    n = sum(r["label"] == "circle flat" for r in results)
    lines = [f"| paper_tracker, circle (mean of {n} seeds) | e_\\|x,y\\| [cm] (paper, ratio) | "
             "e_θ [°] (paper, ratio) | firings/s | within 0.5–2× |", "|---|---|---|---|---|"]
    for label in ("circle flat", "circle default map"):
        rows = [r for r in results if r["label"] == label]
        p = PAPER[label]
        exy, eth = mean(rows, "e_xy_paper_m"), mean(rows, "e_theta_deg")
        lines.append(f"| {label} | {100 * exy:.2f} ({100 * p['e_xy_paper_m']:.2f}, "
                     f"{ratio(exy, p['e_xy_paper_m'])}) | {eth:.2f} ({p['e_theta_deg']}, "
                     f"{ratio(eth, p['e_theta_deg'])}) | {mean(rows, 'firings_per_s'):.2f} | "
                     f"{mark(0.5 <= exy / p['e_xy_paper_m'] <= 2)} |")
    return lines


def trackers_table(results: list[dict[str, Any]]) -> list[str]:
    """Accuracy and gas, flatfloor's default tracker beside paper_tracker on the same plants
    and seeds: the impulse against its lower bound (the least thrust the plan needed)."""
    lines = ["| plant, trajectory (mean over the same runs) | tracker | e_\\|x,y\\| [cm] | "
             "e_θ [°] | firings/s | impulse [N s] | least impulse [N s] | impulse / least |",
             "|---|---|---|---|---|---|---|---|"]
    for label, plant in (("line", "paper_hardware, line"),
                         ("semicircle", "paper_hardware, semicircle"),
                         ("circle default map", "default map, circle"),
                         ("circle flat", "flat floor, circle")):
        for tracker, key in (("paper_tracker", label), ("default", f"default tracker: {label}")):
            rows = [r for r in results if r["label"] == key]
            ratios = [r["metrics"]["impulse_ratio"] for r in rows]
            lines.append(
                f"| {plant} ({len(rows)} runs) | {tracker} "
                f"| {100 * mean(rows, 'e_xy_paper_m'):.2f} | {mean(rows, 'e_theta_deg'):.2f} "
                f"| {mean(rows, 'firings_per_s'):.2f} | {mean(rows, 'impulse_Ns'):.0f} "
                f"| {mean(rows, 'impulse_lower_bound_Ns'):.1f} "
                f"| {statistics.fmean(ratios):.2f} |")
    return lines


def ablation_table(results: list[dict[str, Any]]) -> list[str]:
    lines = ["| single run (seed 0, roughness seed 0) | trajectory | e_\\|x,y\\| [cm] (ratio) | "
             "e_θ [°] (ratio) | firings/s | wheel saturated [s] | duration [s] |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        if not r["label"].startswith("ablation: "):
            continue
        column = r["scenario"]
        if column == "circle":
            column = "circle flat" if "floor.map=flat" in r["overrides"] else "circle default map"
        m, p = r["metrics"], PAPER[column]
        lines.append(f"| {r['label'][10:]} | {r['scenario']} | {100 * m['e_xy_paper_m']:.1f} "
                     f"({ratio(m['e_xy_paper_m'], p['e_xy_paper_m'])}) | "
                     f"{m['e_theta_deg']:.1f} ({ratio(m['e_theta_deg'], p['e_theta_deg'])}) | "
                     f"{m['firings_per_s']:.2f} | {m['wheel_saturated_s']:.1f} | "
                     f"{m['duration_s']:.1f} |")
    return lines


# ---------------------------------------------------------------------------------- figures


def figures(results: list[dict[str, Any]]) -> list[Path]:
    """The paper's hardware figure (ground track and coordinates per trajectory, and the
    errors with the means over every run) and its actuation figure, from the runs of seed 0
    and roughness seed 0."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    FIGURES.mkdir(parents=True, exist_ok=True)
    reps = {r["scenario"]: r for r in results if "ts" in r}
    every = {sc: [r for r in results if r["label"] == sc] for sc in ("line", "semicircle")}

    fig = Figure(figsize=(15, 9.5), layout="constrained")
    rows = fig.subfigures(2, 1)
    for sub, sc in zip(rows, ("line", "semicircle"), strict=True):
        ts = reps[sc]["ts"]
        left, mid, right = sub.subfigures(1, 3, width_ratios=(1.0, 1.3, 1.2))
        ax = left.subplots()
        ax.plot(ts["ref_x"], ts["ref_y"], "k--", lw=1.2, label="plan")
        ax.plot(ts["x"], ts["y"], color="C0", lw=1.5, label="truth")
        ax.plot(ts["x"][0], ts["y"][0], "o", color="C0", ms=5)
        if sc == "semicircle":
            ax.plot(*DIP, "v", color="C3", ms=8, label="dip at (0, 2)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set(xlabel="x [m]", ylabel="y [m]", title=f"{sc}: ground track")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        axes = mid.subplots(3, 1, sharex=True)
        for a, key, ref, lab, s in ((axes[0], "x", "ref_x", "x [m]", 1.0),
                                    (axes[1], "y", "ref_y", "y [m]", 1.0),
                                    (axes[2], "theta", "ref_theta", "θ [deg]", 180 / math.pi)):
            v, rv = ts[key], ts[ref]
            if key == "theta":
                v = np.unwrap(v)
                rv = np.unwrap(rv)
                rv = rv + 2 * math.pi * round((v[0] - rv[0]) / (2 * math.pi))
            a.plot(ts["t"], s * rv, "k--", lw=1.0)
            a.plot(ts["t"], s * v, color="C0", lw=1.2)
            a.set_ylabel(lab)
            a.grid(True, alpha=0.3)
        axes[0].set_title(f"{sc}: coordinates (dashed: plan)")
        axes[-1].set_xlabel("t [s]")
        ex, eth = right.subplots(2, 1, sharex=True)
        ex.plot(ts["t"], 100 * np.hypot(ts["x"] - ts["ref_x"], ts["y"] - ts["ref_y"]),
                color="C3", lw=1.0, label="this run")
        ex.axhline(100 * PAPER[sc]["e_xy_paper_m"], color="k", ls=":", lw=1.0,
                   label="paper's mean")
        m = mean(every[sc], "e_xy_paper_m")
        ex.axhline(100 * m, color="C3", ls="--", lw=1.0, label=f"mean of {len(every[sc])} runs")
        ex.set(ylabel="‖e_xy‖ [cm]", title=f"{sc}: tracking errors")
        ex.legend(fontsize=8, loc="upper left")
        d = np.degrees(np.abs((ts["theta"] - ts["ref_theta"] + math.pi) % (2 * math.pi)
                              - math.pi))
        eth.plot(ts["t"], d, color="C4", lw=1.0)
        eth.axhline(PAPER[sc]["e_theta_deg"], color="k", ls=":", lw=1.0)
        eth.axhline(mean(every[sc], "e_theta_deg"), color="C4", ls="--", lw=1.0)
        eth.set(ylabel="|e_θ| [deg]", xlabel="t [s]")
        for a in (ex, eth):
            a.grid(True, alpha=0.3)
            a.set_ylim(bottom=0)
    track = FIGURES / "hardware_reproduction.png"
    fig.savefig(track, dpi=90)

    fig = Figure(figsize=(15, 7.5), layout="constrained")
    cols = fig.subfigures(1, 2)
    for sub, sc in zip(cols, ("line", "semicircle"), strict=True):
        ts = reps[sc]["ts"]
        a_tau, a_w, a_f, a_t = sub.subplots(4, 1, sharex=True,
                                            height_ratios=(1, 1.2, 1.5, 1))
        a_tau.step(ts["t"], ts["tau"], where="post", color="C2", lw=0.9)
        a_tau.set(ylabel="τ [N m]", title=f"{sc}: actuation")
        a_w.plot(ts["t"], ts["meas_wheel_speed"], ".", color="C7", ms=2, label="raw")
        a_w.plot(ts["t"], ts["est_wheel_speed"], color="C1", lw=1.0, label="observed")
        for s in (-1, 1):
            a_w.axhline(s * ts["wheel_limit"], color="r", ls=":", lw=1.0)
        a_w.set_ylabel("ω_w [rad/s]")
        a_w.legend(fontsize=8, loc="upper right")
        on = ts["valves"] > 0.5
        for i in range(on.shape[1]):
            t_on = ts["t"][on[:, i]]
            a_f.plot(t_on, np.full(len(t_on), i), "|", color=f"C{i}", ms=7)
        a_f.set_yticks(range(8), [f"f{i}" for i in range(8)])
        a_f.set_ylabel("thruster")
        a_t.plot(ts["t"], ts["floor_torque"], color="C5", lw=0.9)
        a_t.set(ylabel="floor torque [N m]", xlabel="t [s]")
        for a in (a_tau, a_w, a_f, a_t):
            a.grid(True, alpha=0.3)
    act = FIGURES / "hardware_actuation.png"
    fig.savefig(act, dpi=90)
    return [track, act]


# ---------------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="1 seed × 3 roughness seeds")
    args = ap.parse_args()
    seeds = range(1) if args.quick else range(5)
    work = jobs(seeds, range(3))
    t0 = time.perf_counter()
    with get_context("fork").Pool(2) as pool:  # two processes at most: the machine's cores
        results = list(pool.imap(one_run, work))
    wall = time.perf_counter() - t0
    n = len(seeds) * 3
    print(f"Command: `.venv/bin/python benchmarks/bench_hardware_reproduction.py` "
          f"({len(work)} runs in {wall:.0f} s, two worker processes). "
          f"Machine: {describe_machine()}.\n")
    print("\n".join(hardware_table(results, n)))
    print()
    print("\n".join(simulated_table(results)))
    print()
    print("\n".join(trackers_table(results)))
    print()
    print("\n".join(ablation_table(results)))
    paths = figures(results)
    print("\nfigures: " + ", ".join(str(p.relative_to(ROOT)) for p in paths))


if __name__ == "__main__":
    main()
