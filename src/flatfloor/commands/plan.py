"""``flatfloor plan``: plan one optimal trajectory between two states and write it as JSON.

Contract (docs/design.md §7)::

    flatfloor plan --from S --to S --duration T [--knots N] [--config …] [--set …] --out FILE.json

with S seven comma-separated numbers ``x,y,θ,ẋ,ẏ,θ̇,ω_w`` (SI units, radians). FILE.json holds
``t`` (N), ``x`` (N×7), ``u`` (N×9), ``dx`` (N×7), ``cost``, ``solve_time_s``, ``iterations``
and ``status``; it is written atomically, so a failed run leaves no file behind.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flatfloor.errors import FlatfloorError
from flatfloor.paths import check_path


def parse_state(text: str, option: str) -> NDArray[np.float64]:
    """Parse ``"x,y,θ,ẋ,ẏ,θ̇,ω_w"`` into shape (7,).

    Raises
    ------
    FlatfloorError : one line naming ``option`` when the text is not 7 finite numbers.
    """
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 7:
        raise FlatfloorError(
            f"{option}: expected 7 comma-separated numbers x,y,θ,ẋ,ẏ,θ̇,ω_w, got {len(parts)} "
            f"in {text!r}"
        )
    values = []
    for i, p in enumerate(parts):
        try:
            v = float(p)
        except ValueError:
            raise FlatfloorError(f"{option}: value {i + 1} ({p!r}) is not a number") from None
        if not math.isfinite(v):
            raise FlatfloorError(f"{option}: value {i + 1} ({p!r}) is not a finite number")
        values.append(v)
    return np.array(values)


def run_plan(args: argparse.Namespace) -> int:
    """Run ``flatfloor plan`` from parsed arguments; returns the exit status (0).

    Raises
    ------
    FlatfloorError : a bad state, config, request or output path, or a planning failure —
        one line; the CLI prints it and exits with status 2.
    """
    from flatfloor.config import load_config
    from flatfloor.control.planner import Planner

    x_init = parse_state(args.from_state, "--from")
    x_final = parse_state(args.to_state, "--to")
    duration = float(args.duration)
    if not math.isfinite(duration) or duration <= 0:
        raise FlatfloorError(f"--duration: must be a positive number of seconds, got {duration}")
    if args.knots is not None and args.knots < 3:
        raise FlatfloorError(f"--knots: must be at least 3, got {args.knots}")
    out = check_path(args.out, "--out")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise FlatfloorError(f"--out: folder {str(folder)!r} does not exist")
    if out.is_dir():
        raise FlatfloorError(f"--out: {str(out)!r} is a folder, expected a file name")
    if not os.access(folder, os.W_OK):
        raise FlatfloorError(f"--out: folder {str(folder)!r} is not writable")

    cfg = load_config(args.config or [], args.set or [])
    platform = cfg.platform.to_platform()
    planner = Planner(platform, cfg.planner, cfg.floor.area)
    result = planner.plan(x_init, x_final, duration, knots=args.knots)
    try:
        result.save(str(out))
    except OSError as e:
        raise FlatfloorError(f"--out: cannot write {str(out)!r} ({e.strerror or e})") from None
    print(
        f"planned {result.trajectory.n_knots} knots over {duration:g} s: cost {result.cost:.6g}, "
        f"{result.iterations} iterations, {result.solve_time_s * 1e3:.1f} ms "
        f"({result.status}); wrote {out}"
    )
    return 0
