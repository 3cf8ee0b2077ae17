"""The scenario registry: one module per scenario, read by the CLI; a new scenario is one
file."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import flatfloor.scenarios
from flatfloor.cli import build_parser
from flatfloor.config import load_config
from flatfloor.errors import ConfigError
from flatfloor.running.description import describe
from flatfloor.scenarios import registry
from flatfloor.scenarios.base import FreeScenario, TrackingScenario

PACKAGE = Path(flatfloor.scenarios.__file__).parent


def test_every_module_is_one_scenario_named_after_it() -> None:
    modules = sorted(p.stem for p in PACKAGE.glob("*.py")
                     if p.stem not in {"__init__", "base", "registry"})
    assert registry.names() == tuple(modules)
    assert {"circle", "line", "semicircle", "coast"} <= set(modules)
    for name in registry.names():
        sc = registry.get(name)
        assert sc.name == name and sc.summary
        assert isinstance(sc, TrackingScenario | FreeScenario)
    assert set(registry.tracking_names()) == {"circle", "line", "semicircle", "mission",
                                              "track", "sysid"}


def test_unknown_scenario_names_the_choices() -> None:
    with pytest.raises(ConfigError, match=r"unknown scenario 'squar' \(have circle, coast"):
        registry.get("squar")


@pytest.mark.parametrize("name, planned", [("circle", 200.0), ("semicircle", 100.0),
                                           ("line", 80.0), ("coast", 60.0)])
def test_durations_follow_the_config(name: str, planned: float) -> None:
    cfg = load_config()
    desc = describe(name, cfg)
    assert desc.duration_s == pytest.approx(planned)
    assert desc.metrics_span_s == pytest.approx(planned)
    assert desc.tracking == (name != "coast") and (desc.roles is None) == (name == "coast")
    longer = describe(name, load_config(overrides=["scenario.duration=300"]))
    assert longer.duration_s == 300.0
    assert longer.metrics_span_s == pytest.approx(planned if name != "coast" else 300.0)


def test_cli_choices_come_from_the_registry() -> None:
    parser = build_parser()
    args = parser.parse_args(["run", "semicircle"])
    assert args.scenario == "semicircle"
    with pytest.raises(SystemExit):
        parser.parse_args(["run", "squar"])
    text = parser.format_help() + parser._subparsers._group_actions[0].choices["run"].format_help()
    for name in registry.names():
        assert name in text


def test_a_new_scenario_is_one_file(tmp_path: Path) -> None:
    """A module dropped into the package is a scenario the CLI runs, and nothing else
    changes."""
    module = PACKAGE / "zz_probe_square.py"
    module.write_text(textwrap.dedent('''
        """``zz_probe_square``: two corners of a square, at rest at each."""
        import numpy as np

        from flatfloor.scenarios.base import Mission, TrackingScenario


        class Square(TrackingScenario):
            name = "zz_probe_square"
            summary = "a probe: two sides of a 0.5 m square"

            def mission(self, cfg):
                s = np.zeros((3, 7))
                s[1, 0] = 0.5
                s[2, 0:2] = 0.5
                return Mission(s, [8.0, 8.0], False, 0.0)


        SCENARIO = Square()
    '''))
    try:
        out = tmp_path / "square"
        done = subprocess.run(
            [sys.executable, "-m", "flatfloor.cli", "run", "zz_probe_square", "--quiet",
             "--out", str(out)], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        assert (out / "metrics.json").exists() and (out / "report.html").exists()
        listed = subprocess.run([sys.executable, "-m", "flatfloor.cli", "run", "--help"],
                                capture_output=True, text=True)
        assert "zz_probe_square" in listed.stdout
    finally:
        module.unlink()


def test_the_design_document_describes_every_registered_scenario():
    design = (PACKAGE.parents[2] / "docs" / "design.md").read_text()
    section = design.split("## 5. Scenarios", 1)[1].split("\n## ", 1)[0]
    missing = [n for n in registry.names() if f"`{n}`" not in section]
    assert not missing, f"docs/design.md §5 does not describe {missing}"
