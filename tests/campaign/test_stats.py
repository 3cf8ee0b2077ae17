"""Statistics, the per-run table and the journal on synthetic runs (no simulation)."""

import csv
import io
import json

import numpy as np
import pytest

from flatfloor.analysis.metrics import METRIC_KEYS
from flatfloor.campaign import CampaignError, CampaignTable, Journal, RunRecord, summarize
from flatfloor.campaign.criteria import parse_criterion
from flatfloor.campaign.stats import metric_statistics, wilson_interval


def metrics(e_xy, e_theta=1.0):
    m = {k: 0.0 for k in METRIC_KEYS}
    m.update(e_xy_m=e_xy, e_theta_deg=e_theta, duration_s=10.0, wall_time_s=0.5)
    return m


def synthetic():
    e = [0.01, 0.03, 0.02, 0.08, 0.05, 0.04, 0.07, 0.06, 0.09]
    recs = [RunRecord(i, 100 + i, {"plant.mass": 200.0 + i}, metrics(v), None)
            for i, v in enumerate(e)]
    recs.insert(4, RunRecord(9, 109, {"plant.mass": 209.0}, None, "PlanningError: no plan"))
    return e, recs


def test_statistics_on_a_synthetic_table():
    e, recs = synthetic()
    crit = [parse_criterion("e_xy_m<0.06")]
    table = CampaignTable.build(recs, ["plant.mass"], crit, runs=12)
    assert [r.index for r in table.records] == list(range(10))
    s = summarize(table, crit, runs=12)
    st = s["metrics"]["e_xy_m"]
    assert st["count"] == 9  # the failed run has no value
    assert st["mean"] == pytest.approx(np.mean(e))
    assert st["median"] == pytest.approx(0.05)
    # p95 of 9 values, linear between order statistics: 0.08 + 0.6 · (0.09 − 0.08)
    assert st["p95"] == pytest.approx(0.086)
    assert st["worst"] == 0.09 and st["worst_run"] == 8 and st["best"] == 0.01
    assert st["std"] == pytest.approx(np.std(e))
    # success: e_xy < 0.06 → 0.01 0.03 0.02 0.05 0.04 = 5 of 10 finished (the error fails)
    assert s["finished"] == 10 and s["errors"] == 1 and s["missing"] == 2
    assert s["successes"] == 5 and s["success_rate"] == 0.5
    lo, hi = s["success_rate_ci95"]
    assert lo < 0.5 < hi
    assert s["criterion_pass_rate"]["e_xy_m<0.06"] == 0.5


def test_wilson_interval():
    lo, hi = wilson_interval(8, 10)
    assert (lo, hi) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(10, 10)[1] == 1.0


def test_statistics_of_nothing():
    assert metric_statistics([None, float("nan")])["count"] == 0


def test_runs_csv_layout():
    _, recs = synthetic()
    table = CampaignTable.build(recs, ["plant.mass"], [parse_criterion("e_xy_m<0.06")])
    rows = list(csv.reader(io.StringIO(table.to_csv())))
    header = rows[0]
    assert header[:3] == ["run", "seed", "plant.mass"]
    assert header[-5:] == ["duration_s", "success", "error", "wall_time_s", "plan_time_s"]
    assert set(METRIC_KEYS) <= set(header)
    row9 = rows[-1]  # in run order
    assert row9[0] == "9" and row9[header.index("error")] == "PlanningError: no plan"
    assert row9[header.index("e_xy_m")] == "" and row9[header.index("success")] == "false"
    assert rows[1][header.index("e_xy_m")] == "0.01"


def test_journal_drops_a_line_cut_short_and_refuses_another_campaign(tmp_path):
    header = {"type": "campaign", "fingerprint": "abc", "scenario": "circle", "seed": 0,
              "dispersions": ["plant.mass=normal(221.67, 5.0)"]}
    with Journal.open(tmp_path, header) as j:
        j.append(RunRecord(0, 1, {"plant.mass": 220.0}, metrics(0.01), None))
        j.append(RunRecord(1, 2, {"plant.mass": 221.0}, metrics(0.02), None))
    path = tmp_path / "runs.jsonl"
    with open(path, "a") as f:
        f.write('{"type": "run", "index": 2, "seed"')  # killed while writing
    with Journal.open(tmp_path, header) as j:
        assert sorted(j.records) == [0, 1]
        j.append(RunRecord(2, 3, {"plant.mass": 222.0}, metrics(0.03), None))
    lines = path.read_text().splitlines()
    assert len(lines) == 4 and all(json.loads(line) for line in lines)
    # another campaign in the same folder: a one-line refusal, unless fresh
    other = {**header, "fingerprint": "def", "seed": 5}
    with pytest.raises(CampaignError, match=r"holds another campaign .* seed 0 → 5"):
        Journal.open(tmp_path, other)
    with Journal.open(tmp_path, other, fresh=True) as j:
        assert j.records == {}
    assert json.loads(path.read_text().splitlines()[0])["fingerprint"] == "def"


def test_journal_is_locked_while_a_sweep_writes(tmp_path):
    header = {"type": "campaign", "fingerprint": "abc"}
    with Journal.open(tmp_path, header), pytest.raises(CampaignError, match="another sweep"):
        Journal.open(tmp_path, header)


def test_not_a_journal(tmp_path):
    (tmp_path / "runs.jsonl").write_text("hello\n")
    with pytest.raises(CampaignError, match="not a flatfloor campaign journal"):
        Journal.open(tmp_path, {"type": "campaign", "fingerprint": "abc"})
