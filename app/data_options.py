"""The study data folder option every session command shares, and the store behind it."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sessions.storage import Store


def data_dir_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--data-dir`` (default $SHADOWPSR_DATA, else ~/.local/share/shadowpsr)."""
    parser.add_argument("--data-dir", default=None, help="study data folder (default: $SHADOWPSR_DATA or ~/.local/share/shadowpsr)")


def open_store(args: argparse.Namespace, create: bool = False) -> Store:
    """The store in the chosen data folder, after recovering sessions killed mid-run (``create``:
    a new data folder and database are made if needed; the reading commands make none)."""
    from sessions.files import data_dir
    from sessions.recovery import recover_interrupted
    from sessions.storage import Store

    store = Store(data_dir(args.data_dir), create=create)
    for item in recover_interrupted(store):
        if item.recording_verified or item.message == "no recording":
            print(f"recovered session {item.session_id}: interrupted, {item.steps_kept} steps kept, {item.message}", file=sys.stderr)
        else:
            print(f"session {item.session_id}: {item.message}", file=sys.stderr)
    return store
