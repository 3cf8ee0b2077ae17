"""The commands of the ``flatfloor`` command line, one module each (light at import: each
imports the scientific stack only in the function that runs it)."""

from __future__ import annotations

import argparse

OVERWRITE_HELP = "replace an earlier result in --out (only once the new one is complete)"


def add_overwrite(p: argparse.ArgumentParser, help: str = OVERWRITE_HELP) -> None:
    """The ``--overwrite`` option of a command that writes an output folder
    (:class:`flatfloor.io.folder.OutputFolder`)."""
    p.add_argument("--overwrite", action="store_true", help=help)
