"""What a worker process does with one run: :func:`execute_run`.

Runs share no state: each builds its own plant, sensors and controller from its own config
and seed. What a process keeps between runs is read-only or a pure cache: the floor maps it
has loaded (:func:`~flatfloor.campaign.floors.floor_for`, once per process and map) and the
planner's NLP cache (a function of the platform and solver settings only), so a run's result
does not depend on which runs the process did before. One run at a time per process: a Dask
worker started with several threads still runs them one after another (the planner's cached
solvers are not thread-safe).
"""

from __future__ import annotations

import math
import os
import signal
import socket
import threading
import time
from typing import TYPE_CHECKING, Any

from flatfloor.campaign.floors import floor_for
from flatfloor.campaign.journal import RunRecord
from flatfloor.running.description import describe
from flatfloor.running.execute import execute

if TYPE_CHECKING:
    from flatfloor.campaign.definition import RunSpec

__all__ = ["execute_run", "floor_for", "init_worker"]

_RUN_LOCK = threading.Lock()


def init_worker() -> None:
    """Initialiser of a local worker process.

    Ctrl-C goes to the coordinator, which stops the workers itself; and a worker whose
    coordinator is gone (killed) exits within a second instead of waiting for work forever.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="flatfloor-parent-watch", daemon=True).start()


def _clean(metrics: dict[str, Any]) -> dict[str, Any]:
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v)
        for k, v in metrics.items()
    }


def execute_run(spec: RunSpec) -> RunRecord:
    """Run one campaign run; an error inside the run (an infeasible plan, a diverging
    simulation) is recorded in the returned record, not raised."""
    worker = f"{socket.gethostname()}:{os.getpid()}"
    with _RUN_LOCK:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            outcome = execute(describe(spec.scenario, spec.config), floor_for(spec.config.floor))
        except Exception as e:  # noqa: BLE001 - any failure of the run is the run's result
            message = " ".join(str(e).split()) or type(e).__name__
            return RunRecord(
                spec.index, spec.seed, spec.values, None, f"{type(e).__name__}: {message}",
                worker, time.perf_counter() - t0, time.process_time() - c0,
            )
        return RunRecord(
            spec.index, spec.seed, spec.values, _clean(outcome.metrics), None, worker,
            time.perf_counter() - t0, time.process_time() - c0,
        )
