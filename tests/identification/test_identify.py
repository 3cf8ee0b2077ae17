"""System identification end to end: a sysid run of a plant whose errors are known, then
``flatfloor identify`` on its log — the estimates against the truth, their σ, what a log does
not excite, the outputs and bad input."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from flatfloor.cli import main
from flatfloor.config import load_config
from flatfloor.identification.data import load_recording
from flatfloor.identification.estimate import Problem, Setup, fit, physical

PLANT = {
    "mass": 228.0, "inertia": 12.9, "com_offset": [0.015, -0.01],
    "thruster_force_scale": [0.95, 1.04, 0.98, 1.06, 0.96, 1.02, 1.05, 0.97],
    "thruster_angle_error_deg": [1.5, -1.0, 2.0, -2.0, 1.0, -1.5, 2.5, -1.0],
    "valve_delay": [0.02, 0.012], "wheel_motor_time_constant": 0.04,
    "wheel_friction_viscous": 0.0005, "wheel_friction_coulomb": 0.01,
}
# a precise motion capture and encoder: the noise floor the estimates must reach
SENSORS = {"sigma_position": 0.0005, "sigma_angle_deg": 0.05, "sigma_wheel": 0.01,
           "rate": 20.0}


def _fly_sysid(root: Path, floor_map: str) -> tuple[Path, Path]:
    """A 120 s sysid run of :data:`PLANT` with :data:`SENSORS` on the floor ``floor_map``
    into ``root``: (its log, its config file)."""
    cfg = root / "plant.yaml"
    cfg.write_text(yaml.safe_dump({"plant": PLANT, "sensors": SENSORS, "floor": {
        "map": floor_map}, "controller": {"replan_horizon": 0}}))
    proc = subprocess.run([sys.executable, "-m", "flatfloor.cli", "run", "sysid", "--config",
                           str(cfg), "--set", "scenario.duration=120", "--quiet", "--out",
                           str(root / "run")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return root / "run" / "log.mcap", cfg


@pytest.fixture(scope="module")
def sysid_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _fly_sysid(tmp_path_factory.mktemp("sysid"), "flat")[0]


def _truth() -> dict[str, float]:
    cfg = load_config([], [])
    out = {"mass": PLANT["mass"], "inertia": PLANT["inertia"],
           "com_offset_x": PLANT["com_offset"][0], "com_offset_y": PLANT["com_offset"][1],
           "valve_delay_open": 0.02, "valve_delay_close": 0.012,
           "wheel_motor_time_constant": 0.04, "wheel_inertia": cfg.platform.wheel_inertia,
           "wheel_friction_viscous": 0.0005, "wheel_friction_coulomb": 0.01}
    for i, (_, d, f) in enumerate(cfg.platform.thruster_specs()):
        out[f"thruster{i}_force"] = f * PLANT["thruster_force_scale"][i]
        out[f"thruster{i}_angle"] = math.atan2(d[1], d[0]) + math.radians(
            PLANT["thruster_angle_error_deg"][i])
    return out


# how close each must come on this log (its σ is checked separately)
TOLERANCE = {"mass": 0.01, "inertia": 0.01, "com_offset": 1.5e-3, "force": 0.02,
             "angle": math.radians(0.5), "delay": 3e-3, "lag": 2e-3, "wheel_inertia": 0.002}


@pytest.fixture(scope="module")
def identified(sysid_log: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``flatfloor identify`` of the run's own log (no floor model): its output folder."""
    out = tmp_path_factory.mktemp("identified") / "id"
    assert main(["identify", str(sysid_log), "--no-floor", "--out", str(out), "--quiet"]) == 0
    return out


def test_a_known_plant_is_identified_to_the_noise_floor(identified: Path) -> None:
    data = json.loads((identified / "identification.json").read_text())
    p = data["parameters"]
    _assert_to_the_noise_floor(data)
    # identified.yaml is a config the run takes: both sections, the identified values
    cfg = load_config([str(identified / "identified.yaml")], [])
    assert cfg.platform.mass == pytest.approx(p["mass"]["value"])
    assert cfg.platform.com_offset == pytest.approx(
        (p["com_offset_x"]["value"], p["com_offset_y"]["value"]))
    assert cfg.plant.valve_delay == pytest.approx(
        (p["valve_delay_open"]["value"], p["valve_delay_close"]["value"]))
    assert [t.force for t in cfg.platform.thrusters] == pytest.approx(
        [p[f"thruster{i}_force"]["value"] for i in range(8)])
    assert (identified / "fits.png").stat().st_size > 10_000
    assert data["floor"] is None and data["not_excited"] == []


