"""The figures of a run drawn by the forked figure worker are those drawn in-process; when
the worker is lost, or not wanted, nothing is left behind and the figures still get drawn."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from flatfloor.analysis.effort import FloorLoad
from flatfloor.analysis.figure_worker import FigureWorker
from flatfloor.analysis.figures import RUN_FIGURES, figure_names, save_figures
from flatfloor.analysis.result import SimResult

# the worker forks, which it does only in a process with no other threads: make test runs
# these in a pass of their own, after the parallel one (whose workers keep other files' threads)
pytestmark = pytest.mark.fork


def _result(n: int = 900) -> SimResult:
    rng = np.random.default_rng(3)
    t = np.arange(n) * 0.1
    x = np.column_stack([np.cos(t / 20), np.sin(t / 20), t / 40, *rng.normal(size=(4, n))])
    u = np.zeros((n, 9))
    u[::7, 1 + rng.integers(0, 8, len(u[::7]))] = 1.0
    return SimResult(t, x, x + 0.01, np.full_like(x, np.nan), x + 0.02, u,
                     {"events": [], "trajectory": object()})


def _worker() -> FigureWorker:
    worker = FigureWorker.start()
    if worker is None:
        pytest.skip("no fork here (not Linux, one core, or other threads running)")
    return worker


def _gone(pid: int) -> bool:
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


def _load(r: SimResult) -> FloorLoad:
    return FloorLoad(r.t, np.column_stack((np.sin(r.t), np.cos(r.t))), 0.3 * np.sin(r.t / 3),
                     np.clip(r.t / 30, -2.95, 2.95), 2.95)


def test_worker_draws_the_in_process_figures(tmp_path):
    r = _result()
    load = _load(r)
    expected = save_figures(r, tmp_path / "here", 60.0, load=load)
    worker = _worker()
    pid = worker.pid
    paths = worker.save(r, tmp_path / "there", 60.0, load)
    assert [p.stem for p in paths] == list(RUN_FIGURES) == [p.stem for p in expected]
    for a, b in zip(expected, paths, strict=True):
        assert b.parent == tmp_path / "there"
        assert a.read_bytes() == b.read_bytes()
    assert _gone(pid)
    assert not list((tmp_path / "there").glob(".*"))  # no temporary files left


def test_a_lost_worker_means_figures_drawn_in_process(tmp_path):
    worker = _worker()
    os.kill(worker.pid, signal.SIGKILL)
    time.sleep(0.05)
    paths = worker.save(_result(), tmp_path, None)
    assert [p.stem for p in paths] == figure_names(None)  # without a floor load: no floor_wheel
    assert all(p.is_file() for p in paths)


def test_closing_an_unused_worker_reaps_it():
    worker = _worker()
    pid = worker.pid
    worker.close()
    worker.close()
    assert _gone(pid)


def test_no_worker_while_other_threads_run():
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert FigureWorker.start() is None
    finally:
        stop.set()
        t.join()
