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
