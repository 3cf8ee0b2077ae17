"""Property tests over the whole command line (hypothesis): whatever the config values —
rates, sizes and counts, unicode, path lengths — ``flatfloor run`` either writes a complete
folder (exit 0) or refuses with one line and creates nothing (exit 2); never a traceback,
never a half-written folder. Each example is a short coast, so the suite stays bounded."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flatfloor.cli import main
from flatfloor.io.folder import MARKER

RATES = ["sensors.rate", "controller.rate", "sensors.imu.rate"]
SIZES = ["planner.knots", "scenario.laps", "scenario.states", "scenario.duration", "sim.dt",
         "sensors.latency", "floor.size", "floor.height_range", "plant.mass", "seed"]
TEXT = ["floor.map", "controller.type", "observer.type", "sensors.imu.enabled"]

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=1e-12, max_value=1e12),
    st.integers(-10, 10**7),
    st.integers(10**18, 10**30),
    st.sampled_from([0, 1, 3, 7, 10, 20, 100, 120, 333, 1000, 2000, 1e308, 1e-10, 1e300]),
)
unicode = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\0"),
                  max_size=40)
paths = st.builds(lambda parts: "/".join(parts),
                  st.lists(st.text("abcé_-.", min_size=1, max_size=300), min_size=1,
                           max_size=3))


def yaml_of(v: object) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return ".nan"
        if math.isinf(v):
            return ".inf" if v > 0 else "-.inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


overrides = st.lists(st.one_of(
    st.tuples(st.sampled_from(RATES), numbers),
    st.tuples(st.sampled_from(SIZES), numbers),
    st.tuples(st.sampled_from(TEXT), st.one_of(unicode, paths)),
), min_size=1, max_size=3)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(sets=overrides, out_name=st.one_of(st.just("o"), paths))
def test_any_config_runs_whole_or_is_refused_with_one_line(tmp_path_factory, capsys, sets,
                                                           out_name):
    base = tmp_path_factory.mktemp("cli")
    out = base / out_name
    args = ["run", "coast", "--quiet", "--set", "scenario.duration=0.3", "--seed", "1"]
    for key, value in sets:
        args += ["--set", f"{key}={yaml_of(value)}"]
    status = main([*args, "--out", str(out)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if status == 0:
        for name in ("metrics.json", "timeseries.csv", "events.json", "log.mcap",
                     "report.html", MARKER):
            assert (out / name).is_file(), name
    else:
        assert status == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("flatfloor: error: "), err
        created = [p for p in base.rglob("*")]
        assert created == [], created  # nothing created, not even a lock or a partial
    # no lock and no building folder left behind (the output may be base itself: "--out .")
    left = [p for p in base.parent.rglob(".?*.lock") if p.name != ".lock"]  # pytest's own
    left += [p for p in base.parent.rglob(".*") if ".building-" in p.name]
    assert left == [], left
