"""Atomic output files: written to a temporary name in the same folder, then renamed, so a
reader never sees a half-written file; with the permissions a plain ``open`` would give
(``0666`` less the umask; ``mkstemp`` alone gives ``0600``)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

__all__ = ["atomic_write", "atomic_write_text", "atomic_write_with", "temporary_beside"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temporary_beside(path: Path, suffix: str = ".tmp") -> tuple[int, Path]:
    """A new, hidden temporary file in ``path``'s folder with ordinary permissions: its open
    descriptor and its name."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
    except BaseException:
        os.close(fd)
        Path(tmp).unlink(missing_ok=True)
        raise
    return fd, Path(tmp)


def atomic_write_with(path: Path, write: Callable[[str], None]) -> None:
    """Create ``path`` through ``write(temporary_name)``, then rename it into place."""
    fd, tmp = temporary_beside(Path(path))
    os.close(fd)
    try:
        write(str(tmp))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write(path: Path, write: Callable[[IO[str]], None]) -> None:
    """Write a text file through ``write(f)`` to a temporary name, then rename it."""
    fd, tmp = temporary_beside(Path(path))
    try:
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write(path, lambda f: f.write(text))
