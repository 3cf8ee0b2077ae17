"""Output files of a run, each written to a temporary name and renamed when complete."""

from __future__ import annotations

import json
import os
import queue
import threading
from pathlib import Path
from typing import IO, Any

import numpy as np

from flatfloor.analysis.result import SimResult
from flatfloor.atomic import atomic_write, temporary_beside

STATE_COLUMNS = ("x", "y", "theta", "vx", "vy", "omega", "wheel_speed")


def write_json(path: Path, data: Any) -> None:
    atomic_write(path, lambda f: (json.dump(data, f, indent=2, allow_nan=False), f.write("\n")))


def timeseries_columns(n_thrusters: int) -> list[str]:
    """The header of ``timeseries.csv``."""
    return [
        "t",
        *STATE_COLUMNS,
        *(f"ref_{c}" for c in STATE_COLUMNS[:6]),
        *(f"est_{c}" for c in STATE_COLUMNS),
        *(f"meas_{c}" for c in STATE_COLUMNS),
        "tau",
        *(f"f{i}" for i in range(n_thrusters)),
    ]


def timeseries_table(result: SimResult) -> np.ndarray:
    """The rows of ``timeseries.csv``, shape (M, columns)."""
    return np.column_stack(
        (result.t, result.x, result.x_ref[:, :6], result.x_est, result.y, result.u)
    )


def csv_rows(table: np.ndarray) -> str:
    """The rows of a 2-D float table as CSV lines: each value ``repr(float(v))``, separated
    by ``,``, each row ending in ``\\n`` (``""`` for no rows)."""
    rows = np.asarray(table, dtype=np.float64)
    if rows.ndim != 2:
        raise ValueError("csv_rows takes a 2-D table")
    return "".join([",".join(map(repr, row)) + "\n" for row in rows.tolist()])


class TimeseriesWriter:
    """``timeseries.csv`` written block by block as the run goes, to a temporary name in the
    same folder; :meth:`close` renames it into place, :meth:`abort` removes it.

    One row per controller tick; values in SI units, ``repr``-exact floats. The bytes do not
    depend on how the rows are split into blocks. With ``background`` the rows are formatted
    and written by a thread (at most two blocks wait), and :meth:`close` waits for it."""

    def __init__(self, path: Path, n_thrusters: int, background: bool = False) -> None:
        self.path = Path(path)
        fd, self._tmp = temporary_beside(self.path)
        self._f: IO[str] | None = os.fdopen(fd, "w", newline="")
        self._f.write(",".join(timeseries_columns(n_thrusters)) + "\n")
        self.background = background
        self._jobs: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=2)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def add(self, block: SimResult) -> None:
        """Append the rows of ``block``."""
        assert self._f is not None, "the writer is closed"
        if self._error is not None:
            raise self._error
        table = timeseries_table(block)
        if not self.background:
            self._f.write(csv_rows(table))
            return
        if self._thread is None:
            self._thread = threading.Thread(target=self._writing, name="timeseries",
                                            daemon=True)
            self._thread.start()
        self._jobs.put(table)

    def _writing(self) -> None:
        """The writing thread: the blocks in order until the ``None`` that ends it."""
        while True:
            table = self._jobs.get()
            if table is None:
                return
            try:
                if self._error is None and self._f is not None:
                    self._f.write(csv_rows(table))
            except BaseException as e:  # noqa: BLE001 - raised in the caller's thread
                self._error = e

    def _stop(self) -> None:
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join()
            self._thread = None

    def close(self) -> None:
        """Finish the file and rename it to its name."""
        if self._f is None:
            return
        try:
            self._stop()
            if self._error is not None:
                raise self._error
        except BaseException:
            self.abort()
            raise
        self._f.close()
        self._f = None
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drop the unfinished file."""
        self._stop()
        if self._f is not None:
            self._f.close()
            self._f = None
        self._tmp.unlink(missing_ok=True)


def write_timeseries(path: Path, result: SimResult) -> None:
    """``timeseries.csv`` of a whole recorded run (see :class:`TimeseriesWriter`)."""
    w = TimeseriesWriter(path, result.n_thrusters)
    try:
        w.add(result)
    except BaseException:
        w.abort()
        raise
    w.close()


def read_timeseries(path: str | Path) -> dict[str, np.ndarray]:
    """Read a ``timeseries.csv`` back as columns."""
    with open(path) as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}
