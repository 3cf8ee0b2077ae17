"""Users' own missions: ``flatfloor run mission FILE.yaml`` and ``flatfloor run track
--trajectory FILE`` (a plan JSON or a CSV), their files' checks, and the examples in
``examples/missions/`` tracked within 1 cm on the default map."""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flatfloor.cli import main
from flatfloor.config import load_config
from flatfloor.control.trajectory import Trajectory
from flatfloor.errors import ConfigError
from flatfloor.io.outputs import read_timeseries
from flatfloor.running.description import describe
from flatfloor.running.planning import plan_mission
from flatfloor.scenarios.mission import mission_from_data, read_mission
from flatfloor.scenarios.track import read_trajectory

EXAMPLES = Path(__file__).parents[2] / "examples" / "missions"


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def refused(capsys: pytest.CaptureFixture[str], tmp_path: Path, argv: list[str]) -> str:
    """Run the CLI expecting a bad input: exit 2, one line on stderr, nothing created."""
    before = sorted(tmp_path.rglob("*"))
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flatfloor: error: "), err
    assert sorted(tmp_path.rglob("*")) == before  # no output folder, no partial one
    return err.removeprefix("flatfloor: error: ").strip()


GOOD = """\
waypoints:
  - {t: 0, pose: [0.0, 1.5, 0.0]}
  - {t: 12, pose: [0.3, 1.5, 0.0]}
  - {t: 20, pose: [0.3, 1.5], theta_deg: 90}
"""


@pytest.mark.parametrize("text, message", [
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5, 0.0]}
       - {t: 12, pose: [0.6, 1.5, 0.0]}
     """, "mission.yaml: waypoints.2.t: must be after waypoints.1.t (12 s)"),
    ("""\
     waypoints:
       - {t: 1, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5, 0.0]}
     """, "mission.yaml: waypoints.0.t: must be 0"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [3.0, 1.5, 0.0]}
     """, "mission.yaml: waypoints.1.pose: (3, 1.5) m is off the floor"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5, 0.0], theta_deg: 10}
     """, "mission.yaml: waypoints.1: the heading is given twice (theta_deg and pose)"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5], theta: 0.1, theta_deg: 10}
     """, "mission.yaml: waypoints.1: the heading is given twice (theta and theta_deg)"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5]}
     """, "mission.yaml: waypoints.1.pose: no heading"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12}
     """, "mission.yaml: waypoints.1.pose: missing"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5, 0.0], speed: 1}
     """, "mission.yaml: waypoints.1.speed: unknown key"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: ten, pose: [0.3, 1.5, 0.0]}
     """, "mission.yaml: waypoints.1.t: expected a number, got 'ten'"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5, 0.0], velocity: [0.01, 0.0]}
     """, "mission.yaml: waypoints.1.velocity: expected [vx, vy, omega]"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5, 0.0], velocity: [5.0, 0.0, 0.0]}
     """, "mission.yaml: waypoints.1: from waypoints.0: target velocity ẋ = 5 m/s exceeds"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 1, pose: [1.5, 1.5, 0.0]}
     """, "mission.yaml: waypoints.1: from waypoints.0: the x change 1.5 m cannot be covered "
         "in 1 s"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5, 0.0], velocity: [0.01, 0.0, 0.0]}
     hold: 5
     """, "mission.yaml: hold: the last waypoint (waypoints.1) must be at rest"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 12, pose: [0.3, 1.5, 0.0]}
     hold: -1
     """, "mission.yaml: hold: must be at least 0 s"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
     """, "mission.yaml: waypoints: expected at least 2 waypoints, got 1"),
    ("""\
     waypoint:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
     """, "mission.yaml: waypoint: unknown key (have waypoints, hold, description)"),
    ("""\
     waypoints:
       - {t: 0, pose: [0.0, 1.5, 0.0]}
       - {t: 0, t: 1, pose: [0.0, 1.5, 0.0]}
     """, "mission.yaml line 3: duplicate key 't'"),
])
def test_a_bad_mission_file_is_one_line_naming_the_waypoint_and_key(
        tmp_path, capsys, monkeypatch, text, message):
    monkeypatch.chdir(tmp_path)  # also: no default out/ folder appears
    write(tmp_path / "mission.yaml", text)
    err = refused(capsys, tmp_path, ["run", "mission", "mission.yaml", "--quiet"])
    assert err.startswith(message), err


