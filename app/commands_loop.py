"""``shadowpsr`` subcommands of the interaction loop: `reproduce`."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
