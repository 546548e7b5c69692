"""File I/O for the psr commands: reading .POMDP files and action-observation CSVs, and
writing CSVs all-or-nothing (sessions.files.atomic_file)."""

from __future__ import annotations

import csv
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from app.errors import CommandError
from psr.pomdp import POMDP, parse_pomdp
from psr.tests import Alphabet
from sessions.files import atomic_file

SEQUENCE_HEADER = ("action", "observation")


def _read_text(path: str | Path) -> str:
    path = Path(path)
    if not path.is_file():
        raise CommandError(f"{path}: no such file")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise CommandError(f"{path}: cannot read: {error}") from None


def read_pomdp(path: str | Path) -> POMDP:
    """Read a Cassandra .POMDP file; errors name the file (and line)."""
    return parse_pomdp(_read_text(path), str(path))


def _sorted_symbols(symbols: Iterable[str]) -> tuple[str, ...]:
    unique = set(symbols)
    if all(s.lstrip("-").isdigit() for s in unique):
        return tuple(sorted(unique, key=int))
    return tuple(sorted(unique))


def read_sequence(path: str | Path, alphabet: Alphabet | None = None) -> tuple[np.ndarray, np.ndarray, Alphabet]:
    """Read a CSV with header ``action,observation``; returns (actions, observations, alphabet).

    With ``alphabet`` every symbol must be one of its names (or its index where the names
    are indices); without, the alphabet is the sorted set of symbols in the file.
    """
    text = _read_text(path)
    rows = list(csv.reader(text.splitlines()))
    if not rows or tuple(cell.strip() for cell in rows[0]) != SEQUENCE_HEADER:
        found = ",".join(rows[0]) if rows else "an empty file"
        raise CommandError(f"{path}:1: expected the header 'action,observation', found {found!r}")
    body = []
    for number, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != 2:
            raise CommandError(f"{path}:{number}: expected 2 fields (action,observation), found {len(row)}")
        body.append((number, row[0].strip(), row[1].strip()))
    if not body:
        raise CommandError(f"{path}: no steps after the header")
    if alphabet is None:
        alphabet = Alphabet(_sorted_symbols(r[1] for r in body), _sorted_symbols(r[2] for r in body))
    action_index = {name: i for i, name in enumerate(alphabet.actions)}
    observation_index = {name: i for i, name in enumerate(alphabet.observations)}
    actions = np.empty(len(body), dtype=np.int64)
    observations = np.empty(len(body), dtype=np.int64)
    for t, (number, action, observation) in enumerate(body):
        if action not in action_index:
            raise CommandError(f"{path}:{number}: unknown action {action!r}; known: {', '.join(alphabet.actions)}")
        if observation not in observation_index:
            raise CommandError(
                f"{path}:{number}: unknown observation {observation!r}; known: {', '.join(alphabet.observations)}"
            )
        actions[t] = action_index[action]
        observations[t] = observation_index[observation]
    return actions, observations, alphabet


def check_writable(path: str | Path) -> Path:
    """The output path, refusing a missing folder before any work is done."""
    path = Path(path)
    if not path.parent.exists() or not path.parent.is_dir():
        raise CommandError(f"{path}: folder {path.parent} does not exist")
    if path.is_dir():
        raise CommandError(f"{path}: is a folder")
    return path


def write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence[object]]) -> None:
    """Write a CSV all-or-nothing, as an ordinary file (sessions.files.atomic_file)."""
    path = check_writable(path)
    with atomic_file(path, text=True) as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)