def test_the_mission_and_track_scenarios_need_their_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "m.yaml", GOOD)
    assert "needs a mission file" in refused(capsys, tmp_path, ["run", "mission"])
    assert "needs a trajectory file" in refused(capsys, tmp_path, ["run", "track"])
    assert refused(capsys, tmp_path, ["run", "circle", "m.yaml"]).startswith(
        "FILE.yaml: only flatfloor run mission takes it, not circle")
    assert refused(capsys, tmp_path, ["run", "mission", "m.yaml", "--trajectory", "m.yaml"]
                   ).startswith("--trajectory: only flatfloor run track takes it")
    assert refused(capsys, tmp_path, ["run", "mission", "absent.yaml"]).startswith(
        "absent.yaml: cannot read mission")
    assert refused(capsys, tmp_path, ["run", "track", "--trajectory", "m.yaml"]).startswith(
        "scenario.trajectory_file: 'm.yaml': expected a .json plan")


def test_theta_and_theta_deg_give_the_same_mission():
    cfg = load_config()
    rad = mission_from_data({"waypoints": [
        {"t": 0, "pose": [0.0, 1.5, 0.0]},
        {"t": 10, "pose": [0.2, 1.5, math.pi / 3]},
        {"t": 20, "pose": [0.2, 1.5], "theta": -math.pi / 4}]}, cfg, "m")
    deg = mission_from_data({"waypoints": [
        {"t": 0, "pose": [0.0, 1.5], "theta_deg": 0},
        {"t": 10, "pose": [0.2, 1.5], "theta_deg": 60},
        {"t": 20, "pose": [0.2, 1.5], "theta_deg": -45}]}, cfg, "m")
    np.testing.assert_allclose(deg.states, rad.states, rtol=0, atol=1e-15)
    assert rad.states[1, 2] == pytest.approx(math.pi / 3)
    assert rad.segment_durations == deg.segment_durations == [10.0, 10.0]


def test_velocity_defaults_to_rest_and_the_wheel_is_at_rest():
    m = mission_from_data({"waypoints": [
        {"t": 0, "pose": [0.0, 1.5, 0.0]},
        {"t": 10, "pose": [0.2, 1.5, 0.0], "velocity": [0.02, -0.01, 0.05]},
        {"t": 20, "pose": [0.4, 1.5, 0.0]}]}, load_config(), "m")
    assert m.states.shape == (3, 7)
    np.testing.assert_array_equal(m.states[:, 3:6], [[0, 0, 0], [0.02, -0.01, 0.05], [0, 0, 0]])
    np.testing.assert_array_equal(m.states[:, 6], 0.0)
    assert m.hold_s == 0.0 and not m.closed


def test_the_plan_passes_every_waypoint_at_its_time_and_holds(tmp_path):
    path = write(tmp_path / "m.yaml", GOOD + "hold: 4\n")
    cfg = load_config(overrides=[f"scenario.mission_file={json.dumps(str(path))}"])
    desc = describe("mission", cfg)
    assert desc.duration_s == desc.metrics_span_s == 24.0
    traj, _ = plan_mission(desc)
    m = read_mission(path, cfg)
    assert m.hold_s == 4.0 and traj.tf == pytest.approx(24.0)
    for t, s in zip((0.0, 12.0, 20.0), m.states, strict=True):
        np.testing.assert_allclose(traj.state(t), s, atol=1e-9)
    # the hold: at rest at the last pose
    np.testing.assert_allclose(traj.state(np.array([21.0, 24.0])), [m.states[-1]] * 2,
                               atol=1e-9)
    assert m.states[-1, 2] == pytest.approx(math.pi / 2)


