"""The campaign journal ``runs.jsonl``: what makes a campaign resumable.

One JSON object per line. The first line is the campaign header (``"type": "campaign"``, the
fingerprint and what it is made of: scenario, campaign seed, dispersions, base-config hash,
height-map hashes, plus the full base config for reference). Every later line is one finished
run (``"type": "run"``: index, config seed, dispersed values, metrics or error, worker, elapsed
and CPU time), appended by the coordinating process as soon as the run is back, flushed and synced
per line. A run killed half-way leaves no line; a line cut short by a kill is dropped on the
next start. When an index appears twice (``--retry-failed``), the last line wins.

The journal is locked (``flock``) while a sweep writes it: two sweeps cannot share a folder.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from flatfloor.campaign.errors import CampaignError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: the journal is not locked
    fcntl = None  # type: ignore[assignment]

__all__ = ["JOURNAL_NAME", "Journal", "RunRecord"]

JOURNAL_NAME = "runs.jsonl"

_IDENTITY_FIELDS = ("format", "scenario", "seed", "dispersions", "base_config_sha256",
                    "floor_files")


@dataclass
class RunRecord:
    """One finished run: its config seed, the values drawn, and its metrics (keys
    :data:`~flatfloor.analysis.metrics.METRIC_KEYS`) or the one-line error that ended it."""

    index: int
    seed: int
    values: dict[str, Any]
    metrics: dict[str, Any] | None
    error: str | None
    worker: str = ""
    elapsed_s: float = 0.0  # wall time in the worker, floor loading included [s]
    cpu_s: float = 0.0  # CPU time of the worker process during the run [s]

    @property
    def ok(self) -> bool:
        return self.error is None

    def to_json(self) -> dict[str, Any]:
        return {
            "type": "run",
            "index": self.index,
            "seed": self.seed,
            "values": self.values,
            "metrics": self.metrics,
            "error": self.error,
            "worker": self.worker,
            "elapsed_s": self.elapsed_s,
            "cpu_s": self.cpu_s,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> RunRecord:
        return cls(
            int(d["index"]), int(d["seed"]), dict(d["values"]), d["metrics"], d["error"],
            str(d.get("worker", "")), float(d.get("elapsed_s", 0.0)),
            float(d.get("cpu_s", 0.0)),
        )


def _differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    out = []
    for k in _IDENTITY_FIELDS:
        a, b = old.get(k), new.get(k)
        if k == "dispersions":
            a, b = sorted(a or []), sorted(b or [])
        if a != b:
            if k in ("scenario", "seed", "format"):
                out.append(f"{k} {a} → {b}")
            elif k == "base_config_sha256":
                out.append("base config")
            elif k == "floor_files":
                out.append("height-map files")
            else:
                out.append(k)
    return out


def _describe(h: dict[str, Any]) -> str:
    disp = "; ".join(h.get("dispersions") or []) or "no dispersions"
    return f"{h.get('scenario')}, seed {h.get('seed')}, {disp}"


def _lock(fh: IO[str], path: Path) -> None:
    if fcntl is None:  # pragma: no cover - not POSIX: no lock
        return
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        raise CampaignError(
            f"{path}: another sweep is writing this campaign; wait for it or stop it"
        ) from None


class Journal:
    """An open, locked campaign journal (use :meth:`open`)."""

    def __init__(self, path: Path, header: dict[str, Any], records: dict[int, RunRecord],
                 fh: IO[str]) -> None:
        self.path = path
        self.header = header
        self.records = records
        self._fh = fh

    @classmethod
    def open(cls, out_dir: Path, header: dict[str, Any], fresh: bool = False) -> Journal:
        """Open (resume) or create the journal of the campaign ``header`` in ``out_dir``.

        Raises
        ------
        CampaignError : the folder's journal belongs to another campaign (unless ``fresh``,
            which discards it), is not a journal, or is being written by another sweep.
        """
        path = out_dir / JOURNAL_NAME
        fh = open(path, "a+")  # noqa: SIM115 - kept open (and locked) for the campaign
        try:
            _lock(fh, path)
            if fresh:
                fh.truncate(0)
            records = cls._read(path, header)
            if records is None:  # a new journal (or one killed before its header was whole)
                fh.truncate(0)
                fh.write(json.dumps(header, allow_nan=False) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
                records = {}
        except BaseException:
            fh.close()
            raise
        return cls(path, header, records, fh)

    @classmethod
    def holds(cls, out_dir: Path, header: dict[str, Any]) -> bool:
        """Whether ``out_dir`` holds the journal of the campaign ``header`` (False if it has
        no journal).

        Raises
        ------
        CampaignError : its journal belongs to another campaign, or is not a journal.
        """
        path = out_dir / JOURNAL_NAME
        if not path.is_file():
            return False
        data = path.read_bytes().split(b"\n", 1)[0]
        try:
            first = json.loads(data) if data else None
        except ValueError:
            first = None
        if first is None:
            return False
        cls._check_header(path, first, header)
        return True

    @staticmethod
    def _check_header(path: Path, first: Any, header: dict[str, Any]) -> None:
        if not isinstance(first, dict) or first.get("type") != "campaign":
            raise CampaignError(
                f"{path}: not a flatfloor campaign journal; use --fresh to replace it"
            )
        if first.get("fingerprint") != header["fingerprint"]:
            diff = ", ".join(_differences(first, header)) or "fingerprint"
            raise CampaignError(
                f"--out {path.parent} holds another campaign ({_describe(first)}); this one "
                f"differs in {diff}: use --fresh to discard it, or another --out"
            )

    @staticmethod
    def _read(path: Path, header: dict[str, Any]) -> dict[int, RunRecord] | None:
        """The records of an existing journal of this campaign; None if it has no line."""
        data = path.read_bytes()
        lines = data.split(b"\n")
        tail = lines.pop()  # after the last newline: empty, or a line cut short by a kill
        if not lines:
            return None
        try:
            first = json.loads(lines[0]) if lines else None
        except ValueError:
            first = None
        Journal._check_header(path, first, header)
        records: dict[int, RunRecord] = {}
        for n, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            try:
                rec = RunRecord.from_json(json.loads(line))
            except (ValueError, KeyError, TypeError):
                raise CampaignError(
                    f"{path} line {n}: not a run record; use --fresh to start over"
                ) from None
            records[rec.index] = rec
        if tail:
            # a line cut short by a kill: drop it, so that appends start on a fresh line
            with open(path, "r+b") as f:
                f.truncate(len(data) - len(tail))
        return records

    def append(self, rec: RunRecord) -> None:
        """Add one finished run (written, flushed and synced before returning)."""
        self._fh.write(json.dumps(rec.to_json(), allow_nan=False) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.records[rec.index] = rec

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
