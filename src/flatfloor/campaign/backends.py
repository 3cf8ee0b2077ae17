"""Where the runs execute: local worker processes (the default) or a Dask distributed cluster.

A backend's :meth:`~Backend.execute` takes the runs to do and yields each finished
:class:`~flatfloor.campaign.journal.RunRecord` as it comes back, in completion order (the
coordinating process journals it at once). It keeps a few more runs queued than there are
workers, so an interrupt loses little, and closing the iterator early (or an interrupt)
cancels what is queued and stops the workers.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from flatfloor.campaign.definition import RunSpec
from flatfloor.campaign.errors import CampaignError
from flatfloor.campaign.journal import RunRecord
from flatfloor.campaign.worker import execute_run, init_worker

__all__ = ["Backend", "DaskBackend", "LocalBackend", "WORKER_ENVIRONMENT", "default_workers"]


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class Backend(Protocol):
    """Something that runs :class:`RunSpec`\\ s and yields their records."""

    description: str

    def execute(self, specs: Iterable[RunSpec]) -> Iterator[RunRecord]: ...


WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
"""Set for local worker processes, as a Dask nanny does for its workers by default: one run
per core, with single-threaded BLAS. Besides avoiding oversubscription, this keeps results
bit-identical across machines and backends: OpenBLAS's matrix products round differently with
different thread counts (the floor map's spline coefficients do)."""


@contextlib.contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class LocalBackend:
    """Worker processes on this machine (``spawn``: each starts clean, none inherits the
    coordinator's state; environment :data:`WORKER_ENVIRONMENT`). Each process loads each
    floor map once and keeps it.

    Parameters
    ----------
    workers : number of processes (default: the usable cores).
    """

    def __init__(self, workers: int | None = None) -> None:
        self.workers = default_workers() if workers is None else workers
        if self.workers < 1:
            raise CampaignError(f"--workers {self.workers}: need at least one worker")
        self.description = f"{self.workers} local process{'es' if self.workers > 1 else ''}"

    def execute(self, specs: Iterable[RunSpec]) -> Iterator[RunRecord]:
        todo = iter(specs)
        pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=init_worker,
        )
        pending: dict[Future[RunRecord], RunSpec] = {}
        finished = False

        def fill() -> None:
            while len(pending) < 2 * self.workers:
                spec = next(todo, None)
                if spec is None:
                    return
                pending[pool.submit(execute_run, spec)] = spec

        try:
            with _environment(WORKER_ENVIRONMENT):  # the workers start within fill()
                fill()
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=lambda f: pending[f].index):
                    spec = pending.pop(fut)
                    try:
                        rec = fut.result()
                    except BrokenProcessPool:
                        raise CampaignError(
                            f"a worker process died during run {spec.index} (out of memory? "
                            "killed?); the finished runs are journaled: run the same command "
                            "to resume"
                        ) from None
                    yield rec
                with _environment(WORKER_ENVIRONMENT):
                    fill()
            finished = True
        finally:
            if finished:
                pool.shutdown(wait=True)
            else:
                _stop_pool(pool)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel the queue and end the worker processes now (their runs are dropped)."""
    pool.shutdown(wait=False, cancel_futures=True)
    terminate = getattr(pool, "terminate_workers", None)  # Python ≥ 3.14
    if terminate is not None:  # pragma: no cover - newer Python
        terminate()
        return
    # Python < 3.14 has no public way to stop a busy worker: end the processes directly
    processes: dict[Any, Any] = getattr(pool, "_processes", None) or {}
    for p in list(processes.values()):
        if p.is_alive():
            p.terminate()
    for p in list(processes.values()):
        p.join(timeout=5)


class DaskBackend:
    """A Dask distributed cluster at ``address`` (``tcp://HOST:PORT``).

    Every worker must be able to import flatfloor (the same version) and read the height-map
    files the campaign names (absolute paths). Start workers with ``--nthreads 1`` and as many
    ``--nworkers`` as cores: a worker process runs one flatfloor run at a time.

    Parameters
    ----------
    address : the scheduler's address.
    timeout : seconds to wait for the scheduler.
    """

    def __init__(self, address: str, timeout: float = 10.0) -> None:
        if not address.startswith(("tcp://", "tls://", "inproc://")):
            raise CampaignError(
                f"--scheduler {address!r}: expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786"
            )
        self.address = address
        self.timeout = timeout
        self.description = f"Dask scheduler {address}"

    def _client(self) -> Any:
        from distributed import Client  # dask only for --scheduler: local sweeps run without it

        try:
            return Client(self.address, timeout=self.timeout, set_as_default=False)
        except (OSError, TimeoutError) as e:
            raise CampaignError(
                f"--scheduler {self.address}: cannot connect ({' '.join(str(e).split())})"
            ) from None

    def execute(self, specs: Iterable[RunSpec]) -> Iterator[RunRecord]:
        from distributed import as_completed  # dask only for --scheduler, as above

        client = self._client()
        todo = iter(specs)
        try:
            n_workers = max(1, sum(
                int(w.get("nthreads", 1)) for w in client.scheduler_info()["workers"].values()
            ))
        except Exception:  # noqa: BLE001 - only sizes the queue
            n_workers = 1
        pending: dict[Any, RunSpec] = {}
        queue = as_completed(loop=client.loop)

        def fill() -> None:
            while len(pending) < 2 * n_workers:
                spec = next(todo, None)
                if spec is None:
                    return
                fut = client.submit(execute_run, spec, key=spec.key, pure=False)
                pending[fut] = spec
                queue.add(fut)

        try:
            fill()
            for fut in queue:
                spec = pending.pop(fut)
                try:
                    rec = fut.result()
                except Exception as e:  # noqa: BLE001 - a lost worker, not the run's error
                    raise CampaignError(
                        f"the Dask cluster could not finish run {spec.index} "
                        f"({type(e).__name__}: {' '.join(str(e).split())}); the finished runs "
                        "are journaled: run the same command to resume"
                    ) from None
                yield rec
                fill()
        finally:
            if pending:
                client.cancel(list(pending))
            client.close()
