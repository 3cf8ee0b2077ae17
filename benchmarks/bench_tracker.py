"""The default tracker against the paper's, by accuracy *and* gas (issue: a tracker that
beats the paper on its own hardware, with the paper's gas).

Every variant flies the same plants and seeds, in one run of this script:

- ``configs/paper_hardware.yaml`` (the platform and the floor as they are), the line and the
  semicircle, 5 seeds × 3 roughness seeds;
- the 200 s circle on the default map, 5 seeds.

The named peer is ``paper_tracker`` (``configs/paper_tracker.yaml``: the paper's TVLQR, Σ∆
and Kalman filter), measured beside the default tracker; also the previous default
(flatfloor's TVLQR with the per-thruster Σ∆), the default with one piece turned off at a
time, and three settings that spend less gas. It prints, as Markdown for
benchmarks/RESULTS.md ("Tracker: accuracy against gas"):

- per plant and variant: e_|x,y| (``e_xy_paper_m``), e_θ, firings per second, impulse, the
  least impulse of the plan (``impulse_lower_bound_Ns``) and their ratio, the wheel's time
  at its speed limit and loops in the ground track;
- the checks of the issue, each ✓ or ✗;
- a thruster failing at t = 30 s on the semicircle, each of the eight in turn: when it was
  first commanded after that, when it was found, and the tracking that followed; the same
  with each thruster sticking open instead;
- re-planning: the time of a re-plan (plan and gains) and of the tracker's whole step when
  it re-plans at every period, median and 99th percentile, on the estimates of a
  paper_hardware semicircle flown that way (``controller.replan_lead=0``,
  ``controller.replan_period=0.1``), and what re-planning at every period does to the
  tracking.

and draws ``benchmarks/figures/tracker_pareto.png``: e_|x,y| against impulse, one panel per
plant, one marker per variant (mean over the runs, bars from the best to the worst run).

Run: ``.venv/bin/python benchmarks/bench_tracker.py`` (about 5 minutes on 2 cores; two worker
processes). ``--quick`` runs 1 seed × 3 roughness seeds.
"""

from __future__ import annotations

import argparse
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
from bench_hardware_reproduction import self_crossings  # noqa: E402  (a sibling module)
from machine import describe_machine  # noqa: E402

HARDWARE = str(ROOT / "configs" / "paper_hardware.yaml")
PAPER_TRACKER = str(ROOT / "configs" / "paper_tracker.yaml")
FIGURES = ROOT / "benchmarks" / "figures"

VARIANTS: dict[str, tuple[list[str], list[str]]] = {
    # name: (config files, overrides) on top of the plant's
    "paper_tracker": ([PAPER_TRACKER], []),
    "default": ([], []),
    "previous default (TVLQR, per-thruster Σ∆)": (
        [], ["controller.type=flatfloor.control.tvlqr:TVLQR", "modulator.type=sigma_delta"]),
    "default, per-thruster Σ∆": ([], ["modulator.type=sigma_delta"]),
    "default, no wheel first": ([], ["controller.wheel_first=false"]),
    "default, no disturbance observer": (
        [], ["controller.disturbance_time_constant=0",
             "controller.disturbance_torque_time_constant=0"]),
    "default, no owed impulse": ([], ["controller.owed_impulse=false"]),
    "default, no price on firing": ([], ["modulator.firing_cost=0"]),
    "frugal (firing cost 3, 3 cm)": (
        [], ["modulator.firing_cost=3", "controller.max_position_error=0.03"]),
    "frugal (firing cost 4, 10 cm, 30 cm/s)": (
        [], ["modulator.firing_cost=4", "controller.max_position_error=0.1",
             "controller.max_velocity_error=0.3"]),
    "frugal (firing cost 3, fuel cost 3, 10 cm, 30 cm/s)": (
        [], ["modulator.firing_cost=3", "modulator.fuel_cost=3",
             "controller.max_position_error=0.1", "controller.max_velocity_error=0.3"]),
}
PLANTS = ("paper_hardware line", "paper_hardware semicircle", "default map circle")
FAULT_AT = 30.0


