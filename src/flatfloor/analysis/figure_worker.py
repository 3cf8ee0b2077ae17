"""A run's figures drawn in other processes, matplotlib imported while the run goes.

Importing matplotlib takes about half a second and drawing a run's seven figures about a second,
both after the run, on one core. :meth:`FigureWorker.start` forks a process before the run
(Linux, at least two cores, and only while this process has a single thread, so the fork is
safe): it imports matplotlib and draws a small figure (fonts, caches) while the run goes on,
then waits. At the end :meth:`FigureWorker.save` hands it the run's samples; it forks once more
and the two processes draw about half of the figures each, with :func:`save_figures` (the same code,
so the same files as in-process). Whatever goes wrong in the workers, the figures are then
drawn in-process.
"""

from __future__ import annotations

import io
import os
import pickle
import signal
import sys
import threading
from pathlib import Path

from flatfloor.analysis.effort import FloorLoad
from flatfloor.analysis.figures import FigureLabel, figure_names, save_figures
from flatfloor.analysis.result import SimResult

SPLIT = (("coordinates", "wheel", "thrusters"), ("ground_track", "velocities", "errors",
                                                  "floor_wheel"))
"""The figures each of the two drawing processes draws (about the same work each)."""


def _read_all(fd: int) -> bytes:
    chunks = []
    while True:
        b = os.read(fd, 1 << 20)
        if not b:
            return b"".join(chunks)
        chunks.append(b)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _warm_up() -> None:
    """Import what drawing needs and draw a small figure (fonts, text and path caches)."""
    # matplotlib in the forked worker only: the run's own process never imports it
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure  # after use("Agg"), in the worker only

    fig = Figure(figsize=(2, 2), layout="constrained")
    ax = fig.subplots(2, 1, sharex=True)[0]
    ax.plot([0.0, 1.0], [0.0, 1.0], "k--", label="a")
    ax.set_xlabel("t [s]")
    ax.set_title("θ")
    ax.legend(loc="best", fontsize=8)
    fig.savefig(io.BytesIO(), dpi=20)


def _draw(job: tuple[SimResult, Path, float | None, FloorLoad | None]) -> list[Path]:
    """Draw the figures of ``job`` in this process and a child of it, half each."""
    result, out_dir, speed_limit, load = job
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the second drawing process
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        code = 1
        try:
            save_figures(result, out_dir, speed_limit, SPLIT[1], load)
            code = 0
        finally:
            os._exit(code)
    mine = save_figures(result, out_dir, speed_limit, SPLIT[0], load)
    _, status = os.waitpid(pid, 0)
    if status != 0:
        save_figures(result, out_dir, speed_limit, SPLIT[1], load)
    paths = {p.stem: p for p in mine}
    return [paths.get(name, out_dir / f"{name}.png") for name in figure_names(load)]


def _serve(job_fd: int, reply_fd: int) -> None:  # pragma: no cover - the worker process
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    _warm_up()
    data = _read_all(job_fd)
    if not data:  # the run was abandoned
        return
    paths = _draw(pickle.loads(data))
    _write_all(reply_fd, pickle.dumps([str(p) for p in paths]))


class FigureWorker:
    """A forked process that will draw a run's figures (see the module)."""

    def __init__(self, pid: int, job_fd: int, reply_fd: int) -> None:
        self.pid = pid
        self._job_fd: int | None = job_fd
        self._reply_fd: int | None = reply_fd

    @classmethod
    def start(cls) -> FigureWorker | None:
        """Fork the worker; None where that is not possible or of no use (not Linux, one
        core, or other threads running, e.g. the live view's)."""
        if (not sys.platform.startswith("linux") or (os.cpu_count() or 1) < 2
                or threading.active_count() > 1):
            return None
        job_r, job_w = os.pipe()
        reply_r, reply_w = os.pipe()
        try:
            pid = os.fork()
        except OSError:
            for fd in (job_r, job_w, reply_r, reply_w):
                os.close(fd)
            return None
        if pid == 0:  # pragma: no cover - the worker process
            # SIGTERM kills the worker outright, whatever handler the parent had: it may be
            # stopped while blocked where no Python handler could run
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            code = 1
            try:
                os.close(job_w)
                os.close(reply_r)
                _serve(job_r, reply_w)
                code = 0
            finally:
                os._exit(code)
        os.close(job_r)
        os.close(reply_w)
        return cls(pid, job_w, reply_r)

    def save(self, result: SimResult, out_dir: Path, speed_limit: float | None = None,
             load: FloorLoad | None = None) -> list[Path]:
        """Draw the figures of ``result`` (and ``load``) into ``out_dir`` as
        :func:`save_figures` does; return their paths."""
        label = FigureLabel.of_meta(result.meta)  # of the meta, only what the figures need
        samples = SimResult(result.t, result.x, result.x_ref, result.x_est, result.y,
                            result.u, {FigureLabel.META_KEY: label} if label else {})
        paths: list[Path] | None = None
        try:
            if self._job_fd is None or self._reply_fd is None:
                raise OSError("the figure worker is closed")
            out_dir.mkdir(parents=True, exist_ok=True)
            _write_all(self._job_fd, pickle.dumps((samples, out_dir, speed_limit, load)))
            os.close(self._job_fd)
            self._job_fd = None
            reply = _read_all(self._reply_fd)  # to its end: the worker has exited
            os.waitpid(self.pid, 0)
            self.pid = 0
            if reply:
                paths = [Path(p) for p in pickle.loads(reply)]
                if not all(p.is_file() for p in paths):
                    paths = None
        except (OSError, pickle.PickleError, EOFError, ValueError):
            paths = None
        finally:
            self.close()
        return paths if paths is not None else save_figures(result, out_dir, speed_limit,
                                                            load=load)

    def close(self) -> None:
        """Stop the worker (if it is still waiting) and reap it (idempotent)."""
        for attr in ("_job_fd", "_reply_fd"):
            fd = getattr(self, attr)
            if fd is not None:
                os.close(fd)
                setattr(self, attr, None)
        if self.pid:
            try:
                done, _ = os.waitpid(self.pid, os.WNOHANG)
                if not done:  # still importing or drawing: no longer needed
                    os.kill(self.pid, signal.SIGTERM)
                    os.waitpid(self.pid, 0)
            except ChildProcessError:
                pass
            self.pid = 0
