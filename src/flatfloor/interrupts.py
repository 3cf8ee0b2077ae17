"""Ctrl-C and SIGTERM, raised where the program is — except inside a critical section, where
they wait (a record half-written to a log would make the whole log unreadable).

:func:`handle` is the handler the command line installs for SIGINT and SIGTERM. Code that
must not be cut in two runs ``with deferred():`` (the signal is raised when the section ends)
or ``with deferred(until_checkpoint=True):`` (it is raised at the next :func:`checkpoint`,
where the caller's state is whole again: the log writer's, say, after the record it was
writing, not inside the library that wrote it).
"""

from __future__ import annotations

import signal
from types import FrameType, TracebackType

from flatfloor.errors import Terminated

__all__ = ["checkpoint", "deferred", "handle", "interrupt", "interrupt_in"]

_state: dict[str, object] = {"depth": 0, "pending": None}


def handle(signum: int, frame: FrameType | None) -> None:
    """Raise KeyboardInterrupt (SIGINT) or :class:`~flatfloor.errors.Terminated` (SIGTERM),
    or, inside :func:`deferred`, remember it for the end of the section."""
    interrupt(Terminated() if signum == signal.SIGTERM else KeyboardInterrupt())


def interrupt(exc: BaseException) -> None:
    """What a signal handler does with the exception it stands for: raise it now, or, inside
    :func:`deferred`, remember it (the first one) for the end of the section."""
    if _state["depth"]:
        if _state["pending"] is None:
            _state["pending"] = exc
        return
    raise exc


def checkpoint() -> None:
    """Raise a signal that a section deferred, if any (outside every section)."""
    pending = _state["pending"]
    if pending is not None and not _state["depth"]:
        _state["pending"] = None
        raise pending  # type: ignore[misc]


class deferred:  # noqa: N801 - used as a context manager, like contextlib's
    """A critical section: a signal that :func:`handle` receives inside it is raised when
    the (outermost) section ends, or with ``until_checkpoint`` at the next
    :func:`checkpoint`."""

    __slots__ = ("until_checkpoint",)

    def __init__(self, until_checkpoint: bool = False) -> None:
        self.until_checkpoint = until_checkpoint

    def __enter__(self) -> None:
        _state["depth"] = int(_state["depth"]) + 1  # type: ignore[call-overload]

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        _state["depth"] = int(_state["depth"]) - 1  # type: ignore[call-overload]
        pending = _state["pending"]
        if not _state["depth"] and pending is not None and not self.until_checkpoint:
            _state["pending"] = None
            if kind is None:
                raise pending  # type: ignore[misc]


def interrupt_in(error: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM (:class:`~flatfloor.errors.Terminated`) that ``error`` was
    raised from, if any: a library that catches the interrupt in its own code raises its own
    error from it (CasADi while IPOPT runs), and a signal handled while compiled code runs
    (numba) comes out as a ``SystemError`` whose cause is the handler's exception."""
    seen: set[int] = set()
    cause: BaseException | None = error
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return cause
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return None
