"""Plant + sensors speed: real-time factor at 1 kHz physics for one platform.

Peers measured in the same run:

- the kernel (numba) against its numpy reference (`advance_reference`), flat and default floor;
- a whole `flatfloor run coast` (CLI process: start-up, sensors, outputs included) against the
  same run with the numpy reference kernel swapped in;
- a whole 2 h `flatfloor run coast` (the 1000x real-time target) against the 200 s run of the
  same command (the ratio of their real-time factors).

Run: `.venv/bin/python benchmarks/bench_plant.py`
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time

import numpy as np
from machine import describe_machine

from flatfloor.config import load_config
from flatfloor.sim import kernel
from flatfloor.sim.floor import FloorMap, load_floor

SIM_S = 200.0
LONG_S = 7200.0  # the long coast of bench_cli: 2 h simulated, the fixed cost amortised
N_REF = 4000  # steps of the slow numpy reference, extrapolated


def best_of(fn, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def machine() -> str:
    return describe_machine()


def bench_kernel() -> None:
    cfg = load_config()
    p = cfg.plant.to_platform()
    rng = np.random.default_rng(0)
    steps = int(SIM_S * 1000)
    u = np.zeros((steps, p.nu))
    u[:, 0] = rng.uniform(-1, 1, steps)
    u[:, 1:] = 10.0 * (rng.random((steps, p.n_thrusters)) < 0.1)
    x0 = np.array([0.5, 1.5, 0.0, 0.01, 0.0, 0.0, 0.0])
    floors = {
        "flat": FloorMap.flat_floor(),
        "default map": load_floor(load_config(overrides=["floor.map=default"]).floor),
    }
    print(f"kernel: {SIM_S:.0f} s at 1 kHz ({steps} RK4 steps), 3 pads")
    for name, floor in floors.items():
        pads = kernel.contact_points(p, "pads")
        args = (
            p.mass, p.inertia, p.wheel_inertia, p.wrench_matrix, p.wheel_torque_limit,
            p.wheel_speed_limit, 0.0, 0.0, pads, *floor.kernel_args(),
        )
        kernel.advance(x0, u[:10], 0.001, *args)  # load the compiled kernel
        # best of 7: the kernel run is short (~30 ms) and the machine may be shared
        t_nb = best_of(lambda a=args: kernel.advance(x0, u, 0.001, *a), 7)
        t_np = best_of(
            lambda f=floor, pp=pads: kernel.advance_reference(x0, u[:N_REF], 0.001, p, f, pp), 1
        ) * (steps / N_REF)
        print(
            f"  {name:12s} numba {SIM_S / t_nb:9.0f}x real time ({steps / t_nb / 1e6:.2f} M "
            f"steps/s, {t_nb / steps * 1e9:.0f} ns/step) | numpy reference "
            f"{SIM_S / t_np:6.1f}x | numba/numpy {t_np / t_nb:6.0f}x"
        )


def bench_loop() -> None:
    """The coast scenario's loop in one process: plant, sensors and recorder, no outputs."""
    from flatfloor.running.execute import run_scenario

    print(f"coast scenario loop in-process, {SIM_S:.0f} s (plant + sensors + recorder)")
    for floor in ("flat", "default"):
        cfg = load_config(overrides=[f"floor.map={floor}", f"scenario.duration={SIM_S}",
                                     "scenario.initial_state=[0.5,1.5,0,0,0,0,0]"])
        fl = load_floor(cfg.floor)
        run_scenario("coast", cfg, fl)
        t = best_of(lambda c=cfg, f=fl: run_scenario("coast", c, f))
        print(f"  {floor:8s} {t:.3f} s = {SIM_S / t:6.0f}x real time")


def bench_cli() -> None:
    print(f"flatfloor run coast, {SIM_S:.0f} s, CLI process (start-up + outputs included)")
    with tempfile.TemporaryDirectory() as tmp:
        for floor in ("flat", "default"):
            cmd = [
                sys.executable, "-m", "flatfloor.cli", "run", "coast", "--floor", floor,
                "--set", f"scenario.duration={SIM_S}",
                "--set", "scenario.initial_state=[0.5,1.5,0,0,0,0,0]", "--out", tmp,
            ]
            subprocess.run(cmd, check=True, capture_output=True)  # warm the numba cache
            t = best_of(lambda c=cmd: subprocess.run(c, check=True, capture_output=True))
            peer = [
                sys.executable, "-c",
                "import sys, flatfloor.sim.plant as P, flatfloor.sim.kernel as K\n"
                "def adv(x, u, dt, m, I, Iw, W, tl, wl, v, c, pads, *fa):\n"
                "    pl = adv.plant\n"
                "    return K.advance_reference(x, u, dt, pl.platform, pl.floor, pads, v, c), 0\n"
                "orig = P.Plant.__init__\n"
                "def init(self, *a, **k):\n"
                "    orig(self, *a, **k); adv.plant = self\n"
                "P.Plant.__init__ = init; P.advance = adv\n"
                "from flatfloor.cli import main\n"
                "sys.exit(main(sys.argv[1:]))",
                *cmd[3:],
            ]
            short = [a.replace(f"scenario.duration={SIM_S}", "scenario.duration=20") for a in peer]
            t_peer = best_of(lambda c=short: subprocess.run(c, check=True, capture_output=True), 1)
            t_peer *= SIM_S / 20.0
            print(
                f"  {floor:8s} wall {t:.3f} s = {SIM_S / t:6.0f}x real time | "
                f"numpy-kernel peer {SIM_S / t_peer:5.1f}x | ratio {t_peer / t:5.0f}x"
            )
            # the 2 h coast, the same command; its peer is the 200 s run just measured: the
            # ratio of the real-time factors is what amortising the fixed cost gains
            long = [a.replace(f"scenario.duration={SIM_S}", f"scenario.duration={LONG_S}")
                    for a in cmd]
            t_long = best_of(lambda c=long: subprocess.run(c, check=True, capture_output=True))
            print(
                f"  {floor:8s} 2 h: wall {t_long:.3f} s = {LONG_S / t_long:6.0f}x real time "
                f"(target 1000x: {'met' if LONG_S / t_long >= 1000 else 'not met'}) | "
                f"200 s run {SIM_S / t:5.0f}x | ratio {(LONG_S / t_long) / (SIM_S / t):5.1f}x"
            )
    t_help = best_of(
        lambda: subprocess.run([sys.executable, "-m", "flatfloor.cli", "--help"],
                               check=True, capture_output=True),
        5,
    )
    t_py = best_of(lambda: subprocess.run([sys.executable, "-c", "pass"], check=True), 5)
    print(f"flatfloor --help: {t_help:.3f} s (bare python start-up {t_py:.3f} s, "
          f"ratio {t_help / t_py:.1f}x)")


if __name__ == "__main__":
    print(machine())
    bench_kernel()
    bench_loop()
    bench_cli()
