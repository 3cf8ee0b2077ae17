"""Output files of a run, each written to a temporary name and renamed when complete."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from flatfloor.analysis.result import SimResult
from flatfloor.errors import FlatfloorError

STATE_COLUMNS = ("x", "y", "theta", "vx", "vy", "omega", "wheel_speed")


def prepare_out_dir(path: str | Path) -> Path:
    """Create the output folder (and parents); a one-line error if it cannot be written."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-", delete=True)
        probe.close()
    except OSError as e:
        raise FlatfloorError(f"--out {out}: cannot write there ({e.strerror or e})") from None
    return out


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: Path, write: Callable[[IO[str]], None]) -> None:
    """Write a text file through ``write(f)`` to a temporary name, then rename it."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
        with os.fdopen(fd, "w", newline="") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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


class TimeseriesWriter:
    """``timeseries.csv`` written block by block as the run goes, to a temporary name in the
    same folder; :meth:`close` renames it into place, :meth:`abort` removes it.

    One row per controller tick; values in SI units, ``repr``-exact floats. The bytes do not
    depend on how the rows are split into blocks."""

    def __init__(self, path: Path, n_thrusters: int) -> None:
        self.path = Path(path)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                   suffix=".tmp")
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
        self._tmp = Path(tmp)
        self._f: IO[str] | None = os.fdopen(fd, "w", newline="")
        self._f.write(",".join(timeseries_columns(n_thrusters)) + "\n")

    def add(self, block: SimResult) -> None:
        """Append the rows of ``block``."""
        assert self._f is not None, "the writer is closed"
        rows = timeseries_table(block).tolist()
        self._f.write("".join(",".join(map(repr, row)) + "\n" for row in rows))

    def close(self) -> None:
        """Finish the file and rename it to its name."""
        if self._f is None:
            return
        self._f.close()
        self._f = None
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drop the unfinished file."""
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
