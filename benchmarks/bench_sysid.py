"""System identification on random plants: ``flatfloor run sysid`` then ``flatfloor identify``.

Each plant's errors are drawn from the dispersions below (:data:`DISPERSIONS`, the same
magnitudes as ``configs/paper_hardware.yaml``'s model errors), on the paper's floor
(``floor.map: default`` at 0.8 mm, three pads) and the default sensors (motion capture 10 Hz,
5 mm, 0.5°; encoder 0.1 rad/s). The controller and the identification know only the nominal
``platform:``. For each plant: the error of every estimate against the truth, in per cent
and in its own σ (the fraction within ±3σ is the calibration figure), and the learnt
floor's slope field against the truth's over the traversed area (correlation).

The peer, in the same run, is the nominal model: its error against the same truths.

Run: ``.venv/bin/python benchmarks/bench_sysid.py [N_PLANTS] [WORKERS] [--floor flat]
[--window S] [--known-floor]`` (default 20 and 2: about 20 minutes on 2 cores). ``--floor
flat`` flies the same plants on a level floor: what the platform's parameters come to when no
floor is there to confound them (no floor correlation then); ``--window S`` is passed to
``flatfloor identify``; ``--known-floor`` gives ``identify`` the plant's own file as
``--known-floor`` (a floor known exactly: what a measured floor map gives; no floor is
learnt, so no correlation either).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

CLI = [sys.executable, "-m", "flatfloor.cli"]
N = 8  # thrusters of the nominal (ESA) platform

DISPERSIONS = {
    "mass": "nominal × U(0.97, 1.03)",
    "inertia": "nominal × U(0.94, 1.06)",
    "thruster_force_scale": "U(0.94, 1.06) each",
    "thruster_angle_error_deg": "U(−3, 3) each",
    "com_offset": "U(−0.025, 0.025) m each axis",
    "valve_delay": "open U(0.010, 0.030) s, close U(0.005, 0.025) s",
    "gas.droop": "U(0.0, 0.04) per extra open valve (gas supply on)",
    "wheel_motor_time_constant": "U(0.02, 0.08) s",
    "wheel_friction_viscous": "U(0, 0.001) N m s/rad",
    "wheel_friction_coulomb": "U(0, 0.02) N m",
}
NOMINAL = {"mass": 221.67, "inertia": 12.223}


def draw(seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(1000 + seed)
    return {
        "mass": float(NOMINAL["mass"] * rng.uniform(0.97, 1.03)),
        "inertia": float(NOMINAL["inertia"] * rng.uniform(0.94, 1.06)),
        "thruster_force_scale": [float(v) for v in rng.uniform(0.94, 1.06, N)],
        "thruster_angle_error_deg": [float(v) for v in rng.uniform(-3, 3, N)],
        "com_offset": [float(v) for v in rng.uniform(-0.025, 0.025, 2)],
        "valve_delay": [float(rng.uniform(0.010, 0.030)), float(rng.uniform(0.005, 0.025))],
        "gas": {"enabled": True, "droop": float(rng.uniform(0.0, 0.04))},
        "wheel_motor_time_constant": float(rng.uniform(0.02, 0.08)),
        "wheel_friction_viscous": float(rng.uniform(0, 0.001)),
        "wheel_friction_coulomb": float(rng.uniform(0, 0.02)),
    }


def truths(plant: dict[str, Any]) -> dict[str, float]:
    """The identified parameters' true values (nominal ESA geometry with the errors)."""
    from flatfloor.config import load_config

    cfg = load_config([], [])
    specs = cfg.platform.thruster_specs()
    out = {"mass": plant["mass"], "inertia": plant["inertia"],
           "com_offset_x": plant["com_offset"][0], "com_offset_y": plant["com_offset"][1],
           "valve_delay_open": plant["valve_delay"][0],
           "valve_delay_close": plant["valve_delay"][1], "droop": plant["gas"]["droop"],
           "wheel_motor_time_constant": plant["wheel_motor_time_constant"],
           "wheel_inertia": cfg.platform.wheel_inertia,
           "wheel_friction_viscous": plant["wheel_friction_viscous"],
           "wheel_friction_coulomb": plant["wheel_friction_coulomb"]}
    for i, (_, d, f) in enumerate(specs):
        out[f"thruster{i}_force"] = f * plant["thruster_force_scale"][i]
        out[f"thruster{i}_angle"] = math.atan2(d[1], d[0]) + math.radians(
            plant["thruster_angle_error_deg"][i])
    return out


