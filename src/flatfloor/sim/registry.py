"""The sensor registry: each sensor module of :mod:`flatfloor.sim` registers its node here.

A sensor is one :class:`SensorSpec`: its name, how its node is built from the run's config
and its own random generator, which child of the run's seed that generator is, whether the
config turns it on, and whether the observer takes its measurements. :func:`sensors` finds
every module of this package and returns the registered sensors in the order they step (by
``stream``); the run's node table (:mod:`flatfloor.running.nodes`) puts them first.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np

from flatfloor.config import Config
from flatfloor.runtime.node import Node, Port


def _always(cfg: Config) -> bool:
    return True


@dataclass(frozen=True)
class SensorSpec:
    """One sensor of the simulator.

    Attributes
    ----------
    name : the node's name (and its port name at the observer, if ``observed``)
    build : ``build(cfg, rng) -> Node``: the node, from the run's config and its generator
    stream : which child of the run's seed (``SeedSequence(seed).spawn``) its generator is:
        fixed per sensor, so adding a sensor changes no other sensor's numbers
    enabled : whether a run with this config has the sensor (default: always)
    observed : the port of the node's measurement the observer takes as an optional input,
        handing each new message to its ``measure(name, message)`` (None: not observed)
    """

    name: str
    build: Callable[[Config, np.random.Generator], Node]
    stream: int
    enabled: Callable[[Config], bool] = field(default=_always)
    observed: Port | None = None


_SENSORS: dict[str, SensorSpec] = {}


def register_sensor(spec: SensorSpec) -> SensorSpec:
    """Add a sensor (at its module's import); a name or stream already taken is an error."""
    for other in _SENSORS.values():
        if other.name != spec.name and other.stream == spec.stream:
            raise ValueError(f"sensor {spec.name}: stream {spec.stream} is {other.name}'s")
    if spec.name in _SENSORS and _SENSORS[spec.name] is not spec:
        raise ValueError(f"two sensors are named {spec.name!r}")
    _SENSORS[spec.name] = spec
    return spec


@cache
def sensors() -> tuple[SensorSpec, ...]:
    """Every sensor of :mod:`flatfloor.sim`, in stepping order (by ``stream``)."""
    for m in pkgutil.iter_modules([str(Path(__file__).parent)]):
        importlib.import_module(f"{__package__}.{m.name}")
    return tuple(sorted(_SENSORS.values(), key=lambda s: s.stream))
