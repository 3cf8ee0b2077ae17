"""``flatfloor run SCENARIO``: run a scenario and write its outputs."""

from __future__ import annotations

import argparse

from flatfloor.io.config import load_config


def run_run(args: argparse.Namespace) -> int:
    from flatfloor.io.outputs import prepare_out_dir, write_json, write_timeseries
    from flatfloor.scenarios import check_start_on_floor, run_scenario
    from flatfloor.sim.floor import load_floor

    overrides = list(args.set or [])
    if args.floor is not None:
        overrides.append(f"floor.map={args.floor}")
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    cfg = load_config(args.config or [], overrides)
    check_start_on_floor(cfg)
    floor = load_floor(cfg.floor)
    out = prepare_out_dir(args.out)
    outcome = run_scenario(args.scenario, cfg, floor)
    write_timeseries(out / "timeseries.csv", outcome.result)
    write_json(out / "metrics.json", outcome.metrics)
    events = outcome.result.meta.get("events", [])
    write_json(out / "events.json", events)
    from flatfloor.analysis.figures import save_figures

    save_figures(outcome.result, out / "figures", cfg.plant.wheel_speed_limit)
    m = outcome.metrics
    summary = ", ".join(
        f"{k} {m[k]:.4g}" for k in ("e_xy_m", "e_theta_deg", "wall_time_s") if m[k] is not None
    )
    print(f"{args.scenario}: {summary}")
    if events:
        print(f"{len(events)} events (faults, saturation, …) in {out}/events.json; first: "
              f"t={events[0]['t']:.1f} s {events[0]['source']}: {events[0]['event']}")
    print(f"wrote {out}/metrics.json, {out}/timeseries.csv, {out}/figures/*.png")
    return 0
