"""Fixed-budget fuzz of the log reader: a damaged log is read or refused in one line."""

import numpy as np

from flatfloor.cli import main
from flatfloor.errors import FlatfloorError
from flatfloor.io.mcap_log import read_log


def test_fuzz_log_reader_with_a_fixed_budget(tmp_path, mutated):
    out = tmp_path / "run"
    assert main(["run", "coast", "--floor", "flat", "--quiet", "--out", str(out),
                 "--set", "scenario.duration=3"]) == 0
    good = (out / "log.mcap").read_bytes()
    assert read_log(out / "log.mcap").complete
    rng = np.random.default_rng(99)
    path = tmp_path / "fuzz.mcap"
    outcome = {"read": 0, "refused": 0}
    for _ in range(200):
        path.write_bytes(mutated(good, rng))
        try:
            read_log(path)
            outcome["read"] += 1
        except FlatfloorError as e:
            assert "\n" not in str(e) and str(e)
            outcome["refused"] += 1
    assert outcome["refused"] > 0 and sum(outcome.values()) == 200
