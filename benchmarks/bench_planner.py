"""Planner benchmark: flatfloor's Hermite–Simpson planner (CasADi + IPOPT, exact Hessian)
against the paper's own stack, Drake ``DirectCollocation`` + IPOPT, on identical problems.

Run:  .venv/bin/python benchmarks/bench_planner.py [--quick] [--no-drake] [--repeats N]

Identical problem on both sides: the same 41 knots, Drake's Hermite–Simpson collocation
(the compressed form of docs/design.md §4, as ours), the same per-knot cost Σ_k u_kᵀ R u_k (added as
one quadratic cost per knot's input — Drake's AddRunningCost would weight it by the time
step), the same thrust/torque bounds at every knot, the same state bounds at the interior
knots, the same fixed end states, and the same dynamics: Drake's system is a
``SymbolicVectorSystem`` built from :func:`flatfloor.model.dynamics.state_derivative` on
pydrake symbols. Drake runs IPOPT with Drake's defaults (no Hessian → L-BFGS; IPOPT's own
tolerances and bound relaxation). Initial guesses for Drake:

- ``ours``: the same start as our first IPOPT attempt (:meth:`Planner.initial_guess`: the
  linearised optimum where the planner uses it, else the interpolation below) — primal only,
  Drake has no way to take our multipliers;
- ``interp``: the cubic interpolation and constant inputs (our start before the linearised
  optimum existed), for the two nearly linear segments;
- ``paper``: the paper's style, a straight line in state by ``SetInitialTrajectory``, no
  input guess.

Figures are wall-clock times of the solver call on this machine, best (min) and median of
repeats (ours: at least ``--repeats``, more if that takes under a second — up to 1000 — so
that a median is not one burst of the other jobs on a shared machine); ratios are against
the named peer, measured in the same run.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from machine import describe_machine

from flatfloor.config import load_config
from flatfloor.control.planner import Planner, _guess
from flatfloor.control.waypoints import circle_states
from flatfloor.model.dynamics import state_derivative

CFG = load_config()
PLATFORM = CFG.platform.to_platform()
PLANNER = Planner(PLATFORM, CFG.planner, CFG.floor.area)
N = CFG.planner.knots
CIRCLE = circle_states((0.5, 2.0), 0.5, 40, 200.0)
SEGMENT_T = 5.0
LINE = (np.array([0.0, 1.5, 0, 0, 0, 0, 0]), np.array([2.0, 1.5, 0, 0, 0, 0, 0]), 60.0)
TURN = (np.array([-1.0, -1.0, 0, 0, 0, 0, 0]), np.array([1.0, 1.0, 2.0, 0, 0, 0, 0]), 20.0)


def machine() -> str:
    return describe_machine()


def _drake_version() -> str:
    from importlib.metadata import version

    try:
        return version("drake")
    except Exception:  # noqa: BLE001 - only for the report
        return "?"


def timed(fn: Any, repeats: int, seconds: float = 0.0) -> tuple[float, float, Any]:
    """(min, median) wall time [s] of fn() over repeats — or more, up to 1000, so that the
    repeats take about ``seconds`` (a median over a few milliseconds is one burst of the
    other jobs on a shared machine) — and the last result."""
    times = []
    out = None
    t0 = time.perf_counter()
    out = fn()
    times.append(time.perf_counter() - t0)
    if seconds > 0:
        repeats = max(repeats, min(1000, math.ceil(seconds / max(times[0], 1e-6))))
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), out


# ----------------------------------------------------------------------------- Drake


class DrakePeer:
    """The paper's stack for the same problem: Drake DirectCollocation + IPOPT."""

    def __init__(self) -> None:
        from pydrake.symbolic import MakeVectorVariable, cos, sin
        from pydrake.systems.primitives import SymbolicVectorSystem

        p = PLATFORM
        x = MakeVectorVariable(7, "x")
        u = MakeVectorVariable(p.nu, "u")
        f = state_derivative(
            x, u, sin(x[2]), cos(x[2]), p.mass, p.inertia, p.wheel_inertia, p.wrench_matrix,
            0.0, 0.0, 0.0, 0.0,
        )
        self.system = SymbolicVectorSystem(
            state=x, input=u, dynamics=np.array(f, dtype=object), time_period=0.0
        )
        self.context = self.system.CreateDefaultContext()

    def solve(self, x_init: np.ndarray, x_final: np.ndarray, duration: float,
              guess: str) -> dict[str, Any]:
        from pydrake.planning import DirectCollocation
        from pydrake.solvers import IpoptSolver, SolverOptions
        from pydrake.trajectories import PiecewisePolynomial

        xi, xf, t, n = PLANNER.check_request(x_init, x_final, duration, N)
        h = t / (n - 1)
        t0 = time.perf_counter()
        dc = DirectCollocation(self.system, self.context, n, h, h)
        prog = dc.prog()
        q = 2.0 * np.diag(PLANNER.r_diag)  # ½ uᵀ Q u = uᵀ R u
        for k in range(n):
            prog.AddBoundingBoxConstraint(PLANNER.u_lower, PLANNER.u_upper, dc.input(k))
            prog.AddQuadraticCost(q, np.zeros(PLATFORM.nu), dc.input(k))
            if 0 < k < n - 1:
                prog.AddBoundingBoxConstraint(PLANNER.x_lower, PLANNER.x_upper, dc.state(k))
        prog.AddBoundingBoxConstraint(xi, xi, dc.initial_state())
        prog.AddBoundingBoxConstraint(xf, xf, dc.final_state())
        if guess in ("ours", "interp"):
            if guess == "ours":
                x0, u0 = PLANNER.initial_guess(xi, xf, t, n)
            else:
                x0 = _guess(xi, xf, n, t)
                u0 = np.tile(0.005 * (PLANNER.u_lower + PLANNER.u_upper), (n, 1))
            for k in range(n):
                prog.SetInitialGuess(dc.state(k), x0[k])
                prog.SetInitialGuess(dc.input(k), u0[k])
            for k in range(n - 1):
                prog.SetInitialGuess(dc.time_step(k), [h])
        else:  # the paper's / Underactuated's style
            dc.SetInitialTrajectory(
                PiecewisePolynomial(),
                PiecewisePolynomial.FirstOrderHold([0.0, t], np.column_stack((xi, xf))),
            )
        build = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            log = Path(tmp) / "ipopt.txt"
            opts = SolverOptions()
            opts.SetOption(IpoptSolver.id(), "output_file", str(log))  # only to count iterations
            opts.SetOption(IpoptSolver.id(), "file_print_level", 3)
            t1 = time.perf_counter()
            res = IpoptSolver().Solve(prog, None, opts)
            solve = time.perf_counter() - t1
            iters = -1
            for line in log.read_text().splitlines():
                if line.startswith("Number of Iterations"):
                    iters = int(line.split(":")[1])
        u = np.array([res.GetSolution(dc.input(k)) for k in range(n)])
        return {
            "time": solve, "build": build, "cost": res.get_optimal_cost(), "iterations": iters,
            "status": res.get_solver_details().ConvertStatusToString(),
            "success": res.is_success(), "u_min": float(u[:, 1:].min()),
        }