def ref_states(out: Path) -> tuple[np.ndarray, np.ndarray]:
    ts = read_timeseries(out / "timeseries.csv")
    return ts["t"], np.column_stack([ts[k] for k in ("ref_x", "ref_y", "ref_theta")])


def test_a_flatfloor_plan_json_is_followed_as_it_is(tmp_path, capsys):
    plan = tmp_path / "plan.json"
    assert main(["plan", "--from", "0,1.5,0,0,0,0,0", "--to", "0.4,1.7,0.5,0,0,0,0",
                 "--duration", "15", "--out", str(plan)]) == 0
    out = tmp_path / "run"
    assert main(["run", "track", "--trajectory", str(plan), "--out", str(out),
                 "--quiet"]) == 0
    traj = Trajectory.from_json(json.loads(plan.read_text()))
    t, ref = ref_states(out)
    assert t[-1] == pytest.approx(15.0)
    np.testing.assert_allclose(ref, traj.state(t)[:, 0:3], atol=1e-6)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["e_xy_m"] < 0.01 and metrics["duration_s"] == pytest.approx(15.0)
    # the same file and seed: the same run, bit for bit
    again = tmp_path / "again"
    assert main(["run", "track", "--trajectory", str(plan), "--out", str(again),
                 "--quiet"]) == 0
    assert (again / "timeseries.csv").read_bytes() == (out / "timeseries.csv").read_bytes()
    # a plan made for another platform is refused, naming the key
    other = tmp_path / "heavy.json"
    assert main(["plan", "--from", "0,1.5,0,0,0,0,0", "--to", "0.4,1.7,0.5,0,0,0,0",
                 "--duration", "15", "--out", str(other), "--set", "platform.mass=250"]) == 0
    capsys.readouterr()
    err = refused(capsys, tmp_path, ["run", "track", "--trajectory", str(other), "--out",
                                     str(tmp_path / "no")])
    assert "heavy.json: dx." in err and "another platform" in err


def test_a_plan_json_with_bad_knots_is_refused(tmp_path, capsys):
    cfg = load_config()
    plan = tmp_path / "plan.json"
    assert main(["plan", "--from", "0,1.5,0,0,0,0,0", "--to", "0.2,1.5,0,0,0,0,0",
                 "--duration", "10", "--out", str(plan)]) == 0
    data = json.loads(plan.read_text())
    assert read_trajectory(plan, cfg).trajectory is not None
    cases = {
        "u": ("u.3.2: thruster 1's force", lambda d: d["u"][3].__setitem__(2, 100.0)),
        "x": ("x.4: (9, 1.5) m is off the floor", lambda d: d["x"][4].__setitem__(0, 9.0)),
        "t": ("t.2: must be after t.1", lambda d: d["t"].__setitem__(2, d["t"][1])),
        "shape": ("x: expected 41 × 7 numbers", lambda d: d["x"].pop()),
    }
    for what, (message, spoil) in cases.items():
        bad = json.loads(plan.read_text())
        spoil(bad)
        bad.pop("dx")  # so the check of the knots, not of dx, speaks
        path = tmp_path / f"{what}.json"
        path.write_text(json.dumps(bad))
        with pytest.raises(ConfigError) as e:
            read_trajectory(path, cfg)
        assert str(e.value).startswith(f"{path}: {message}"), str(e.value)
    # without dx the dynamics give it: the same trajectory
    data.pop("dx")
    path = tmp_path / "nodx.json"
    path.write_text(json.dumps(data))
    traj = read_trajectory(path, cfg).trajectory
    assert traj is not None
    np.testing.assert_allclose(traj.dx, read_trajectory(plan, cfg).trajectory.dx, atol=1e-12)