def _assert_to_the_noise_floor(data: dict[str, Any]) -> None:
    """Every estimate of ``identification.json`` within :data:`TOLERANCE` of the truth,
    their σ of the errors' size, the residuals the sensors' noise."""
    p = data["parameters"]
    z = []
    for key, truth in _truth().items():
        e = p[key]
        assert e["value"] is not None, f"{key} flagged: {e.get('note')}"
        err = e["value"] - truth
        if key.endswith("_angle"):
            err = math.remainder(err, math.tau)
            tol = TOLERANCE["angle"]
        elif key.endswith("_force"):
            tol = TOLERANCE["force"] * truth
        elif key in ("mass", "inertia"):
            tol = TOLERANCE[key] * truth
        elif key.startswith("com_offset"):
            tol = TOLERANCE["com_offset"]
        elif key.startswith("valve_delay"):
            tol = TOLERANCE["delay"]
        elif key == "wheel_motor_time_constant":
            tol = TOLERANCE["lag"]
        elif key == "wheel_inertia":
            tol = TOLERANCE["wheel_inertia"] * truth
        else:
            tol = 0.2 * truth  # the wheel's friction
        assert abs(err) < tol, f"{key}: {e['value']} against {truth}"
        z.append(abs(err) / e["sigma"])
    # the σ are honest: the errors are of their size
    assert np.mean(np.array(z) <= 3) >= 0.9, sorted(z)
    # the residuals are the sensors' noise
    assert data["residual_rms"]["x"] == pytest.approx(SENSORS["sigma_position"], rel=0.25)
    assert data["residual_rms"]["theta"] == pytest.approx(
        math.radians(SENSORS["sigma_angle_deg"]), rel=0.25)
    assert data["residual_rms"]["wheel"] == pytest.approx(SENSORS["sigma_wheel"], rel=0.25)


@pytest.fixture(scope="module")
def paper_floor_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The same plant and sensors flown on the paper's floor: (its log, its config file)."""
    return _fly_sysid(tmp_path_factory.mktemp("sysid_floor"), "default")


def test_a_known_floor_is_taken_off_the_motion(paper_floor_log: tuple[Path, Path],
                                               tmp_path: Path) -> None:
    log, cfg = paper_floor_log
    out = tmp_path / "known"
    assert main(["identify", str(log), "--known-floor", str(cfg), "--out", str(out),
                 "--quiet"]) == 0
    data = json.loads((out / "identification.json").read_text())
    # the platform comes out as on a level floor, and no floor is learnt
    _assert_to_the_noise_floor(data)
    assert data["floor"] is None and data["known_floor"]["floor"]["map"] == "default"
    assert data["known_floor"]["file"] == str(cfg)
    assert not (out / "floor_height.png").exists()
    # without it, at the same nonlinear parameters and weights, the floor's push is left in
    # the residuals: far above the motion capture's noise
    rec = load_recording(log)
    sigmas = data["noise_sigma"]
    nl = [data["parameters"][k]["value"] for k in
          ("valve_delay_open", "valve_delay_close", "droop", "wheel_motor_time_constant")]
    level = Problem([rec], Setup.from_config(rec.config), None).solve_linear(
        np.array(nl), sigmas)
    rows = level["slices"][0]  # the x channel
    rms_x = float(np.sqrt(np.mean(level["resid"][rows] ** 2)) * sigmas["x"])
    assert rms_x > 3 * SENSORS["sigma_position"], rms_x