# ----------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="skip Drake's 40-segment circle")
    ap.add_argument("--no-drake", action="store_true", help="ours only")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args(argv)
    rep = args.repeats
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    say(f"machine: {machine()}")
    say(f"knots per segment: {N}; IPOPT tol {CFG.planner.tolerance:g}")

    # --- ours: build and cold single segments
    t0 = time.perf_counter()
    first = PLANNER.plan(CIRCLE[0], CIRCLE[1], SEGMENT_T)
    say(f"ours: first plan incl. NLP build {time.perf_counter() - t0:.3f} s "
        f"(build {first.build_time_s:.3f} s)")
    problems = {
        "circle segment (5 s)": (CIRCLE[0], CIRCLE[1], SEGMENT_T),
        "line (60 s)": LINE,
        "turn 2 rad + 2.8 m (20 s)": TURN,
    }
    ours: dict[str, dict[str, Any]] = {}
    for name, (a, b, t) in problems.items():
        lo, med, res = timed(lambda a=a, b=b, t=t: PLANNER.plan(a, b, t), rep, 1.0)
        glo, _, _ = timed(lambda a=a, b=b, t=t: PLANNER.initial_guess(a, b, t), rep, 0.3)
        ours[name] = {"min": lo, "med": med, "cost": res.cost, "iterations": res.iterations}
        say(f"ours  {name:28s} cold: min {lo * 1e3:7.1f} ms, median {med * 1e3:7.1f} ms, "
            f"{res.iterations} it, cost {res.cost:.10g} (checks + start point alone: "
            f"{glo * 1e3:.2f} ms)")

    # --- ours: the 40-segment circle
    lo, med, circ = timed(lambda: PLANNER.plan_waypoints(CIRCLE, SEGMENT_T, closed=True),
                          max(3, rep // 4))
    seg_it = [s.iterations for s in circ.segments]
    say(f"ours  circle, 40 segments: min {lo:.3f} s, median {med:.3f} s "
        f"({lo / 40 * 1e3:.1f} ms per segment), {circ.iterations} it "
        f"(first {seg_it[0]}, others {min(seg_it[1:])}–{max(seg_it[1:])}), "
        f"cost {circ.cost:.10g}")

    # --- ours: warm re-solve of a segment whose target moved 2 cm
    moved = {}
    for label, (a, b, t), base in (
        ("circle segment", problems["circle segment (5 s)"], first),
        ("line", LINE, PLANNER.plan(*LINE)),
    ):
        for d in ((0.02, 0.0), (0.0, 0.02), (0.02 / math.sqrt(2), 0.02 / math.sqrt(2))):
            target = np.array(b, dtype=float)
            target[:2] += d
            wlo, wmed, w = timed(lambda a=a, t=t, target=target, base=base:
                                 PLANNER.plan(a, target, t, warm_start=base), rep, 0.5)
            clo, _, c = timed(lambda a=a, t=t, target=target: PLANNER.plan(a, target, t), 3)
            key = f"{label} target +({d[0]:.3g}, {d[1]:.3g}) m"
            moved[key] = {"min": wlo, "med": wmed, "it": w.iterations,
                          "rel": abs(w.cost / c.cost - 1), "cold_min": clo}
            say(f"ours  warm re-solve, {key:40s}: min {wlo * 1e3:6.1f} ms, "
                f"median {wmed * 1e3:6.1f} ms, {w.iterations} it "
                f"(cold {clo * 1e3:.1f} ms, {c.iterations} it; |Δcost| {moved[key]['rel']:.1e})")

    # --- Drake
    drake: dict[str, dict[str, Any]] = {}
    drake_circle = None
    if not args.no_drake:
        try:
            peer = DrakePeer()
        except ImportError as e:
            say(f"Drake not available ({e}); install the bench extra: pip install drake")
            peer = None
        if peer is not None:
            say(f"Drake {_drake_version()} DirectCollocation + IPOPT (Drake's defaults)")
            for name, (a, b, t) in problems.items():
                guesses = ("ours", "paper") if name.startswith("turn") else (
                    "ours", "interp", "paper")
                for guess in guesses:
                    r = peer.solve(a, b, t, guess)
                    drake[f"{name} / {guess}"] = r
                    rel = (r["cost"] - ours[name]["cost"]) / ours[name]["cost"]
                    say(f"drake {name:28s} guess {guess:6s}: {r['time']:7.2f} s, "
                        f"{r['iterations']} it, {r['status']}, cost {r['cost']:.10g} "
                        f"(rel. to ours {rel:+.1e}; min thrust {r['u_min']:.1e} N) → ours is "
                        f"{r['time'] / ours[name]['min']:.0f}× faster (best) / "
                        f"{r['time'] / ours[name]['med']:.0f}× (median)")
            if not args.quick:
                t1 = time.perf_counter()
                total, cost = 0.0, 0.0
                x_start = CIRCLE[0]
                for i in range(40):
                    r = peer.solve(x_start, CIRCLE[(i + 1) % 40], SEGMENT_T, "ours")
                    total += r["time"]
                    cost += r["cost"]
                    x_start = circ.segments[i].trajectory.x[-1]
                drake_circle = {"time": total, "cost": cost}
                say(f"drake circle, 40 segments (each cold, our guess): {total:.1f} s solving "
                    f"({time.perf_counter() - t1:.1f} s wall), cost {cost:.10g} "
                    f"(rel. to ours {(cost - circ.cost) / circ.cost:+.1e}) → ours is "
                    f"{total / lo:.0f}× faster")

    # --- summary against the targets
    say()
    say("targets:")
    if drake:
        worst_rel = max(
            abs(r["cost"] - ours[k.split(" / ")[0]]["cost"]) / ours[k.split(" / ")[0]]["cost"]
            for k, r in drake.items()
        )
        say(f"  same optimum as Drake (|Δcost|/cost ≤ 1e-6): worst {worst_rel:.1e} "
            f"{'PASS' if worst_rel <= 1e-6 else 'FAIL'}")
        for name in problems:
            r = drake[f"{name} / ours"]
            ratio = r["time"] / ours[name]["med"]
            say(f"  ≥ 200× faster than Drake per segment, {name}, same guess, median: "
                f"{ratio:.0f}× (best: {r['time'] / ours[name]['min']:.0f}×) "
                f"{'PASS' if ratio >= 200 else 'FAIL'}")
        if drake_circle is not None:
            ratio = drake_circle["time"] / 40 / (lo / 40)
            say(f"  ≥ 200× faster than Drake per segment of the 40-segment circle (ours with "
                f"warm starts, Drake cold): {ratio:.0f}× {'PASS' if ratio >= 200 else 'FAIL'}")
    say(f"  40-segment circle < 1.5 s: min {lo:.3f} s, median {med:.3f} s "
        f"{'PASS' if med < 1.5 else 'FAIL'}")
    for key, m in moved.items():
        say(f"  warm re-solve < 20 ms, {key}: median {m['med'] * 1e3:.1f} ms, min "
            f"{m['min'] * 1e3:.1f} ms {'PASS' if m['med'] < 0.020 else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