def one_run(job: tuple[str, str, str, list[str], list[str]]) -> dict[str, Any]:
    """One run: its metrics, loops in its ground track, its controller events."""
    import flatfloor

    variant, plant, scenario, files, overrides = job
    cfg = flatfloor.load_config(files, overrides)
    t0 = time.perf_counter()
    run = flatfloor.run(scenario, cfg, seed=cfg.seed)
    wall = time.perf_counter() - t0
    ts = run.timeseries
    t = np.asarray(ts["t"])
    first = {}  # each thruster's first command at or after FAULT_AT [s]
    for k in range(cfg.platform.to_platform().n_thrusters):
        on = np.flatnonzero((np.asarray(ts[f"f{k}"]) > 0) & (t >= FAULT_AT - 1e-9))
        first[k] = float(t[on[0]]) if on.size else None
    return {"variant": variant, "plant": plant, "overrides": overrides, "metrics": run.metrics,
            "crossings": self_crossings(ts["x"], ts["y"]), "wall_s": wall, "first": first,
            "events": [e for e in run.events if e["source"] == "controller"
                       or "left the floor" in e["event"]]}


def jobs(seeds: range, rough: range) -> list[tuple[str, str, str, list[str], list[str]]]:
    out = []
    for variant, (files, over) in VARIANTS.items():
        for scenario in ("line", "semicircle"):
            for s in seeds:
                for r in rough:
                    out.append((variant, f"paper_hardware {scenario}", scenario,
                                [HARDWARE, *files], [*over, f"seed={s}",
                                                     f"floor.roughness.seed={r}"]))
        for s in seeds:
            out.append((variant, "default map circle", "circle", files,
                        [*over, "floor.map=default", f"seed={s}"]))
    for k in range(8):  # the default tracker with thruster k failing at FAULT_AT
        out.append((f"fault {k}", "paper_hardware semicircle", "semicircle", [HARDWARE],
                    [f"plant.fault_schedule=[{{at: {FAULT_AT:g}, thruster: {k}, "
                     "fault: failed}]", "seed=0", "floor.roughness.seed=0"]))
    for k in range(8):  # ... and sticking open
        out.append((f"stuck {k}", "paper_hardware semicircle", "semicircle", [HARDWARE],
                    [f"plant.fault_schedule=[{{at: {FAULT_AT:g}, thruster: {k}, "
                     "fault: stuck_open}]", "seed=0", "floor.roughness.seed=0"]))
    return out


# ---------------------------------------------------------------------------------- tables


def mean(rows: list[dict[str, Any]], key: str) -> float:
    return statistics.fmean(float(r["metrics"][key] or 0.0) for r in rows)


def worst(rows: list[dict[str, Any]], key: str) -> float:
    return max(float(r["metrics"][key] or 0.0) for r in rows)


def mark(ok: bool) -> str:
    return "✓" if ok else "✗"