def test_a_csv_of_poses_is_planned_through(tmp_path):
    csv = write(tmp_path / "poses.csv", """\
        t,x,y,theta
        100,0.0,1.5,0.0
        110,0.15,1.55,0.2
        118,0.3,1.65,0.5
        130,0.4,1.7,0.5
        """)
    cfg = load_config()
    m = read_trajectory(csv, cfg)
    assert m.trajectory is None and m.segment_durations == [10.0, 8.0, 12.0]
    poses = np.array([[0.0, 1.5, 0.0], [0.15, 1.55, 0.2], [0.3, 1.65, 0.5], [0.4, 1.7, 0.5]])
    np.testing.assert_array_equal(m.states[:, 0:3], poses)
    # the velocities: the poses' derivative at the inner rows, at rest at the ends
    grad = np.gradient(poses, [0.0, 10.0, 18.0, 30.0], axis=0)
    np.testing.assert_allclose(m.states[1:3, 3:6], grad[1:3], rtol=1e-12)
    np.testing.assert_array_equal(m.states[[0, -1], 3:6], 0.0)
    out = tmp_path / "run"
    assert main(["run", "track", "--trajectory", str(csv), "--out", str(out), "--quiet"]) == 0
    t, ref = ref_states(out)
    assert t[-1] == pytest.approx(30.0)
    for k, row_t in enumerate((0.0, 10.0, 18.0, 30.0)):
        i = int(np.argmin(np.abs(t - row_t)))
        np.testing.assert_allclose(ref[i], poses[k], atol=1e-6)
    assert json.loads((out / "metrics.json").read_text())["e_xy_m"] < 0.01


def test_a_csv_with_velocities_keeps_them(tmp_path):
    csv = write(tmp_path / "v.csv", """\
        omega,t,x,y,theta,vx,vy
        0,0,0.0,1.5,0.0,0,0
        0.01,10,0.2,1.5,0.1,0.02,0.0
        0,20,0.4,1.5,0.1,0,0
        """)
    m = read_trajectory(csv, load_config())
    np.testing.assert_array_equal(m.states[1], [0.2, 1.5, 0.1, 0.02, 0.0, 0.01, 0.0])


@pytest.mark.parametrize("text, message", [
    ("t,x,y\n0,0,1.5\n1,0,1.5\n", "line 1: the header 't,x,y' must name the columns"),
    ("t,x,y,theta\n0,0,1.5,0\n10,0.1,1.5,abc\n", "line 3 (theta): 'abc' is not a number"),
    ("t,x,y,theta\n0,0,1.5,0\n10,0.1,1.5\n", "line 3: 3 values for the 4 columns"),
    ("t,x,y,theta\n0,0,1.5,0\n10,0.1,1.5,0\n10,0.2,1.5,0\n",
     "line 4 (t): must be after line 3 (t) (10 s)"),
    ("t,x,y,theta\n0,0,1.5,0\n10,0.1,8.5,0\n", "line 3 (pose): (0.1, 8.5) m is off the floor"),
    ("t,x,y,theta\n0,0,1.5,0\n", "expected at least 2 rows of poses, got 1"),
])
def test_a_bad_csv_is_one_line_naming_the_line(tmp_path, capsys, text, message):
    csv = tmp_path / "bad.csv"
    csv.write_text(text)
    err = refused(capsys, tmp_path, ["run", "track", "--trajectory", str(csv), "--out",
                                     str(tmp_path / "out")])
    assert err.startswith(f"{csv}: {message}"), err


@pytest.mark.parametrize("name", ["square", "figure_eight", "docking"])
def test_the_example_missions_are_tracked_within_a_centimetre(tmp_path, name):
    out = tmp_path / name
    assert main(["run", "mission", str(EXAMPLES / f"{name}.yaml"), "--floor", "default",
                 "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    print(f"{name}: e_xy_m {metrics['e_xy_m']:.5f}, e_xy_paper_m {metrics['e_xy_paper_m']:.5f}"
          f", max_e_xy_m {metrics['max_e_xy_m']:.5f}, e_theta_deg {metrics['e_theta_deg']:.3f}")
    assert metrics["e_xy_m"] < 0.01 and metrics["e_xy_paper_m"] < 0.01
    # the run flew the whole mission: its planned length, hold included
    m = read_mission(EXAMPLES / f"{name}.yaml", load_config())
    assert metrics["duration_s"] == pytest.approx(m.planned_duration)
