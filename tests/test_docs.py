"""The documentation: the site builds with warnings as errors, its API reference has the
public API, and every command of the tutorials is one that the command line accepts."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from flatfloor.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = sorted((ROOT / "docs" / "tutorials").glob("*.md"))
MKDOCS = Path(sys.executable).with_name("mkdocs")

_FENCE = re.compile(r"^[ \t]*```(sh|bash|console)\n(.*?)^[ \t]*```", re.MULTILINE | re.DOTALL)


def commands(page: Path) -> list[str]:
    """The shell commands of the page's ``sh`` blocks, continuation lines joined and
    comments dropped."""
    found = []
    for block in _FENCE.finditer(page.read_text(encoding="utf-8")):
        text = block.group(2).replace("\\\n", " ")
        for line in text.splitlines():
            line = " ".join(line.split(" #", 1)[0].split())
            if line and not line.startswith("#"):
                found.append(line)
    return found


TUTORIAL_COMMANDS = [(page.name, c) for page in TUTORIALS for c in commands(page)]


def test_the_tutorials_are_there_and_have_commands():
    names = {p.stem for p in TUTORIALS}
    assert {"first-run", "own-mission", "own-controller", "sweep", "recording"} <= names
    for page in TUTORIALS:
        assert any(c.startswith("flatfloor ") for c in commands(page)), page.name


def test_commands_are_read_from_blocks_only(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("text `flatfloor nope`\n\n```sh\n# a comment\nflatfloor run line \\\n"
                    "    --out out/x   # the output\n```\n\n```yaml\nflatfloor: 1\n```\n"
                    "- in a list:\n\n    ```sh\n    flatfloor plan --help\n    ```\n")
    assert commands(page) == ["flatfloor run line --out out/x", "flatfloor plan --help"]


def _options(args: list[str], name: str) -> list[str]:
    return [args[i + 1] for i, a in enumerate(args[:-1]) if a == name]


@pytest.mark.parametrize(("page", "command"), TUTORIAL_COMMANDS,
                         ids=[f"{p}:{c[:60]}" for p, c in TUTORIAL_COMMANDS])
def test_tutorial_command_exists(page, command, capsys):
    """Each command parses as the command line parses it; the files it names that are in
    the repository exist; its ``--config`` files and ``--set`` overrides make a valid
    configuration (nothing is run)."""
    args = shlex.split(command)
    program = args[0]
    if program == "flatfloor":
        try:
            build_parser().parse_args(args[1:])
        except SystemExit as e:
            if e.code == 0 and "--help" in args:
                return
            pytest.fail(f"{page}: `{command}` is refused by the command line "
                        f"({e.code}): {capsys.readouterr().err.strip()}")
        for arg in args[1:]:
            if arg.startswith(("examples/", "configs/", "docs/", "data/")):
                assert (ROOT / arg).is_file(), f"{page}: `{command}` names {arg}, not there"
        if args[1] in ("run", "sweep", "plan"):
            from flatfloor.api import load_config

            load_config([ROOT / f for f in _options(args, "--config")],
                        _options(args, "--set"))
    elif program == "python":
        script = args[1]
        assert script == "-c" or (ROOT / script).is_file(), f"{page}: no {script}"
    elif program == "make":
        makefile = (ROOT / "Makefile").read_text()
        assert re.search(rf"^{re.escape(args[1])}:", makefile, re.MULTILINE), command
    else:
        assert program in ("source", "xdg-open"), f"{page}: unchecked command `{command}`"


def test_tutorial_mission_file_is_a_valid_mission():
    from flatfloor.api import load_config
    from flatfloor.scenarios.mission import read_mission

    path = ROOT / "docs" / "tutorials" / "l-turn.yaml"
    mission = read_mission(path, load_config())
    assert len(mission.states) == 4
    assert mission.states[-1][2] == pytest.approx(1.5707963267948966)  # theta_deg: 90


def test_site_builds_with_warnings_as_errors(tmp_path):
    """``mkdocs build --strict``: a broken link, a missing page, a docstring that the API
    reference cannot render fails the build. No network is needed."""
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run([str(MKDOCS), "build", "--strict", "--site-dir", str(site)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    for page in ("index.html", "guide.html", "design.html", "architecture.html",
                 "results.html", *(f"tutorials/{p.stem}.html" for p in TUTORIALS)):
        assert (site / page).is_file(), page
    api = {p.stem: p.read_text(encoding="utf-8") for p in (site / "api").glob("*.html")}
    for page, names in {
        "api": ["flatfloor.api.load_config", "flatfloor.api.run", "flatfloor.api.Run",
                "flatfloor.api.plan", "flatfloor.api.scenarios"],
        "config": ["flatfloor.config.Config", "flatfloor.config.PlatformConfig",
                   "flatfloor.config.ScenarioConfig"],
        "roles": ["flatfloor.control.roles.Controller", "flatfloor.control.roles.Observer",
                  "flatfloor.control.roles.Modulator"],
        "messages": ["flatfloor.messages.types.MocapPose",
                     "flatfloor.messages.types.ThrusterCommand"],
        "folder": ["flatfloor.io.folder.OutputFolder"],
    }.items():
        for name in names:
            assert f'id="{name}"' in api[page], f"{name} not in api/{page}.md"
    # the docstrings' :class:`…` roles became links
    assert ":class:" not in api["roles"] and 'href="config.html#flatfloor.config.' in api["roles"]
    # nothing fetched from a network when the pages are read
    index = (site / "index.html").read_text(encoding="utf-8")
    assert "fonts.googleapis.com" not in index and "fonts.gstatic.com" not in index
