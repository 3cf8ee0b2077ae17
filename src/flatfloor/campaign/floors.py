"""The floor maps a process has loaded, kept for its next runs (read-only)."""

from __future__ import annotations

from typing import Any

from flatfloor.config import FloorConfig
from flatfloor.sim.floor import FloorMap, load_floor

_FLOORS: dict[tuple[Any, ...], FloorMap] = {}


def floor_for(cfg: FloorConfig) -> FloorMap:
    """The floor map of ``cfg``, loaded once per process."""
    key = (cfg.map, cfg.size, cfg.height_range, cfg.roughness, tuple(cfg.joints))
    floor = _FLOORS.get(key)
    if floor is None:
        floor = _FLOORS[key] = load_floor(cfg)
    return floor
