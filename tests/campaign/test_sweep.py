"""Campaigns end to end on a short circle: the same table on 1 and 2 local workers and on a
Dask cluster on loopback; interrupted and killed campaigns resume; the outputs."""

import base64
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flatfloor.analysis.metrics import METRIC_KEYS
from flatfloor.campaign import Campaign, DaskBackend, LocalBackend, run_campaign
from flatfloor.cli import main

SHORT = ["--set", "scenario.states=6", "--set", "scenario.duration=10"]
DISPERSE = ["plant.mass=normal(221.67,5)", "seed", "plant.thruster_force_scale=normal(1,0.03)",
            "floor.map=choice(flat,default)"]
RUNS = 5


def campaign(runs=RUNS):
    return Campaign.from_text("circle", runs, DISPERSE, ["e_xy_m<0.05"], seed=7,
                              overrides=["scenario.states=6", "scenario.duration=10"])


def deterministic_part(path):
    """runs.csv without its last two columns (wall_time_s, plan_time_s: this execution's)."""
    lines = Path(path).read_text().splitlines()
    assert lines[0].endswith(",wall_time_s,plan_time_s")
    return "\n".join(line.rsplit(",", 2)[0] for line in lines)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The campaign on one local worker, with figures."""
    out = tmp_path_factory.mktemp("campaign") / "one"
    report = run_campaign(campaign(), out, backend=LocalBackend(1))
    return out, report


def test_outputs(reference):
    out, report = reference
    assert sorted(report.computed) == list(range(RUNS)) and not report.interrupted
    header = (out / "runs.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["run", "seed", "plant.mass"]
    assert [f"plant.thruster_force_scale[{j}]" for j in range(8)] == header[3:11]
    assert header[11] == "floor.map" and set(METRIC_KEYS) <= set(header)
    s = json.loads((out / "summary.json").read_text())
    assert s["finished"] == RUNS and s["errors"] == 0
    assert s["criteria"] == ["e_xy_m<0.05"] and s["success_rate"] == 1.0
    for key in ("mean", "median", "p95", "worst", "worst_run"):
        assert s["metrics"]["e_xy_m"][key] is not None
    assert 0 < s["metrics"]["e_xy_m"]["mean"] < 0.05
    figs = {p.name for p in (out / "figures").iterdir()}
    assert figs == {"histograms.png", "scatter_plant.mass.png", "scatter_floor.map.png",
                    "scatter_plant.thruster_force_scale.png"}
    page = (out / "summary.html").read_text()
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(images) == 4 and all(base64.b64decode(i)[:4] == b"\x89PNG" for i in images)
    assert "http://" not in page and "https://" not in page and "<script" not in page
    # the worst run comes with a command that repeats it
    worst = s["metrics"]["e_xy_m"]["worst_run"]
    notable = {r["run"]: r for r in s["notable_runs"]}
    assert " flatfloor run circle " in notable[worst]["reproduce"]
    assert not list(out.glob(".*.tmp")) and not list((out / "figures").glob(".*.tmp"))


def test_reproduce_command_repeats_the_run(reference, tmp_path):
    out, report = reference
    s = report.summary
    run = s["metrics"]["e_xy_m"]["worst_run"]
    cmd = shlex.split(next(r["reproduce"] for r in s["notable_runs"] if r["run"] == run))
    env = dict(a.split("=", 1) for a in cmd if re.fullmatch(r"[A-Z_]+=\S*", a))
    cmd = [a for a in cmd if a not in {f"{k}={v}" for k, v in env.items()}]
    assert cmd[:3] == ["flatfloor", "run", "circle"] and cmd[-2] == "--out"
    again = tmp_path / "again"
    subprocess.run([sys.executable, "-m", "flatfloor.cli", *cmd[1:-1], str(again)],
                   env={**os.environ, **env}, check=True, capture_output=True)
    m = json.loads((again / "metrics.json").read_text())
    rec = next(r for r in report.table.records if r.index == run)
    for key in ("e_xy_m", "e_theta_deg", "max_e_xy_m", "impulse_Ns"):
        assert m[key] == rec.metrics[key], key


def test_two_workers_give_the_same_table(reference, tmp_path):
    report = run_campaign(campaign(), tmp_path / "two", backend=LocalBackend(2), figures=False)
    assert sorted(report.computed) == list(range(RUNS))
    assert deterministic_part(tmp_path / "two" / "runs.csv") == \
        deterministic_part(reference[0] / "runs.csv")


def test_dask_cluster_gives_the_same_table(reference, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        report = run_campaign(campaign(), tmp_path / "dask",
                              backend=DaskBackend(cluster.scheduler_address), figures=False)
    assert sorted(report.computed) == list(range(RUNS))
    assert deterministic_part(tmp_path / "dask" / "runs.csv") == \
        deterministic_part(reference[0] / "runs.csv")


def test_interrupted_campaign_resumes_without_recomputing(reference, tmp_path):
    out = tmp_path / "resume"
    first = run_campaign(campaign(), out, backend=LocalBackend(1), stop_after=2)
    assert first.interrupted and len(first.computed) == 2
    assert not out.exists()  # the folder appears complete, or not at all
    partial = tmp_path / "resume.partial"
    assert first.out == partial and (partial / "runs.jsonl").exists()
    assert not (partial / "runs.csv").exists() and not (partial / "summary.json").exists()
    second = run_campaign(campaign(), out, backend=LocalBackend(1), figures=False)
    assert not second.interrupted and second.from_journal == 2
    assert sorted(second.computed) == sorted(set(range(RUNS)) - set(first.computed))
    assert deterministic_part(out / "runs.csv") == deterministic_part(reference[0] / "runs.csv")
    assert not partial.exists()  # resumed and finished: the stopped sweep's folder is gone
    # complete: a third call computes nothing
    assert run_campaign(campaign(), out, backend=LocalBackend(1), figures=False).computed == []


def test_folder_of_another_campaign_is_refused(reference, tmp_path, capsys):
    out = tmp_path / "other"
    shutil.copytree(reference[0], out)
    before = (out / "runs.jsonl").read_bytes()
    args = ["sweep", "circle", "--runs", str(RUNS), "--seed", "8", *SHORT,
            *(a for d in DISPERSE for a in ("--disperse", d)), "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "holds another campaign" in err and "seed 7 → 8" in err and "--fresh" in err
    assert err.count("\n") == 1
    assert (out / "runs.jsonl").read_bytes() == before


def test_killed_sweep_resumes(tmp_path, capsys):
    """Kill the command (SIGKILL) half-way, then run the same command again."""
    out = tmp_path / "killed"
    runs = 12
    args = ["sweep", "circle", "--runs", str(runs), *SHORT, "--disperse",
            "plant.mass=uniform(215,230)", "--workers", "1", "--no-figures", "--out", str(out)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "flatfloor.cli", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = tmp_path / f".killed.building-{proc.pid}" / "runs.jsonl"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            if journal.exists() and len(journal.read_text().splitlines()) >= 4:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert not out.exists()
    lines = journal.read_text().splitlines()
    done = {json.loads(line)["index"] for line in lines[1:]}
    assert 3 <= len(done) < runs
    with open(journal, "a") as f:
        f.write('{"type": "run", "ind')  # as if killed while writing a line
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "was killed before it finished" in err  # moved to killed.partial/, resumed from it
    assert f"{len(done)} of {runs} runs done" in err
    assert f"running {runs - len(done)} runs" in err
    lines = (out / "runs.jsonl").read_text().splitlines()
    indices = [json.loads(line)["index"] for line in lines[1:]]
    assert sorted(indices) == list(range(runs))  # each run once: none recomputed
    assert len((out / "runs.csv").read_text().splitlines()) == runs + 1


def test_a_mission_sweep_without_its_file_says_so_not_that_a_draw_is_bad(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", "mission", "--runs", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs a mission file" in err[0]
    assert "--set scenario.mission_file=" in err[0] and "draw" not in err[0]
    assert not out.exists()
    # the file may come from the draws instead: each draw is checked as it is drawn
    missions = Path(__file__).resolve().parents[2] / "examples" / "missions"
    assert main(["sweep", "mission", "--runs", "1", "--out", str(out), "--no-figures",
                 "--disperse", f"scenario.mission_file=choice({missions / 'docking.yaml'})",
                 "--set", "scenario.duration=3"]) == 0
