"""Dispersion expressions, success criteria and each run's draws (no simulation here)."""

import numpy as np
import pytest

from flatfloor.campaign import Campaign, CampaignError, parse_criterion, parse_dispersion, resolve
from flatfloor.campaign.dispersion import Choice, Normal, RandInt, Seed, TruncNormal, Uniform
from flatfloor.cli import main

SHORT = ("scenario.states=6", "scenario.duration=10")


@pytest.mark.parametrize(
    "text, key, index, dist",
    [
        ("plant.mass=normal(221.67,5)", "plant.mass", None, Normal(221.67, 5.0)),
        ("plant.mass = normal( 221.67 , 5 )", "plant.mass", None, Normal(221.67, 5.0)),
        ("sensors.latency=uniform(0, 0.05)", "sensors.latency", None, Uniform(0.0, 0.05)),
        ("plant.mass=truncnormal(221.67,5,210,230)", "plant.mass", None,
         TruncNormal(221.67, 5.0, 210.0, 230.0)),
        ("scenario.states=randint(6,8)", "scenario.states", None, RandInt(6, 8)),
        ("floor.map=choice(flat,default,'maps/my map.png')", "floor.map", None,
         Choice(("flat", "default", "maps/my map.png"))),
        ("plant.failed_thrusters=choice([],[0],[3, 5])", "plant.failed_thrusters", None,
         Choice(([], [0], [3, 5]))),
        ("plant.thruster_force_scale[3]=normal(1,0.1)", "plant.thruster_force_scale", 3,
         Normal(1.0, 0.1)),
        ("seed", "seed", None, Seed()),
        ("seed=seed()", "seed", None, Seed()),
        ("seed=choice(1, 2)", "seed", None, Choice((1, 2))),
    ],
)
def test_parse(text, key, index, dist):
    d = parse_dispersion(text)
    assert (d.key, d.index, d.dist) == (key, index, dist)
    # the canonical form reads back to the same dispersion
    again = parse_dispersion(str(d))
    assert (again.key, again.index, again.dist) == (key, index, dist)


BAD = [
    ("plant.mass=normal(221.67)", "normal takes 2 arguments"),
    ("plant.mass=normal(1,-2)", "negative"),
    ("plant.mass=normal(1,x)", "'x' is not a number"),
    ("plant.mass=normal(1,nan)", "'nan' is not a number"),
    ("plant.mass=normal(1,1e999)", "not a finite number"),
    ("plant.mass=normal(1,2", "missing ')'"),
    ("plant.mass=normal(1,2) + 3", "after ')'"),
    ("plant.mass=gauss(1,2)", "unknown distribution 'gauss'"),
    ("plant.mass=__import__('os')", "unknown distribution"),
    ("plant.mass=uniform(3,1)", "above high"),
    ("plant.mass=truncnormal(1,1,5,2)", "must be below"),
    ("plant.mass=choice()", "at least one value"),
    ("plant.mass", "expected KEY=EXPR"),
    ("plant.mas=normal(1,2)", "did you mean plant.mass"),
    ("plnt.mass=normal(1,2)", "unknown config section 'plnt'"),
    ("mass=normal(1,2)", "is not a config key"),
    ("plant.mass=seed", "applies to the key seed only"),
    ("plant.mass=", "expected a distribution"),
    ("floor.map=choice(flat,'oops)", "unclosed quote"),
]


@pytest.mark.parametrize("text, problem", BAD)
def test_bad_expression_is_a_one_line_error(text, problem):
    with pytest.raises(CampaignError) as e:
        parse_dispersion(text)
    msg = str(e.value)
    assert problem in msg and "\n" not in msg
    assert msg.startswith(f"--disperse {text!r}")