def table(results: list[dict[str, Any]]) -> list[str]:
    lines = ["| plant | tracker (runs) | e_\\|x,y\\| [cm] (worst) | e_θ [°] (worst) | "
             "firings/s (worst) | impulse [N s] | least [N s] | impulse / least (worst) | "
             "wheel saturated [s] (runs) | loops (runs) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for plant in PLANTS:
        for variant in VARIANTS:
            rows = [r for r in results if r["plant"] == plant and r["variant"] == variant]
            sat = sum(r["metrics"]["wheel_saturated_s"] > 0 for r in rows)
            loops = sum(r["crossings"] > 0 for r in rows)
            lines.append(
                f"| {plant} | {variant} ({len(rows)}) "
                f"| {100 * mean(rows, 'e_xy_paper_m'):.2f} "
                f"({100 * worst(rows, 'e_xy_paper_m'):.2f}) "
                f"| {mean(rows, 'e_theta_deg'):.2f} ({worst(rows, 'e_theta_deg'):.2f}) "
                f"| {mean(rows, 'firings_per_s'):.2f} ({worst(rows, 'firings_per_s'):.2f}) "
                f"| {mean(rows, 'impulse_Ns'):.0f} | {mean(rows, 'impulse_lower_bound_Ns'):.0f} "
                f"| {mean(rows, 'impulse_ratio'):.2f} ({worst(rows, 'impulse_ratio'):.2f}) "
                f"| {mean(rows, 'wheel_saturated_s'):.1f} ({sat}) | {loops} |")
    return lines


def checks(results: list[dict[str, Any]]) -> list[str]:
    def rows(plant: str, variant: str) -> list[dict[str, Any]]:
        return [r for r in results if r["plant"] == plant and r["variant"] == variant]

    out = []
    for sc in ("line", "semicircle"):
        d = rows(f"paper_hardware {sc}", "default")
        exy, eth = worst(d, "e_xy_paper_m"), worst(d, "e_theta_deg")
        fire, rat = worst(d, "firings_per_s"), worst(d, "impulse_ratio")
        sat = sum(r["metrics"]["wheel_saturated_s"] > 0 for r in d)
        loops = sum(r["crossings"] > 0 for r in d)
        out.append(
            f"- paper_hardware {sc}, default tracker, worst of {len(d)} runs: e_|x,y| "
            f"{100 * exy:.2f} cm ≤ 3 {mark(exy <= 0.03)}; e_θ {eth:.2f}° ≤ 2 {mark(eth <= 2)}; "
            f"{fire:.2f} firings/s ≤ 2 {mark(fire <= 2)}; impulse / least {rat:.2f} ≤ 2 "
            f"{mark(rat <= 2)}; wheel saturated in {sat} runs {mark(sat == 0)}; a loop in "
            f"{loops} runs {mark(loops == 0)}")
        paper = rows(f"paper_hardware {sc}", "paper_tracker")
        p_imp, p_exy = mean(paper, "impulse_Ns"), mean(paper, "e_xy_paper_m")
        near = [(v, mean(rows(f"paper_hardware {sc}", v), "impulse_Ns"),
                 mean(rows(f"paper_hardware {sc}", v), "e_xy_paper_m"))
                for v in VARIANTS if v != "paper_tracker"]
        within = [n for n in near if abs(n[1] / p_imp - 1) <= 0.10]
        if within:
            v, imp, exy_v = min(within, key=lambda n: n[2])
            out.append(f"- paper_hardware {sc}, at paper_tracker's impulse ({p_imp:.0f} N s "
                       f"± 10 %): {v}, {imp:.0f} N s, e_|x,y| {100 * exy_v:.2f} cm = "
                       f"1/{p_exy / exy_v:.0f} of paper_tracker's {100 * p_exy:.1f} cm "
                       f"{mark(exy_v <= p_exy / 10)}")
        else:
            v, imp, exy_v = min(near, key=lambda n: n[1])
            least = mean(rows(f"paper_hardware {sc}", "default"), "impulse_lower_bound_Ns")
            out.append(f"- paper_hardware {sc}, at paper_tracker's impulse ({p_imp:.0f} N s "
                       f"± 10 %): no variant ✗ — the least impulse of the plan is "
                       f"{least:.0f} N s, more than paper_tracker spends (it does not follow "
                       f"the plan); the most frugal, {v}, spends {imp:.0f} N s for e_|x,y| "
                       f"{100 * exy_v:.2f} cm = 1/{p_exy / exy_v:.0f} of paper_tracker's "
                       f"{100 * p_exy:.1f} cm")
    d = rows("default map circle", "default")
    before = rows("default map circle", "previous default (TVLQR, per-thruster Σ∆)")
    exy, eth, imp = worst(d, "e_xy_paper_m"), worst(d, "e_theta_deg"), mean(d, "impulse_Ns")
    imp0 = mean(before, "impulse_Ns")
    out.append(f"- default map circle, default tracker, worst of {len(d)}: e_|x,y| "
               f"{100 * exy:.2f} cm ≤ 0.5 {mark(exy <= 0.005)}; e_θ {eth:.2f}° ≤ 0.5 "
               f"{mark(eth <= 0.5)}; {imp:.0f} N s a lap = 1/{imp0 / imp:.1f} of the previous "
               f"default's {imp0:.0f} N s, ≤ 1/3 {mark(imp <= imp0 / 3)}")
    return out


def fault_table(results: list[dict[str, Any]]) -> list[str]:
    def controller(r: dict[str, Any]) -> list[dict[str, Any]]:
        return [e for e in r["events"] if e["source"] == "controller"]

    def left(r: dict[str, Any]) -> str:
        gone = [e for e in r["events"] if "left the floor" in e["event"]]
        return f"; the platform left the floor at {gone[0]['t']:.1f} s" if gone else ""

    lines = [f"| thruster failing at t = {FAULT_AT:g} s (semicircle, paper_hardware, seed 0) | "
             "first commanded after [s] | found at [s] | found after failing [s] | "
             "found after its first pulse [s] | e_\\|x,y\\| [cm] | e_θ [°] | firings/s | "
             "wheel saturated [s] | what the controller logged |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    healthy = [r for r in results if r["variant"] == "default"]
    false = sum(bool(controller(r)) for r in healthy)
    others = [r for r in results if r["variant"] in VARIANTS and r["variant"] not in (
        "default", "paper_tracker", "previous default (TVLQR, per-thruster Σ∆)")
        and "fault_detection" not in " ".join(r["overrides"])]
    false_others = [r for r in others if controller(r)]
    within, after_pulse = [], []
    for k in range(8):
        (r,) = [r for r in results if r["variant"] == f"fault {k}"]
        found = [e for e in controller(r) if f"thruster {k} found failed" in e["event"]]
        first = r["first"][k]
        m = r["metrics"]
        cells = ["—"] * 3
        if found:
            t = found[0]["t"]
            cells = [f"{t:.1f}", f"{t - FAULT_AT:.1f}",
                     f"{t - first:.1f}" if first is not None else "—"]
            if t - FAULT_AT <= 2.0:
                within.append(k)
            if first is not None and t - first <= 2.0:
                after_pulse.append(k)
        logged = "; ".join(f"{e['t']:.1f} s: {e['event']}" for e in controller(r)) or "nothing"
        lines.append(f"| {k} | {'—' if first is None else f'{first - FAULT_AT:.1f}'} | "
                     f"{' | '.join(cells)} | {100 * m['e_xy_paper_m']:.2f} | "
                     f"{m['e_theta_deg']:.2f} | {m['firings_per_s']:.2f} | "
                     f"{m['wheel_saturated_s']:.1f} | {logged}{left(r)} |")
    faults = [r for r in results if r["variant"].startswith("fault ")]
    worst_exy = max(r["metrics"]["e_xy_paper_m"] for r in faults)
    lines += ["", f"Healthy runs of the default tracker in which a thruster was reported failed: "
                  f"{false} of {len(healthy)} {mark(false == 0)}; of its variants (the rows "
                  f"\"default, …\" and \"frugal …\", fault detection on): "
                  f"{len(false_others)} of {len(others)} {mark(not false_others)}"
                  + "".join(f"; {r['variant']}, {r['plant']} {' '.join(r['overrides'][-2:])}: "
                            f"{controller(r)[0]['t']:.1f} s {controller(r)[0]['event']}"
                            for r in false_others) + ".",
              f"Found within 2 s of failing: thrusters {within or 'none'}; within 2 s of their "
              f"first pulse after failing: thrusters {after_pulse or 'none'} of 8; e_|x,y| "
              f"≤ 5 cm in every run (worst {100 * worst_exy:.2f} cm) {mark(worst_exy <= 0.05)}.",
              "", f"| thruster stuck open at t = {FAULT_AT:g} s (semicircle, paper_hardware, "
              "seed 0) | e_\\|x,y\\| [cm] | e_θ [°] | impulse [N s] | wheel saturated [s] | "
              "what the controller logged |", "|---|---|---|---|---|---|"]
    for k in range(8):
        (r,) = [r for r in results if r["variant"] == f"stuck {k}"]
        m = r["metrics"]
        logged = "; ".join(f"{e['t']:.1f} s: {e['event']}" for e in controller(r)) or "nothing"
        lines.append(f"| {k} | {100 * m['e_xy_paper_m']:.2f} | {m['e_theta_deg']:.2f} | "
                     f"{m['impulse_Ns']:.0f} | {m['wheel_saturated_s']:.1f} | "
                     f"{logged}{left(r)} |")
    return lines


def replan_timing() -> list[str]:
    """Re-plan at every period on a recorded run's estimates: the time of each re-plan and
    of each whole step of the tracker."""
    import flatfloor
    from flatfloor.control.tracker import Tracker
    from flatfloor.running.description import describe
    from flatfloor.running.planning import plan_mission

    every = ["controller.replan_lead=0", "controller.replan_period=0.1"]
    cfg = flatfloor.load_config([HARDWARE], every)
    desc = describe("semicircle", cfg)
    plan, _ = plan_mission(desc)
    run = flatfloor.run("semicircle", cfg)
    ts = run.timeseries
    est = np.column_stack([ts[f"est_{k}"] for k in
                           ("x", "y", "theta", "vx", "vy", "omega", "wheel_speed")])
    tracker = Tracker.from_config(plan, desc.model, cfg.controller, desc.period_s)
    steps = []
    for t, x in zip(ts["t"], est, strict=True):
        on_tick = abs(t / desc.period_s - round(t / desc.period_s)) < 1e-6
        if on_tick and np.isfinite(x).all():
            t0 = time.perf_counter()
            tracker.step(float(t), x)
            steps.append(time.perf_counter() - t0)
    rp = 1e3 * np.array(tracker.replan_times)
    st = 1e3 * np.array(steps)
    m = run.metrics
    return [
        f"Re-planning at every period (`--config configs/paper_hardware.yaml --set "
        f"controller.replan_lead=0 --set controller.replan_period=0.1`, semicircle, "
        f"{rp.size} re-plans of {cfg.controller.replan_knots} knots over "
        f"{cfg.controller.replan_horizon:g} s on the run's own estimates): a re-plan "
        f"(plan and gains) median {np.median(rp):.1f} ms, p99 {np.percentile(rp, 99):.1f} ms, "
        f"largest {rp.max():.1f} ms; the tracker's whole step median {np.median(st):.1f} ms, "
        f"p99 {np.percentile(st, 99):.1f} ms — within 20 ms "
        f"{mark(np.percentile(st, 99) <= 20.0)} of the 100 ms period.",
        f"Flown that way the semicircle gives e_|x,y| {100 * m['e_xy_paper_m']:.2f} cm, e_θ "
        f"{m['e_theta_deg']:.2f}°, {m['impulse_Ns']:.0f} N s: each re-plan starts from the "
        "estimate and forgives the error, so the default re-plans only when the platform is "
        "5 cm ahead of the plan (which the default tracker never is on these plants).",
    ]


# ---------------------------------------------------------------------------------- figure


def figure(results: list[dict[str, Any]]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    FIGURES.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(16, 5.2), layout="constrained")
    axes = fig.subplots(1, len(PLANTS))
    markers = "o*sDv^<>phX"
    for ax, plant in zip(axes, PLANTS, strict=True):
        least = None
        for (variant, m) in zip(VARIANTS, markers, strict=True):
            rows = [r for r in results if r["plant"] == plant and r["variant"] == variant]
            imp = np.array([r["metrics"]["impulse_Ns"] for r in rows])
            exy = np.array([100 * r["metrics"]["e_xy_paper_m"] for r in rows])
            least = statistics.fmean(r["metrics"]["impulse_lower_bound_Ns"] for r in rows)
            x, y = imp.mean(), exy.mean()
            ax.errorbar(x, y, xerr=[[x - imp.min()], [imp.max() - x]],
                        yerr=[[y - exy.min()], [exy.max() - y]], fmt=m, ms=9 if m == "*" else 6,
                        capsize=2, label=variant)
        if least is not None:
            ax.axvline(least, color="0.4", ls=":", lw=1)
            ax.annotate(" least impulse\n of the plan", (least, 0.02),
                        xycoords=("data", "axes fraction"), color="0.3", fontsize=8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ticks = [100, 150, 200, 300, 500, 1000, 2000]
        ax.set_xticks(ticks, [str(v) for v in ticks])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("impulse [N s]")
        ax.set_ylabel("e_|x,y| [cm]")
        ax.set_title(plant)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    fig.suptitle("Tracking error against gas: mean over the runs, bars from the best to the "
                 "worst run (lower left is better)")
    path = FIGURES / "tracker_pareto.png"
    fig.savefig(path, dpi=110)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 seed × 3 roughness seeds")
    args = ap.parse_args()
    seeds, rough = (range(1), range(3)) if args.quick else (range(5), range(3))
    todo = jobs(seeds, rough)
    t0 = time.perf_counter()
    with get_context("spawn").Pool(2) as pool:
        results = pool.map(one_run, todo, chunksize=1)
    elapsed = time.perf_counter() - t0
    import flatfloor

    quick = " --quick" if args.quick else ""
    print(f"Command: `.venv/bin/python benchmarks/bench_tracker.py{quick}`"
          f" — {len(todo)} runs in {elapsed:.0f} s on "
          f"{describe_machine(f'flatfloor {flatfloor.__version__}')}.\n")
    print("\n".join(table(results)))
    print()
    print("\n".join(checks(results)))
    print()
    print("\n".join(fault_table(results)))
    print()
    print("\n".join(replan_timing()))
    print(f"\nFigure: {figure(results).relative_to(ROOT)}")


if __name__ == "__main__":
    main()
