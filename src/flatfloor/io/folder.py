"""Output folders committed whole (docs/design.md §7, "Output folders").

A command's outputs are built in a hidden sibling of the folder it was given, ``.DIR.building-PID``,
and moved into place only when every file is written:

- ``DIR`` holds either nothing, or one complete result (with its marker file
  :data:`MARKER`): an earlier complete result is never mixed with a new one. It is replaced
  only with ``overwrite`` (``--overwrite``), and only once the new one is complete.
- A command that stops with a fault, an interrupt (Ctrl-C, SIGTERM) or a crash leaves what
  it wrote in ``DIR.partial/`` (replacing an older one), temporary files removed; a bad input
  found while building leaves nothing at all.
- A command killed outright (SIGKILL, power loss) cannot move anything: the next command on
  the same ``DIR`` finds its building folder, says so, and moves it to ``DIR.partial/``.
- One command at a time per folder: a lock file ``.DIR.lock`` beside it (``flock``), held
  while the folder is built, removed afterwards.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from flatfloor.errors import FlatfloorError, Terminated
from flatfloor.paths import NAME_MAX, check_path

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: folders are not locked
    fcntl = None  # type: ignore[assignment]

MARKER = ".flatfloor.json"
"""The file that says a folder is a complete flatfloor result (what wrote it, and when)."""

LEGACY_OUTPUTS = ("metrics.json", "log.mcap", "report.html", "runs.jsonl", "summary.json")
"""Files that mark a folder written by a flatfloor from before :data:`MARKER`."""

def is_result_folder(path: Path) -> bool:
    """Whether ``path`` is a folder that a flatfloor command wrote."""
    return path.is_dir() and (
        (path / MARKER).exists() or any((path / n).exists() for n in LEGACY_OUTPUTS)
    )


def _say(msg: str) -> None:
    print(f"flatfloor: {msg}", file=sys.stderr)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _oserror(option: str, path: Path, e: OSError) -> FlatfloorError:
    return FlatfloorError(f"{option} {path}: cannot write there ({e.strerror or e})")


_HELD_LOCKS: set[int] = set()
"""The descriptors of the folder locks this process holds."""


def _drop_locks_in_child() -> None:
    # a forked child (the figure worker) must not keep a folder locked after its parent is
    # gone: flock belongs to the open file, which the child shares until it closes its copy
    for fd in list(_HELD_LOCKS):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD_LOCKS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_drop_locks_in_child)


class OutputFolder:
    """The output folder ``path`` of one command, built whole (see the module's docstring).

    Use as a context manager: entering locks the folder, moves the building folder of a
    killed command to ``DIR.partial/``, checks that ``path`` may be written (an earlier
    result needs ``overwrite``) and creates the building folder, :attr:`building`, where the
    command writes. :meth:`commit` moves it into place. Leaving without a commit removes it
    on a bad input (:class:`FlatfloorError` other than a run's fault) and moves it to
    ``DIR.partial/`` otherwise.

    Parameters
    ----------
    path : the folder to write
    command : what writes it (recorded in :data:`MARKER`), e.g. ``"run circle"``
    option : the option that named it, for messages (``--out``)
    overwrite : replace an earlier complete result (once the new one is complete)
    accept : a check of an existing result at ``path`` that allows it without
        ``overwrite`` (the sweep resuming its own campaign)
    say : where notices go (one line each; default stderr)
    """

    def __init__(self, path: str | Path, command: str, *, option: str = "--out",
                 overwrite: bool = False, accept: Callable[[Path], bool] | None = None,
                 say: Callable[[str], None] = _say) -> None:
        self.path = Path(os.path.abspath(check_path(path, option)))
        self.shown = Path(path)
        if len(os.fsencode(self.path.name)) > NAME_MAX - 32:
            raise FlatfloorError(
                f"{option} {path}: the folder's name is {len(os.fsencode(self.path.name))} bytes "
                f"long; at most {NAME_MAX - 32} (it is built beside as .NAME.building-PID)")
        self.command = command
        self.option = option
        self.overwrite = overwrite
        self.accept = accept
        self.say = say
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.building = self.path.with_name(f".{self.path.name}.building-{os.getpid()}")
        self._lock_path = self.path.with_name(f".{self.path.name}.lock")
        self._lock: IO[str] | None = None
        self._committed = False

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> OutputFolder:
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise _oserror(self.option, self.shown, e) from None
        self._acquire()
        try:
            self._recover()
            self._check_target()
            try:
                self.building.mkdir()
            except OSError as e:
                raise _oserror(self.option, self.shown, e) from None
        except BaseException:
            self._release()
            raise
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        try:
            if not self._committed and self.building.exists():
                if kind is None or self._is_bad_input(exc):
                    _remove(self.building)
                else:
                    self._keep_partial(self._reason(exc))
        finally:
            self._release()

    @staticmethod
    def _is_bad_input(exc: BaseException | None) -> bool:
        return isinstance(exc, FlatfloorError) and not getattr(exc, "keeps_outputs", False)

    @staticmethod
    def _reason(exc: BaseException | None) -> str:
        if isinstance(exc, Terminated):
            return "terminated (SIGTERM)"
        if isinstance(exc, KeyboardInterrupt):
            return "interrupted"
        if exc is None:
            return "stopped"
        return f"stopped ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"

    def commit(self) -> Path:
        """Move the complete building folder into place (replacing an earlier result, which
        :meth:`__enter__` allowed) and return the folder's path."""
        self._write_marker(self.building, "complete")
        old: Path | None = None
        if self.path.exists() or self.path.is_symlink():
            old = self.path.with_name(f".{self.path.name}.old-{os.getpid()}")
            os.replace(self.path, old)
        os.replace(self.building, self.path)
        if old is not None:
            _remove(old)
        self._committed = True
        return self.path

    def abandon(self, reason: str) -> Path:
        """Stop building without an error: move what is built to ``DIR.partial/`` (a
        campaign stopped part-way, to resume) and return that path."""
        self._keep_partial(reason)
        self._committed = True
        return self.partial

    # ------------------------------------------------------------------ parts

    def _acquire(self) -> None:
        if fcntl is None:  # pragma: no cover - not POSIX
            return
        while True:
            try:
                fh = open(self._lock_path, "a+")  # noqa: SIM115 - held until released
            except OSError as e:
                raise _oserror(self.option, self.shown, e) from None
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.seek(0)
                holder = fh.read().strip()
                fh.close()
                who = f" (pid {holder})" if holder.isdigit() else ""
                raise FlatfloorError(
                    f"{self.option} {self.shown}: another flatfloor command is writing "
                    f"there{who}; wait for it, or choose another folder"
                ) from None
            # the holder before us may have removed the file once done: lock the one there
            try:
                same = os.fstat(fh.fileno()).st_ino == os.stat(self._lock_path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                fh.truncate(0)
                fh.write(str(os.getpid()))
                fh.flush()
                self._lock = fh
                _HELD_LOCKS.add(fh.fileno())
                return
            fh.close()

    def _release(self) -> None:
        if self._lock is not None:
            _HELD_LOCKS.discard(self._lock.fileno())
            self._lock_path.unlink(missing_ok=True)
            self._lock.close()
            self._lock = None

    def _recover(self) -> None:
        """Clean up after commands on this folder that were killed (we hold the lock, so
        nothing else writes here)."""
        old, building = f".{self.path.name}.old-", f".{self.path.name}.building-"
        siblings = sorted(self.path.parent.iterdir())
        for p in (s for s in siblings if s.name.startswith(old)):
            if not self.path.exists():
                os.replace(p, self.path)  # killed between the two renames of a commit
                self.say(f"restored {self.shown} (a command was killed while replacing it)")
            else:
                _remove(p)
        for p in (s for s in siblings if s.name.startswith(building)):
            if p == self.building:
                continue
            if any(p.iterdir()):
                self._tidy(p)
                self._write_marker(p, "killed")
                _remove(self.partial)
                os.replace(p, self.partial)
                self.say(f"an earlier command on {self.shown} was killed before it finished; "
                         f"what it wrote is in {self.shown}.partial/")
            else:
                _remove(p)

    def _check_target(self) -> None:
        p = self.path
        if not (p.exists() or p.is_symlink()):
            return
        if not p.is_dir():
            raise FlatfloorError(f"{self.option} {self.shown}: is a file, not a folder")
        try:
            empty = not any(p.iterdir())
        except OSError as e:
            raise _oserror(self.option, self.shown, e) from None
        if empty:
            return
        if not is_result_folder(p):
            raise FlatfloorError(
                f"{self.option} {self.shown}: holds files that flatfloor did not write; "
                "choose another folder"
            )
        if self.overwrite or (self.accept is not None and self.accept(p)):
            return
        raise FlatfloorError(
            f"{self.option} {self.shown}: holds an earlier result ({self._describe(p)}); "
            "use --overwrite to replace it, or choose another folder"
        )

    @staticmethod
    def _describe(p: Path) -> str:
        try:
            info = json.loads((p / MARKER).read_text())
            return f"flatfloor {info['command']}, {info['written']}"
        except (OSError, ValueError, KeyError, TypeError):
            return "written by flatfloor"

    @staticmethod
    def _tidy(folder: Path) -> None:
        """Remove the temporary files that unfinished atomic writes left in ``folder``."""
        for tmp in folder.rglob(".*.tmp"):
            tmp.unlink(missing_ok=True)

    def _write_marker(self, folder: Path, status: str) -> None:
        info: dict[str, Any] = {
            "command": self.command, "status": status,
            "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "pid": os.getpid(),
        }
        try:
            (folder / MARKER).write_text(json.dumps(info) + "\n", encoding="utf-8")
        except OSError:
            if status == "complete":
                raise
            # a partial folder without its marker (a full disk) is still readable

    def _keep_partial(self, reason: str) -> None:
        self._tidy(self.building)
        self._write_marker(self.building, reason)
        _remove(self.partial)
        try:
            os.replace(self.building, self.partial)
        except OSError:
            self.say(f"what ran is in {self.building}")
            return
        self.say(f"what ran is in {self.shown}.partial/"
                 + ("" if reason.startswith("stopped (") else f" ({reason})"))
