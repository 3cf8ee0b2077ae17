"""Execute a run description in the runtime its config names (``sim.runtime.type``)."""

from __future__ import annotations

from flatfloor.analysis.recorder import RunStream
from flatfloor.config import Config
from flatfloor.running.description import RunDescription, describe
from flatfloor.running.inproc import TickHook, run_inproc
from flatfloor.running.outcome import RunOutcome
from flatfloor.running.zenoh import run_zenoh
from flatfloor.sim.floor import FloorMap, load_floor


def execute(desc: RunDescription, floor: FloorMap | None = None,
            on_tick: TickHook | None = None, stream: RunStream | None = None) -> RunOutcome:
    """Run ``desc``: in one process, lock-step (``inproc``), or one process per node over
    Zenoh (``zenoh``: the simulator process loads the floor and every sample is handed over
    at the end, so ``floor`` and ``stream`` are not used).

    Parameters
    ----------
    desc : the run
    floor : the floor map (default: the one ``desc.cfg.floor`` names)
    on_tick : observes every tick (see :data:`~flatfloor.running.inproc.TickHook`)
    stream : where the samples go (see :func:`~flatfloor.running.outcome.run_stream`)
    """
    if desc.cfg.sim.runtime.type == "zenoh":
        return run_zenoh(desc, on_tick=on_tick)
    return run_inproc(desc, load_floor(desc.cfg.floor) if floor is None else floor,
                      on_tick, stream)


def run_scenario(name: str, cfg: Config, floor: FloorMap | None = None,
                 on_tick: TickHook | None = None, stream: RunStream | None = None
                 ) -> RunOutcome:
    """Describe a run of the scenario ``name`` with ``cfg`` and :func:`execute` it."""
    return execute(describe(name, cfg), floor, on_tick, stream)
