"""``shadowpsr`` subcommands of the study: `session`, `sessions`, `replay`, `reanalyze`, `report`."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
