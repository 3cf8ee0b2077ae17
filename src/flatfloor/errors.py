"""Errors that end a command with a one-line message and exit status 2."""

from __future__ import annotations


class FlatfloorError(Exception):
    """A bad input: the message names what is wrong and where, on one line."""

    exit_status = 2

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(message.split()))


class ConfigError(FlatfloorError):
    """A configuration file or override that does not fit the schema."""


class FloorMapError(FlatfloorError):
    """A height-map image that cannot be used."""


class PlanningError(FlatfloorError):
    """A planning request that is infeasible or that the solver could not solve."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is (as Ctrl-C raises KeyboardInterrupt), so that
    every command cleans up and keeps what ran as it does on Ctrl-C. Exit status 143."""


class RunFault(FlatfloorError):
    """A run cut short by a fault in one of its modules (a node that died, raised or
    published what it must not): the message names the module and the time; what ran up
    to then is kept (``DIR.partial/``). Exit status 1."""

    exit_status = 1
    keeps_outputs = True
