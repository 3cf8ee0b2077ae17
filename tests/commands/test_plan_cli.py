"""``flatfloor plan``: the JSON contract (docs/design.md §7), one-line errors with exit status 2."""

import argparse
import json
import math

import numpy as np
import pytest

from flatfloor.commands.plan import parse_state, run_plan
from flatfloor.errors import FlatfloorError

START = "0,1.5,0,0,0,0,0"
TARGET = "1,1.5,0.5,0,0,0,0"


def namespace(out, **kw) -> argparse.Namespace:
    args = {
        "from_state": START, "to_state": TARGET, "duration": 30.0, "knots": None,
        "config": [], "set": [], "out": str(out), "debug": False,
    }
    args.update(kw)
    return argparse.Namespace(**args)


def test_plan_writes_the_contract_json(tmp_path, capsys) -> None:
    out = tmp_path / "plan.json"
    assert run_plan(namespace(out)) == 0
    data = json.loads(out.read_text())
    assert {"t", "x", "u", "cost", "solve_time_s", "iterations", "status"} <= set(data)
    n = 41  # planner.knots
    assert np.array(data["t"]).shape == (n,)
    assert np.array(data["x"]).shape == (n, 7)
    assert np.array(data["u"]).shape == (n, 9)
    np.testing.assert_array_equal(data["x"][0], [0, 1.5, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(data["x"][-1], [1, 1.5, 0.5, 0, 0, 0, 0])
    assert data["t"][-1] == pytest.approx(30.0)
    assert data["status"] == "Solve_Succeeded" and data["cost"] > 0
    assert isinstance(data["iterations"], int) and data["solve_time_s"] > 0
    assert "wrote" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]  # no temporary left


def test_knots_from_the_option_and_from_the_config(tmp_path) -> None:
    out = tmp_path / "a.json"
    run_plan(namespace(out, knots=11))
    assert len(json.loads(out.read_text())["t"]) == 11
    run_plan(namespace(out, set=["planner.knots=21"]))
    assert len(json.loads(out.read_text())["t"]) == 21
    cfg = tmp_path / "c.yaml"
    cfg.write_text("planner:\n  knots: 15\n")
    run_plan(namespace(out, config=[str(cfg)]))
    assert len(json.loads(out.read_text())["t"]) == 15


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1,2,3", "--from: expected 7 comma-separated numbers"),
        ("1,2,3,4,5,6,7,8", "--from: expected 7 comma-separated numbers"),
        ("0,0,a,0,0,0,0", r"--from: value 3 \('a'\) is not a number"),
        ("0,0,nan,0,0,0,0", "--from: value 3 .* not a finite number"),
    ],
)
def test_bad_states_name_the_option(text, match) -> None:
    with pytest.raises(FlatfloorError, match=match):
        parse_state(text, "--from")


def test_parse_state() -> None:
    np.testing.assert_array_equal(parse_state(" 1, -2.5,0,0,0,1e-3,0", "--to"),
                                  [1, -2.5, 0, 0, 0, 1e-3, 0])


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"to_state": "3,0,0,0,0,0,0"}, "outside the floor area"),
        ({"duration": 0.0}, "--duration: must be a positive"),
        ({"duration": math.nan}, "--duration: must be a positive"),
        ({"knots": 2}, "--knots: must be at least 3"),
        ({"set": ["planner.knotz=3"]}, "unknown key planner.knotz"),
        ({"to_state": "1,1,1"}, "--to: expected 7"),
        ({"duration": 2.0}, "cannot be covered"),
    ],
)
def test_bad_requests_raise_one_line_and_write_nothing(tmp_path, kw, match) -> None:
    out = tmp_path / "plan.json"
    with pytest.raises(FlatfloorError, match=match) as info:
        run_plan(namespace(out, **kw))
    assert "\n" not in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_missing_output_folder_is_an_error(tmp_path) -> None:
    with pytest.raises(FlatfloorError, match="--out: folder .* does not exist"):
        run_plan(namespace(tmp_path / "nope" / "plan.json"))
    with pytest.raises(FlatfloorError, match="is a folder"):
        run_plan(namespace(tmp_path))


def test_a_failed_plan_leaves_an_existing_file_untouched(tmp_path) -> None:
    out = tmp_path / "plan.json"
    out.write_text("old")
    with pytest.raises(FlatfloorError):
        run_plan(namespace(out, to_state="9,0,0,0,0,0,0"))
    assert out.read_text() == "old"


def test_through_the_cli_main(tmp_path, capsys) -> None:
    cli = pytest.importorskip("flatfloor.cli")
    out = tmp_path / "p.json"
    argv = ["plan", "--from", START, "--to", TARGET, "--duration", "30", "--knots", "11",
            "--out", str(out)]
    assert cli.main(argv) == 0
    assert len(json.loads(out.read_text())["t"]) == 11
    capsys.readouterr()
    bad = ["plan", "--from", "0,0", "--to", TARGET, "--duration", "30", "--out",
           str(tmp_path / "q.json")]
    assert cli.main(bad) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--from" in err and "Traceback" not in err
    assert not (tmp_path / "q.json").exists()
    far = ["plan", "--from", START, "--to", "0,1.5,0,0,0,0,0.001", "--duration", "1e-3",
           "--knots", "41", "--out", str(tmp_path / "r.json")]
    assert cli.main(far) == 2
    assert "finer than the solver" in capsys.readouterr().err