PAPER_FLOOR = {"map": "default", "height_range": 0.0008, "contact": "pads"}
FLAT_FLOOR = {"map": "flat", "contact": "pads"}


def one(seed: int, root: str, floor_cfg: dict[str, Any] = PAPER_FLOOR,
        identify_args: tuple[str, ...] = (), known_floor: bool = False) -> dict[str, Any]:
    from flatfloor.config import load_config
    from flatfloor.sim.floor import load_floor

    work = Path(root) / f"plant{seed}"
    work.mkdir()
    plant = draw(seed)
    cfg_file = work / "plant.yaml"
    cfg_file.write_text(yaml.safe_dump({
        "plant": plant, "floor": floor_cfg, "seed": seed}, sort_keys=False))
    run = subprocess.run([*CLI, "run", "sysid", "--config", str(cfg_file), "--quiet", "--out",
                          str(work / "run")], capture_output=True, text=True)
    if run.returncode:
        return {"seed": seed, "error": run.stderr[-500:]}
    # the plant's own file as the known floor: its floor: is the truth's (known exactly)
    extra = [*identify_args, *(("--known-floor", str(cfg_file)) if known_floor else ())]
    ident = subprocess.run([*CLI, "identify", str(work / "run" / "log.mcap"), "--quiet",
                            "--out", str(work / "id"), *extra], capture_output=True,
                           text=True)
    if ident.returncode:
        return {"seed": seed, "error": ident.stderr[-500:]}
    data = json.loads((work / "id" / "identification.json").read_text())
    metrics = json.loads((work / "run" / "metrics.json").read_text())
    rows = {}
    for k, t in truths(plant).items():
        p = data["parameters"][k]
        if p["value"] is None:
            rows[k] = {"flagged": True}
            continue
        err = p["value"] - t
        if k.endswith("_angle"):
            err = math.remainder(err, math.tau)
        nominal = p["nominal"]
        nerr = None if nominal is None else (
            math.remainder(nominal - t, math.tau) if k.endswith("_angle") else nominal - t)
        rows[k] = {"err": err, "sigma": p["sigma"], "truth": t, "nominal_err": nerr}
    # the floor's slope field against the truth's, where the platform went
    fcfg = load_config([str(cfg_file)], []).floor
    floor = load_floor(fcfg)
    fl = data["floor"]
    corr = math.nan
    if fl is not None and floor_cfg["map"] != "flat":
        import numpy as np
        from PIL import Image

        from flatfloor.identification.data import load_recording
        from flatfloor.identification.floor import FloorBasis

        basis = FloorBasis(**fl["basis"])

        rec = load_recording(work / "run" / "log.mcap")
        xs, ys = basis.grid(fl["grid_step_m"])
        gxp, gyp = np.meshgrid(xs, ys, indexing="xy")
        height = np.asarray(Image.open(work / "id" / "floor_height.png"), dtype=float)[::-1]
        height = fl["height_min_m"] + height / 65535 * (fl["height_max_m"] - fl["height_min_m"])
        step = fl["grid_step_m"]
        sy, sx = np.gradient(height, step, step)
        # the traversed area: within 0.3 m of the track
        near = np.zeros(gxp.shape, dtype=bool)
        for x, y in rec.pose[::5, :2]:
            near |= (gxp - x) ** 2 + (gyp - y) ** 2 < 0.3**2
        mask = near
        tx, ty = floor.gradient(gxp[mask], gyp[mask])
        a = np.concatenate([sx[mask], sy[mask]])
        b = np.concatenate([np.asarray(tx), np.asarray(ty)])
        corr = float(np.corrcoef(a, b)[0, 1])
    return {"seed": seed, "rows": rows, "floor_corr": corr,
            "e_xy_m": metrics.get("e_xy_m"), "impulse_Ns": metrics.get("impulse_Ns"),
            "residual_rms": data["residual_rms"]}


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    flat = "--floor" in sys.argv and sys.argv[sys.argv.index("--floor") + 1] == "flat"
    if flat:
        args.remove("flat")
    identify_args: tuple[str, ...] = ()
    if "--window" in sys.argv:
        value = sys.argv[sys.argv.index("--window") + 1]
        args.remove(value)
        identify_args = ("--window", value)
    known_floor = "--known-floor" in sys.argv
    n = int(args[0]) if args else 20
    workers = int(args[1]) if len(args) > 1 else 2
    floor_cfg = FLAT_FLOOR if flat else PAPER_FLOOR
    with tempfile.TemporaryDirectory() as root, ProcessPoolExecutor(workers) as pool:
        results = list(pool.map(one, range(n), [root] * n, [floor_cfg] * n,
                                [identify_args] * n, [known_floor] * n))
    bad = [r for r in results if "error" in r]
    for r in bad:
        print(f"plant {r['seed']}: {r['error']}")
    good = [r for r in results if "error" not in r]
    groups = {
        "mass": ["mass"], "inertia": ["inertia"], "com_offset": ["com_offset_x", "com_offset_y"],
        "thruster force": [f"thruster{i}_force" for i in range(N)],
        "thruster direction": [f"thruster{i}_angle" for i in range(N)],
        "valve delays": ["valve_delay_open", "valve_delay_close"], "droop": ["droop"],
        "wheel motor lag": ["wheel_motor_time_constant"], "wheel inertia": ["wheel_inertia"],
        "wheel friction": ["wheel_friction_viscous", "wheel_friction_coulomb"],
    }
    known = ", the floor known (each plant's own file as --known-floor)" if known_floor else ""
    print(f"## {len(good)} random plants, one 300 s sysid log each, floor "
          f"{'level' if flat else 'the paper map (0.8 mm, pads)'}"
          f"{', identify ' + ' '.join(identify_args) if identify_args else ''}{known}\n")
    print("| parameter | worst error | median error | nominal's worst error | within ±3σ "
          "| flagged |")
    print("|---|---|---|---|---|---|")
    inside = total = 0
    for label, keys in groups.items():
        errs, nerrs, z, flagged = [], [], [], 0
        for r in good:
            for k in keys:
                row = r["rows"][k]
                if row.get("flagged"):
                    flagged += 1
                    continue
                e = row["err"]
                if label in ("mass", "inertia", "thruster force", "wheel inertia"):
                    e, ne = 100 * e / row["truth"], 100 * (row["nominal_err"] or 0) / row[
                        "truth"]
                    unit = "%"
                elif label == "thruster direction":
                    e, ne, unit = math.degrees(e), math.degrees(row["nominal_err"] or 0), "°"
                elif label in ("com_offset",):
                    e, ne, unit = 1e3 * e, 1e3 * (row["nominal_err"] or 0), " mm"
                elif label in ("valve delays", "wheel motor lag"):
                    e, ne, unit = 1e3 * e, 1e3 * row["truth"], " ms"
                else:
                    ne, unit = row["truth"], ""
                errs.append(abs(e))
                nerrs.append(abs(ne))
                z.append(abs(row["err"]) / row["sigma"] if row["sigma"] else math.inf)
        within = sum(v <= 3 for v in z)
        inside += within
        total += len(z)
        print(f"| {label} | {max(errs):.3g}{unit} | {np.median(errs):.3g}{unit} | "
              f"{max(nerrs):.3g}{unit} | {within}/{len(z)} | {flagged} |")
    corr = [r["floor_corr"] for r in good]
    print(f"\nall estimates within ±3σ: {inside}/{total} = {100 * inside / max(total, 1):.1f} %")
    if not flat and not all(math.isnan(c) for c in corr):  # a floor was learnt
        print(f"floor slope correlation over the traversed area: min {min(corr):.3f}, "
              f"median {np.median(corr):.3f}")
    print(f"sysid runs: e_xy mean {np.mean([r['e_xy_m'] for r in good]) * 100:.2f} cm, "
          f"impulse mean {np.mean([r['impulse_Ns'] for r in good]):.0f} N s")


if __name__ == "__main__":
    main()