def test_a_missing_known_floor_is_a_one_line_error(sysid_log: Path, tmp_path: Path,
                                                   capsys: Any) -> None:
    status = main(["identify", str(sysid_log), "--known-floor", str(tmp_path / "no.yaml"),
                   "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and "no.yaml" in err, err
    assert not (tmp_path / "o").exists()


def test_what_a_log_does_not_excite_is_flagged_not_guessed(sysid_log: Path) -> None:
    """Without the wheel encoder the wheel's inertia and friction are not seen; with one
    thruster never commanded, that thruster's force and direction are not either."""
    rec = load_recording(sysid_log)
    no_wheel = dataclasses.replace(rec, enc_t=rec.enc_t[:0], enc_w=rec.enc_w[:0])
    on = rec.cmd_on.copy()
    on[:, 5] = False
    no_wheel = dataclasses.replace(no_wheel, cmd_on=on)
    # one pass: what is excited does not depend on the channels' weights being converged
    est = physical(fit(Problem([no_wheel], Setup.from_config(rec.config), None), iterations=1))
    for key in ("wheel_inertia", "wheel_friction_viscous", "wheel_friction_coulomb",
                "thruster5_force", "thruster5_angle"):
        assert est[key].value is None and est[key].sigma is None, key
        assert "not excited" in est[key].note
    assert est["mass"].value is not None and est["inertia"].value is not None


def test_floor_of_a_level_plant_is_learnt_level(sysid_log: Path, tmp_path: Path,
                                                capsys: Any) -> None:
    out = tmp_path / "floor"
    assert main(["identify", str(sysid_log), "--out", str(out), "--quiet"]) == 0
    data = json.loads((out / "identification.json").read_text())
    fl = data["floor"]
    assert fl is not None and (out / "floor_height.png").is_file()
    assert (out / "floor_confidence.png").is_file()
    # the flat floor: the learnt height stays within a fraction of a millimetre
    assert fl["height_max_m"] - fl["height_min_m"] < 2e-3


@pytest.mark.parametrize("make, fragment", [
    (lambda d: d / "missing.mcap", "no such file"),
    (lambda d: d, "a folder, not an MCAP log"),
])
def test_bad_logs_are_one_line_errors(tmp_path: Path, capsys: Any, make: Any,
                                      fragment: str) -> None:
    status = main(["identify", str(make(tmp_path)), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and fragment in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("value", ["1", "nan", "5000"])
def test_a_bad_window_is_a_one_line_error(sysid_log: Path, tmp_path: Path, capsys: Any,
                                         value: str) -> None:
    status = main(["identify", str(sysid_log), "--window", value, "--out",
                   str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and "--window" in err, err
    assert not (tmp_path / "o").exists()


def test_longer_windows_on_a_level_floor_narrow_the_thrusters_sigma(
        sysid_log: Path, identified: Path, tmp_path: Path) -> None:
    """A whole 120 s log as one stretch of unknown start uses each pulse's effect on the
    rest of it: every thruster's force and direction comes with a smaller σ than with the
    default windows, and stays within the bounds the default meets."""
    out = tmp_path / "long"
    assert main(["identify", str(sysid_log), "--no-floor", "--window", "200", "--out",
                 str(out), "--quiet"]) == 0
    short = json.loads((identified / "identification.json").read_text())
    long = json.loads((out / "identification.json").read_text())
    assert long["window_s"] == 200 and short["window_s"] < 200
    truth = _truth()
    for i in range(8):
        for what in ("force", "angle"):
            k = f"thruster{i}_{what}"
            assert long["parameters"][k]["sigma"] < 0.9 * short["parameters"][k]["sigma"], k
            err = long["parameters"][k]["value"] - truth[k]
            if what == "angle":
                assert abs(math.remainder(err, math.tau)) <= TOLERANCE["angle"], k
            else:
                assert abs(err) <= TOLERANCE["force"] * truth[k], k


def test_a_log_without_commands_is_refused(tmp_path: Path, capsys: Any) -> None:
    assert main(["run", "coast", "--set", "scenario.duration=2", "--quiet", "--out",
                 str(tmp_path / "c")]) == 0
    status = main(["identify", str(tmp_path / "c" / "log.mcap"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and "no valve commands" in err and "Traceback" not in err


def test_a_platform_recording_with_only_the_four_topics(sysid_log: Path, identified: Path,
                                                        tmp_path: Path, capsys: Any) -> None:
    """A real platform's recording: /mocap/pose as a plain geometry_msgs/PoseStamped (no
    velocity), the commands and the encoder, no truth and no configuration in the log (the
    nominal platform given with --config): the same estimates as from the run's own log."""
    from flatfloor.io.mcap_log import McapLog, read_log
    from flatfloor.messages.ros import mocap_parts

    log = read_log(sysid_log)
    stripped = tmp_path / "platform.mcap"
    out = McapLog(stripped)
    for topic in ("/mocap/pose", "/cmd/thrusters", "/cmd/wheel", "/wheel/encoder"):
        td = log.topics[topic]
        for msg, t in zip(td.messages, td.log_times, strict=True):
            if topic == "/mocap/pose":
                out.write(topic, "geometry_msgs/PoseStamped", mocap_parts(msg)[0], int(t),
                          msg.stamp_ns)
            else:
                out.write_message(topic, msg, int(t))
    out.close()
    assert "/truth/state" not in read_log(stripped).topics
    assert read_log(stripped).config() is None
    nominal = tmp_path / "nominal.yaml"
    nominal.write_text("platform: {}\n")  # the built-in (ESA) platform, as the run's model
    status = main(["identify", str(stripped), "--config", str(nominal), "--no-floor",
                   "--out", str(tmp_path / "id"), "--quiet"])
    assert status == 0, capsys.readouterr().err
    got = json.loads((tmp_path / "id" / "identification.json").read_text())["parameters"]
    ref = json.loads((identified / "identification.json").read_text())["parameters"]
    for key in ("mass", "inertia", "com_offset_x", "thruster3_force", "valve_delay_open"):
        assert got[key]["value"] == pytest.approx(ref[key]["value"], rel=1e-9, abs=1e-12)
