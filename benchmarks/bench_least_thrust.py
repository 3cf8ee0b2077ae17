"""``impulse_lower_bound_Ns``'s least-thrust LPs: the certified thruster pairs of
:func:`flatfloor.analysis.effort.least_thrust` against HiGHS alone on the same samples (the
named peer: one block-diagonal ``scipy.optimize.linprog`` over every sample, which is what
the bound used before, and still uses for the samples no pair meets), in the same run; and
the import of ``scipy.optimize`` that a run no longer pays when every sample is met by a pair.

Samples: 2001 random body-frame demands (normal, σ = 3 N per axis: a 200 s run at 10 Hz),
for the ESA layout and for its thrusters misaligned by up to ±3° (no two directions
parallel, so no thrusters merge).

Usage: ``.venv/bin/python benchmarks/bench_least_thrust.py``
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
from machine import describe_machine

from flatfloor.analysis.effort import _least_thrust_by_pairs, least_thrust
from flatfloor.config import Config


def highs(directions: np.ndarray, forces: np.ndarray, demand: np.ndarray) -> np.ndarray:
    """The peer: every sample by HiGHS, as one block-diagonal LP (the rows of no pair)."""
    import flatfloor.analysis.effort as effort

    real = effort._least_thrust_by_pairs
    effort._least_thrust_by_pairs = lambda d, f, q: (np.zeros(len(q)), np.zeros(len(q), bool))
    try:
        return least_thrust(directions, forces, demand)
    finally:
        effort._least_thrust_by_pairs = real


def best_of(fn, *args, repeat: int = 5) -> tuple[float, np.ndarray]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args)
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    print(describe_machine())
    platform = Config().platform.to_platform()
    cases = {"ESA layout, circle-like demands": (np.array(platform.directions),
                                                 np.array(platform.forces))}
    rng = np.random.default_rng(5)
    a = np.radians(rng.uniform(-3, 3, 8))
    d = np.array(platform.directions)
    cases["misaligned ±3°"] = (np.column_stack((np.cos(a) * d[:, 0] - np.sin(a) * d[:, 1],
                                                np.sin(a) * d[:, 0] + np.cos(a) * d[:, 1])),
                               rng.uniform(8, 11, 8))
    demand = rng.normal(0, 3, (2001, 2))  # 2001 samples: a 200 s run at 10 Hz
    highs(*cases["ESA layout, circle-like demands"], demand[:2])  # import scipy first
    for name, (dirs, forces) in cases.items():
        t_pairs, v_pairs = best_of(least_thrust, dirs, forces, demand)
        t_highs, v_highs = best_of(highs, dirs, forces, demand)
        solved = _least_thrust_by_pairs(dirs, forces, demand)[1].mean()
        err = float(np.max(np.abs(v_pairs - v_highs)))
        print(f"{name}: {len(demand)} samples, {solved:.1%} met by a certified pair; "
              f"pairs (+ HiGHS for the rest) {t_pairs * 1e3:.2f} ms, HiGHS alone "
              f"{t_highs * 1e3:.2f} ms: {t_highs / t_pairs:.1f}x faster; largest difference "
              f"{err:.1e} N")
    imports = []
    for _ in range(5):
        out = subprocess.run([sys.executable, "-c", "import time, numpy; t = time.perf_counter();"
                              " import scipy.sparse, scipy.optimize;"
                              " print(time.perf_counter() - t)"],
                             capture_output=True, text=True, check=True)
        imports.append(float(out.stdout))
    print(f"import scipy.sparse, scipy.optimize (no longer paid when every sample is met by a "
          f"pair): {min(imports) * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
