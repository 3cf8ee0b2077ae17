"""The scenario registry: one module per scenario, found without importing it.

Built-in scenarios are the modules of this package (other than ``base`` and ``registry``);
a module ``flatfloor/scenarios/NAME.py`` defines the scenario ``NAME`` as its ``SCENARIO``.
An installed package adds its own through the entry-point group ``flatfloor.scenarios``
(``name = "package.module:OBJECT"``). The command line (``flatfloor run``, ``flatfloor node``,
``flatfloor sweep``) and the docs read their choices from :func:`names`.
"""

from __future__ import annotations

import importlib
import pkgutil
from functools import cache
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING

from flatfloor.errors import ConfigError

if TYPE_CHECKING:  # the registry itself stays light: listing the names imports no scenario
    from flatfloor.scenarios.base import Scenario

ENTRY_POINT_GROUP = "flatfloor.scenarios"
_NOT_SCENARIOS = frozenset({"base", "registry"})


@cache
def _sources() -> dict[str, str]:
    """Scenario name → ``module:attribute`` it is defined by."""
    found = {m.name: f"{__package__}.{m.name}:SCENARIO"
             for m in pkgutil.iter_modules([str(Path(__file__).parent)])
             if not m.ispkg and m.name not in _NOT_SCENARIOS and not m.name.startswith("_")}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.value)
    return dict(sorted(found.items()))


def names() -> tuple[str, ...]:
    """The registered scenarios' names, sorted."""
    return tuple(_sources())


@cache
def get(name: str) -> Scenario:
    """The scenario called ``name``; a :class:`~flatfloor.errors.ConfigError` naming the
    choices if there is none."""
    source = _sources().get(name)
    if source is None:
        raise ConfigError(f"unknown scenario {name!r} (have {', '.join(names())})")
    module, _, attr = source.partition(":")
    scenario = getattr(importlib.import_module(module), attr)
    if getattr(scenario, "name", None) != name or not hasattr(scenario, "tracking"):
        raise ConfigError(f"scenario {name!r}: {source} is not a Scenario named {name!r}")
    return scenario


def tracking_names() -> tuple[str, ...]:
    """The scenarios that run the tracker (those ``flatfloor node`` can serve)."""
    return tuple(n for n in names() if get(n).tracking)
