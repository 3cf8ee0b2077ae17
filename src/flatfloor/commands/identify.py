"""``flatfloor identify LOG.mcap [LOG2.mcap …] --out DIR``: the platform and the floor,
identified from logs (a ``flatfloor run sysid`` log, or any recording with the motion
capture, the commands and the wheel encoder)."""

from __future__ import annotations

import argparse
import math
from typing import Any

from flatfloor.commands import add_overwrite


def add_identify_parser(sub: Any) -> None:
    """Add the ``identify`` subcommand to the CLI's subparsers."""
    p = sub.add_parser(
        "identify", help="identify the platform and the floor from MCAP logs",
        description="Estimate, with 1-sigma uncertainties, the platform's mass, inertia, "
                    "centre-of-mass offset, each thruster's force and direction, the valve "
                    "delays, the regulator's droop, the wheel's inertia, friction and motor "
                    "lag, and the floor's height map over the traversed area, from one or "
                    "more logs (only /mocap/pose, /cmd/thrusters, /cmd/wheel and "
                    "/wheel/encoder are read). Writes identified.yaml (for --config), "
                    "identification.json, floor_height.png, floor_confidence.png, fits.png.",
    )
    p.add_argument("logs", nargs="+", metavar="LOG.mcap", help="one or more MCAP logs")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--config", action="append", default=[], metavar="FILE.yaml",
                   help="the nominal platform (its platform: section; default: the first "
                   "log's configuration)")
    p.add_argument("--floor-spacing", type=float, default=0.5, metavar="M",
                   help="knot spacing of the learnt height map [m] (default 0.5, about the "
                   "pads' circle; finer maps need more coverage than a 5-minute log gives)")
    p.add_argument("--no-floor", action="store_true",
                   help="do not learn the floor (a level floor is assumed)")
    p.add_argument("--known-floor", metavar="FILE.yaml", default=None,
                   help="the floor is known (measured, or learnt before): the floor: "
                   "section of FILE (map, size, height_range, roughness, joints) is taken "
                   "as it, its push along the track is taken off the motion and no floor "
                   "is learnt; with a long --window the thrusters come out as on a level "
                   "floor")
    p.add_argument("--window", type=float, default=None, metavar="S",
                   help="length of the stretches whose starting position and velocity are "
                   "unknown [s] (default 12): longer ones use more of each pulse's effect "
                   "and suit a level floor (100 s gives about half the σ), shorter ones keep "
                   "a floor the map does not hold from building up into the thrusters")
    add_overwrite(p)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")


def run_identify(args: argparse.Namespace) -> int:
    import numpy as np

    from flatfloor.config import config_to_dict, load_config
    from flatfloor.errors import ConfigError
    from flatfloor.identification.data import load_recording
    from flatfloor.identification.estimate import WINDOW_S, Problem, Setup, fit, physical
    from flatfloor.identification.floor import FloorBasis
    from flatfloor.identification.outputs import write_outputs
    from flatfloor.io.folder import OutputFolder, check_path

    out = check_path(args.out, "--out")
    for path in args.logs:
        check_path(path, "LOG")
    if not (math.isfinite(args.floor_spacing) and 0.1 <= args.floor_spacing <= 5.0):
        raise ConfigError(f"--floor-spacing {args.floor_spacing}: between 0.1 and 5 m")
    window = WINDOW_S if args.window is None else args.window
    if not (math.isfinite(window) and 2.0 <= window <= 3600.0):
        raise ConfigError(f"--window {args.window}: between 2 and 3600 s")
    known = known_info = None
    if args.known_floor is not None:  # read before the logs: a bad file fails at once
        from flatfloor.sim.floor import load_floor

        check_path(args.known_floor, "--known-floor")
        floor_cfg = load_config([args.known_floor]).floor
        known = load_floor(floor_cfg)
        known_info = {"file": str(args.known_floor), "floor": config_to_dict(floor_cfg)}
    config = config_to_dict(load_config(args.config)) if args.config else None
    recs = [load_recording(p, config) for p in args.logs]
    cfg = recs[0].config
    setup = Setup.from_config(cfg)
    for p, r in zip(args.logs, recs, strict=True):
        if r.cmd_on.shape[1] != setup.n:
            raise ConfigError(f"{p}: {r.cmd_on.shape[1]} valves commanded, the platform has "
                              f"{setup.n} thrusters")
    floor = None
    if known is None and not args.no_floor:
        xs = np.concatenate([r.pose[:, 0] for r in recs])
        ys = np.concatenate([r.pose[:, 1] for r in recs])
        floor = FloorBasis.around(xs, ys, args.floor_spacing)
    result = fit(Problem(recs, setup, floor, window, known_floor=known))
    est = physical(result)
    command = "flatfloor identify " + " ".join(args.logs)
    with OutputFolder(out, command, overwrite=args.overwrite) as folder:
        data = write_outputs(folder.building, result, est, list(args.logs),
                             dict(cfg.get("platform") or {}), command, known_floor=known_info)
        folder.commit()
    if not args.quiet:
        p = data["parameters"]

        def show(k: str, scale: float = 1.0, unit: str = "") -> str:
            e = p[k]
            if e["value"] is None:
                return f"{k} not excited"
            return f"{k} {e['value'] * scale:.5g} ± {e['sigma'] * scale:.2g}{unit}"

        print(", ".join([show("mass", 1, " kg"), show("inertia", 1, " kg m²"),
                         show("com_offset_x", 1e3, " mm"), show("com_offset_y", 1e3, " mm"),
                         show("valve_delay_open", 1e3, " ms"),
                         show("valve_delay_close", 1e3, " ms")]))
        flagged = data["not_excited"]
        print(f"not excited: {', '.join(flagged) if flagged else 'none'}")
        maps = "floor_height.png, floor_confidence.png, " if data["floor"] else ""
        print(f"wrote {out}/: identified.yaml, identification.json, {maps}fits.png")
    return 0
