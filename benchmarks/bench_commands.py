"""Whole commands, as a user waits for them: ``flatfloor run coast`` (60 s simulated),
``flatfloor run circle`` (200 s) and the first run after install, each a subprocess timed by
the wall clock from start to exit (start-up, imports, numba's cache, planning, the run, the
log, ``report.html``), the median of ``--repeat``, each against the same machine's bare
``python -c "import numpy"`` measured in the same run, interleaved with them.

The first run after install: ``make demo`` installs with ``make warm`` (the Makefile's
install stamp), which compiles the numba kernels into their cache. Here each cold trial gives
numba an empty cache (``NUMBA_CACHE_DIR``, a fresh folder: the tree's own cache, which other
runs use, is left alone), runs ``make warm`` into it, then times the demo's command
(``flatfloor run circle --floor default``) once: the first run after install, against the
median of the same command warm. ``--unwarmed`` also times one first run without the warm-up
(numba compiling every kernel on first use).

CPU time (user + system, of the command and its children) is given beside the wall time: on
a shared machine the wall clock includes waiting for a core.

Usage: ``.venv/bin/python benchmarks/bench_commands.py [--repeat N] [--cold N] [--unwarmed]``
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe_machine

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
FLATFLOOR = str(BIN / "flatfloor")


def timed(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """Run ``cmd`` to its end; its wall time and CPU time (children's user + system) [s]."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="runs of each warm command")
    ap.add_argument("--cold", type=int, default=3, help="first runs after a fresh warm-up")
    ap.add_argument("--unwarmed", action="store_true",
                    help="also one first run with an empty numba cache and no warm-up")
    args = ap.parse_args()

    commands = {
        "numpy": [sys.executable, "-c", "import numpy"],
        "coast": [FLATFLOOR, "run", "coast", "--quiet"],
        "circle": [FLATFLOOR, "run", "circle", "--quiet"],
        "demo": [FLATFLOOR, "run", "circle", "--floor", "default", "--quiet"],
        "coast --figures": [FLATFLOOR, "run", "coast", "--quiet", "--figures"],
    }
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in commands}
    cold: list[tuple[float, float]] = []
    warmups: list[tuple[float, float]] = []
    unwarmed: tuple[float, float] | None = None
    load_start = load()
    with tempfile.TemporaryDirectory(prefix="bench-commands-") as tmp:
        n = 0

        def out() -> list[str]:
            nonlocal n
            n += 1
            return ["--out", f"{tmp}/out-{n}"]

        for name, cmd in commands.items():  # once each, unmeasured: file caches, .pyc
            timed(cmd + (out() if name != "numpy" else []))
        for _ in range(args.repeat):
            for name, cmd in commands.items():
                times[name].append(timed(cmd + (out() if name != "numpy" else [])))
        for k in range(args.cold):
            env = {**os.environ, "NUMBA_CACHE_DIR": f"{tmp}/numba-{k}"}
            warmups.append(timed(["make", "--no-print-directory", "-s", "warm",
                                  f"BIN={BIN}"], env))
            cold.append(timed(commands["demo"] + out(), env))
        if args.unwarmed:
            env = {**os.environ, "NUMBA_CACHE_DIR": f"{tmp}/numba-unwarmed"}
            unwarmed = timed(commands["demo"] + out(), env)

    def med(xs: list[tuple[float, float]]) -> tuple[float, float]:
        return statistics.median(w for w, _ in xs), statistics.median(c for _, c in xs)

    peer = med(times["numpy"])
    print(f"machine: {describe_machine()}; load average {load_start} at the start, "
          f"{load()} at the end")
    print(f"median of {args.repeat} (cold: of {args.cold}), wall clock; peer: "
          f"`python -c \"import numpy\"` {peer[0]:.3f} s\n")
    print("| command | wall [s] | CPU [s] | × peer (wall) | target |")
    print("|---|---|---|---|---|")
    rows = [
        ("`flatfloor run coast` (60 s simulated)", med(times["coast"]), "≤ 2 s"),
        ("`flatfloor run circle` (200 s)", med(times["circle"]), "≤ 3 s"),
        ("`flatfloor run circle --floor default` (the demo), warm", med(times["demo"]), ""),
        ("the same, first run after `make warm` (fresh numba cache)", med(cold),
         f"≤ 1.5 × warm = {1.5 * med(times['demo'])[0]:.2f} s"),
        ("`flatfloor run coast --figures` (PNGs too)", med(times["coast --figures"]), ""),
        ("`make warm` (the install step: three tiny runs, compiling)", med(warmups), ""),
    ]
    if unwarmed is not None:
        rows.append(("the demo, first run with an empty cache and no warm-up", unwarmed, ""))
    for label, (wall, cpu), target in rows:
        print(f"| {label} | {wall:.2f} | {cpu:.2f} | {wall / peer[0]:.1f}× | {target} |")
    print(f"| `python -c \"import numpy\"` (peer) | {peer[0]:.3f} | {peer[1]:.3f} | 1× | |")
    first = med(cold)[0] / med(times["demo"])[0]
    print(f"\nfirst run after install / warm run: {first:.2f}× (target ≤ 1.5×)")
    print("all wall times [s]:")
    for name, xs in times.items():
        print(f"  {name}: " + " ".join(f"{w:.2f}" for w, _ in xs))
    print("  cold: " + " ".join(f"{w:.2f}" for w, _ in cold))


if __name__ == "__main__":
    main()