@pytest.mark.parametrize("text", ["plant.mass=normal(221.67)", "plant.mass=evil(1)"])
def test_bad_expression_on_the_command_line_exits_2(tmp_path, capsys, text):
    status = main(["sweep", "circle", "--runs", "3", "--disperse", text,
                   "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("flatfloor: error: --disperse") and err.count("\n") == 1
    assert "Traceback" not in err
    assert not (tmp_path / "c").exists()  # nothing written


@pytest.mark.parametrize(
    "text, problem",
    [("e_xy<0.05", "did you mean e_xy_m"), ("e_xy_m<<0.05", "not a number"),
     ("e_xy_m<abc", "not a number"), ("e_xy_m", "expected METRIC OP NUMBER")],
)
def test_bad_criterion(text, problem):
    with pytest.raises(CampaignError, match=problem):
        parse_criterion(text)


def test_criteria():
    c = parse_criterion("e_xy_m <= 0.05")
    assert c.passed({"e_xy_m": 0.05}) and not c.passed({"e_xy_m": 0.051})
    assert not c.passed({"e_xy_m": None}) and not c.passed(None)
    assert parse_criterion("wheel_saturated_s==0").passed({"wheel_saturated_s": 0.0})


def test_draws_depend_on_seed_and_run_only():
    a = resolve(Campaign.from_text("circle", 10, ["plant.mass=normal(221.67,5)", "seed"],
                                   seed=3, overrides=SHORT))
    # more runs, another dispersion before it: the same draws of plant.mass and seed
    b = resolve(Campaign.from_text("circle", 50, ["sensors.latency=uniform(0,0.1)", "seed",
                                                  "plant.mass=normal(221.67,5)"],
                                   seed=3, overrides=SHORT))
    c = resolve(Campaign.from_text("circle", 10, ["plant.mass=normal(221.67,5)", "seed"],
                                   seed=4, overrides=SHORT))
    for i in range(10):
        sa, sb, sc = a.spec(i), b.spec(i), c.spec(i)
        assert sa.values["plant.mass"] == sb.values["plant.mass"]
        assert sa.seed == sb.seed and sa.config.seed == sa.seed
        assert sa.config.plant.mass == sa.values["plant.mass"]
        assert sa.config.platform.mass == 221.67  # the controller's model stays
        assert sa.values["plant.mass"] != sc.values["plant.mass"]
        assert a.spec(i) == sa  # repeatable
    seeds = {a.spec(i).seed for i in range(10)}
    assert len(seeds) == 10


def test_no_seed_dispersion_keeps_the_base_seed():
    r = resolve(Campaign.from_text("circle", 3, ["plant.mass=uniform(200,240)"],
                                   overrides=[*SHORT, "seed=11"]))
    assert {r.spec(i).seed for i in range(3)} == {11}


def test_list_keys_elementwise_and_by_index():
    r = resolve(Campaign.from_text(
        "circle", 200,
        ["plant.thruster_force_scale=normal(1,0.03)", "plant.thruster_angle_error_deg[2]"
         "=uniform(-1,1)", "floor.map=choice(flat,default)"],
        overrides=SHORT,
    ))
    assert r.columns == [*(f"plant.thruster_force_scale[{j}]" for j in range(8)),
                         "plant.thruster_angle_error_deg[2]", "floor.map"]
    r.validate(range(200))
    specs = [r.spec(i) for i in range(200)]
    scales = np.array([s.config.plant.thruster_force_scale for s in specs])
    assert scales.shape == (200, 8)
    assert abs(scales.mean() - 1) < 0.005 and 0.025 < scales.std() < 0.035
    # the elements are independent draws
    assert abs(np.corrcoef(scales[:, 0], scales[:, 1])[0, 1]) < 0.25
    angles = np.array([s.config.plant.thruster_angle_error_deg for s in specs])
    assert np.all(angles[:, [0, 1, 3, 4, 5, 6, 7]] == 0) and np.all(np.abs(angles[:, 2]) <= 1)
    assert {s.values["floor.map"] for s in specs} == {"flat", "default"}


def test_truncnormal_stays_within_bounds():
    rng = np.random.default_rng(0)
    x = np.array(TruncNormal(0.0, 1.0, 0.5, 3.0).draw(rng, 20000))
    assert x.min() >= 0.5 and x.max() <= 3.0
    # mean of N(0,1) truncated to [0.5, 3]: (φ(a) − φ(b)) / (Φ(b) − Φ(a)) = 1.1306
    assert x.mean() == pytest.approx(1.1306, abs=0.01)


def test_floor_map_is_loaded_once_per_process():
    from flatfloor.campaign.worker import floor_for
    from flatfloor.config import FloorConfig

    assert floor_for(FloorConfig(map="default")) is floor_for(FloorConfig(map="default"))
    assert floor_for(FloorConfig(map="flat")) is not floor_for(FloorConfig(map="default"))


def test_draw_violating_the_schema_is_rejected_before_running():
    r = resolve(Campaign.from_text("circle", 20, ["plant.mass=normal(10,50)"], overrides=SHORT))
    with pytest.raises(CampaignError) as e:
        r.validate()
    msg = str(e.value)
    assert "plant.mass: Input should be greater than 0" in msg and "run " in msg
    assert "normal(10.0, 50.0)" in msg and "\n" not in msg


@pytest.mark.parametrize(
    "disperse, problem",
    [(["plant.mass=normal(1,2)", "plant.mass=uniform(1,2)"], "dispersed twice"),
     (["plant.thruster_force_scale=normal(1,0.1)", "plant.thruster_force_scale[1]=normal(1,1)"],
      "both whole and by element"),
     (["plant.thruster_force_scale[8]=normal(1,0.1)"], "no element 8"),
     (["plant.mass[0]=normal(1,0.1)"], "no list")],
)
def test_inconsistent_dispersions(disperse, problem):
    with pytest.raises(CampaignError, match=problem):
        resolve(Campaign.from_text("circle", 2, disperse, overrides=SHORT))


def test_fingerprint():
    def fp(disperse, overrides=SHORT, seed=0, runs=4, success=()):
        return resolve(Campaign.from_text("circle", runs, disperse, success, seed,
                                          overrides=overrides)).fingerprint

    base = fp(["plant.mass=normal(221.67,5)", "seed"])
    # order, spelling, run count and criteria do not matter
    assert fp(["seed", "plant.mass = normal(221.67, 5.0)"], runs=9, success=["e_xy_m<1"]) == base
    assert fp(["plant.mass=normal(221.67,6)", "seed"]) != base
    assert fp(["plant.mass=normal(221.67,5)", "seed"], seed=1) != base
    assert fp(["plant.mass=normal(221.67,5)", "seed"], overrides=[*SHORT, "sim.dt=0.0005"]) \
        != base


# ----------------------------------------------------------------------------- role types


@pytest.fixture
def pwm_file(tmp_path):
    path = tmp_path / "pwm.yaml"
    path.write_text("modulator:\n  type: pwm\n  pwm_window: 0.5\n  min_on: 0.05\n")
    return str(path)


def test_set_modulator_type_over_a_file_of_another_type(pwm_file):
    """As for ``flatfloor run``: ``--set modulator.type=pwpf`` over a file written for
    ``pwm`` drops the pwm keys, and every draw is layered as load_config layers it."""
    from flatfloor.config import PWPFConfig, load_config

    overrides = [*SHORT, "modulator.type=pwpf"]
    r = resolve(Campaign.from_text("circle", 4, ["plant.mass=normal(221.67,5)"],
                                   config_files=[pwm_file], overrides=overrides))
    assert r.base_config == load_config([pwm_file], overrides)
    assert r.base_config.modulator == PWPFConfig(min_on=0.05)
    r.validate()
    for i in range(4):
        s = r.spec(i)
        mass = s.values["plant.mass"]
        assert s.config == load_config([pwm_file], [*overrides, f"plant.mass={mass!r}"])
    # the same inputs, the same fingerprint
    again = resolve(Campaign.from_text("circle", 9, ["plant.mass=normal(221.67,5)"],
                                       config_files=[pwm_file], overrides=overrides))
    assert again.fingerprint == r.fingerprint


def test_choice_of_modulator_types(pwm_file):
    """A drawn type drops the base type's keys that it does not have, before the run's other
    draws whatever the order of the dispersions."""
    from flatfloor.config import PWMConfig, PWPFConfig, load_config

    disperse = ["modulator.min_on=uniform(0.05,0.15)", "modulator.type=choice(pwm,pwpf)"]
    r = resolve(Campaign.from_text("circle", 20, disperse, config_files=[pwm_file],
                                   overrides=SHORT))
    r.validate()
    specs = [r.spec(i) for i in range(20)]
    assert {s.values["modulator.type"] for s in specs} == {"pwm", "pwpf"}
    for s in specs:
        m = s.config.modulator
        assert m.type == s.values["modulator.type"] and m.min_on == s.values["modulator.min_on"]
        assert m == (PWMConfig(pwm_window=0.5, min_on=m.min_on) if m.type == "pwm"
                     else PWPFConfig(min_on=m.min_on))
        assert s.config == load_config([pwm_file], [
            *SHORT, f"modulator.type={m.type}", f"modulator.min_on={m.min_on!r}"])
    swapped = resolve(Campaign.from_text("circle", 20, disperse[::-1],
                                         config_files=[pwm_file], overrides=SHORT))
    assert swapped.fingerprint == r.fingerprint
    assert [swapped.spec(i).config for i in range(20)] == [s.config for s in specs]


def test_key_of_a_drawn_type():
    """A key of another type than the base config's is accepted when every type drawn has
    it (its base value is that type's default)."""
    r = resolve(Campaign.from_text(
        "circle", 5, ["modulator.pwpf_gain=uniform(10,20)", "modulator.type=choice(pwpf)"],
        overrides=SHORT))
    for i in range(5):
        m = r.spec(i).config.modulator
        assert m.type == "pwpf" and 10 <= m.pwpf_gain < 20
    with pytest.raises(CampaignError) as e:
        resolve(Campaign.from_text(
            "circle", 5, ["modulator.pwpf_gain=uniform(10,20)",
                          "modulator.type=choice(pwpf,pwm)"], overrides=SHORT))
    msg = str(e.value)
    assert "modulator.pwpf_gain is not a key of modulator type 'pwm'" in msg
    assert "(it belongs to 'pwpf')" in msg and "\n" not in msg


@pytest.mark.parametrize(
    "disperse, overrides, wants",
    [("modulator.pwpf_gain=uniform(10,20)", [],
      ["modulator.pwpf_gain is not a key of modulator type 'wrench_sigma_delta'",
       "(it belongs to 'pwpf')", "--set modulator.type=pwpf"]),
     ("modulator.pwm_window=uniform(0.5,1)", ["modulator.type=pwpf"],
      ["modulator.pwm_window is not a key of modulator type 'pwpf'", "(it belongs to 'pwm')"]),
     ("controller.params=choice(1)", [],
      ["controller.params is not a key of controller type 'flatfloor.control.tracker:Tracker'",
       "plug-in types"])],
)
def test_key_of_another_type_is_a_one_line_error(tmp_path, capsys, disperse, overrides, wants):
    argv = ["sweep", "circle", "--runs", "3", "--disperse", disperse,
            "--out", str(tmp_path / "c")]
    for o in overrides:
        argv += ["--set", o]
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith(f"flatfloor: error: --disperse {disperse!r}: ")
    assert err.count("\n") == 1 and "Traceback" not in err
    for want in wants:
        assert want in err, err
    assert not (tmp_path / "c").exists()  # nothing written


@pytest.mark.parametrize("text, problem", [
    ("plant.gas.isq=uniform(50, 70)",
     "unknown config key plant.gas.isq (did you mean plant.gas.isp?)"),
    ("plant.mass.x=uniform(1, 2)", "plant.mass is not a section with keys of its own"),
    ("controller.q.x=uniform(1, 2)", "keys inside a sub-section of controller cannot be dispersed"),
])
def test_bad_nested_keys(text, problem):
    with pytest.raises(CampaignError) as info:
        parse_dispersion(text)
    assert problem in str(info.value)


def test_keys_inside_sub_sections_are_dispersed_and_reproduced(tmp_path, capsys):
    """``floor.roughness.seed`` and ``plant.gas.isp``: drawn per run, in the table, and each
    run's reproduce command gives its metrics again."""
    import json
    import shlex

    out = tmp_path / "s"
    base = ["--set", "scenario.duration=2",
            "--set", "floor.roughness={rms: 0.00005, correlation_length: 0.1, seed: 0}"]
    assert main(["sweep", "coast", "--runs", "3", *base, "--workers", "1", "--no-figures",
                 "--disperse", "floor.roughness.seed=randint(0, 1000)",
                 "--disperse", "plant.gas.isp=uniform(50, 70)", "--out", str(out)]) == 0
    rows = (out / "runs.csv").read_text().splitlines()
    header = rows[0].split(",")
    seeds = {r.split(",")[header.index("floor.roughness.seed")] for r in rows[1:]}
    assert len(seeds) == 3  # each run its own floor
    summary = json.loads((out / "summary.json").read_text())
    run = summary["notable_runs"][0]
    argv = shlex.split(run["reproduce"])
    argv = argv[argv.index("flatfloor") + 1:]
    argv[argv.index("--out") + 1] = str(tmp_path / "again")
    capsys.readouterr()
    assert main([*argv, "--quiet"]) == 0
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    line = rows[1 + run["run"]].split(",")
    assert float(line[header.index("e_xy_m")]) == again["e_xy_m"]
