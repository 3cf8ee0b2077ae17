"""The campaign's bad-input error (one line, exit status 2, like every :class:`FlatfloorError`)."""

from __future__ import annotations

from flatfloor.errors import FlatfloorError


class CampaignError(FlatfloorError):
    """A campaign that cannot be set up, resumed or run: a bad ``--disperse`` or ``--success``
    expression, a draw the config rejects, an output folder that holds another campaign."""
