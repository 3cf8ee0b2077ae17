"""Paths given by the user, checked before anything is opened or created."""

from __future__ import annotations

import os
from pathlib import Path

from flatfloor.errors import FlatfloorError

__all__ = ["NAME_MAX", "PATH_MAX", "check_path"]

NAME_MAX = 255
PATH_MAX = 4096


def check_path(path: str | Path, option: str) -> Path:
    """``path`` as a Path, refused with a one-line error if the system cannot hold it.

    Raises
    ------
    FlatfloorError : a component longer than 255 bytes, a path longer than 4096 bytes, or a
        NUL byte — naming ``option``.
    """
    text = os.fspath(path)
    if "\0" in text:
        raise FlatfloorError(f"{option}: the path holds a NUL byte")
    raw = os.fsencode(text)
    if len(raw) > PATH_MAX:
        raise FlatfloorError(f"{option}: the path is {len(raw)} bytes long (at most {PATH_MAX})")
    for part in raw.split(b"/"):
        if len(part) > NAME_MAX:
            shown = os.fsdecode(part[:24]) + "…"
            raise FlatfloorError(
                f"{option}: the path component {shown!r} is {len(part)} bytes long "
                f"(at most {NAME_MAX})"
            )
    return Path(text)
