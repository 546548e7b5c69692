"""The study database as a file: its schema version read without writing, SQLite failures
as one line each, the rows a Store returns, and the data folder made and checked.

:mod:`sessions.storage` (the Store and its migrations) is built on these.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sessions.exceptions import SessionError
from sessions.files import DiskFullError, disk_full_message, is_disk_full, make_private_dir

DB_NAME = "shadowpsr.sqlite"
BUSY_TIMEOUT_S = 15.0  # [s] how long a write waits for another process's transaction
_SQLITE_HEADER = b"SQLite format 3\x00"


class StorageError(SessionError):
    """The data directory or the database cannot be used as asked."""


class UnknownSessionError(StorageError):
    """No session with the given ID."""


class DatabaseFullError(StorageError, DiskFullError):
    """The disk under the database is full: nothing of the failed write was kept."""


def create_private_file(path: Path) -> None:
    """An empty file of mode 0600 (an existing one is left as it is)."""
    try:
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    except FileExistsError:
        pass
    except OSError as error:
        raise StorageError(f"{path}: cannot be created ({error.strerror})") from None


@dataclass(frozen=True)
class SessionRow:
    """One row of ``sessions`` joined with its participant (``recording_path`` absolute)."""

    session_id: str
    participant_id: str
    status: str
    started_wall: float
    ended_wall: float | None
    pid: int | None
    hostname: str | None
    config: dict[str, Any]
    recording_path: str | None
    heartbeat_wall: float | None
    consent: str
    ordinal: int
    simulated: bool
    config_error: str | None = None  # why config_json could not be read (config is then {})
    recording_needs_repair: bool = False  # its recording has no footer yet (sessions.recovery)


def schema_version_of(db_path: Path) -> int:
    """user_version of an existing database, read without writing anything: from the file's
    header when no write-ahead log is beside it (nothing is created), else through a
    read-only connection (SQLite may then add the -shm index it keeps itself; SQLite's side
    files are never removed here: another process may be opening them)."""
    try:
        with open(db_path, "rb") as handle:
            header = handle.read(100)
    except OSError as error:
        raise StorageError(f"{db_path}: cannot be read ({error.strerror})") from None
    if not header:
        return 0  # an empty file is a new database
    if len(header) < 100 or not header.startswith(_SQLITE_HEADER):
        raise StorageError(f"{db_path}: not a shadowpsr database (not an SQLite file)")
    if not db_path.with_name(db_path.name + "-wal").exists():
        return int.from_bytes(header[60:64], "big", signed=True)
    try:
        uri = "file:" + urllib.parse.quote(str(db_path.resolve())) + "?mode=ro"
        with contextlib.closing(sqlite3.connect(uri, uri=True)) as probe:
            return int(probe.execute("PRAGMA user_version").fetchone()[0])
    except sqlite3.DatabaseError as error:
        raise StorageError(f"{db_path}: not a shadowpsr database ({error})") from None


FILE_ERRORS = ("SQLITE_CORRUPT", "SQLITE_NOTADB", "SQLITE_FULL", "SQLITE_IOERR", "SQLITE_READONLY", "SQLITE_CANTOPEN",
                "SQLITE_BUSY", "SQLITE_LOCKED", "SQLITE_PERM")


def storage_error(db_path: Path, error: sqlite3.Error) -> StorageError | None:
    """One line for what went wrong with the database file (full disk, damage, busy); None for
    other SQLite errors (those are bugs and keep their traceback)."""
    name = str(getattr(error, "sqlite_errorname", "") or "")
    if not name.startswith(FILE_ERRORS) and "disk" not in str(error).lower():
        return None
    if name == "SQLITE_FULL" or is_disk_full(error, db_path.parent):
        return DatabaseFullError(disk_full_message(db_path.parent, "the database could not be written"))
    if name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")):
        return StorageError(f"{db_path}: busy: another process kept the database locked for over {BUSY_TIMEOUT_S:.0f} s")
    return StorageError(f"{db_path}: {error}")


def read_config(text: object) -> tuple[dict[str, Any], str | None]:
    """A session's config_json: (the object, None), or ({}, why) when the row is damaged."""
    try:
        value = json.loads(text) if isinstance(text, str | bytes) else None
    except (ValueError, RecursionError) as error:
        return {}, f"config_json is not valid JSON ({str(error)[:80]})"
    if not isinstance(value, dict):
        return {}, "config_json is not a JSON object"
    return value, None


def ensure_writable_dir(path: Path, private: bool = True) -> Path:
    """Create ``path`` if needed (``private``: mode 0700, the study-data rule of sessions.files)
    and check that files can be written in it (one clear error if not)."""
    if path.exists() and not path.is_dir():
        raise StorageError(f"data directory {path} is not a directory")
    try:
        if private:
            make_private_dir(path)
        else:
            path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise StorageError(f"data directory {path} cannot be created ({error.strerror})") from None
    if not path.is_dir():
        raise StorageError(f"data directory {path} is not a directory")
    if not os.access(path, os.W_OK | os.X_OK):
        raise StorageError(f"data directory {path} is not writable")
    probe = path / f".write-probe-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        if is_disk_full(error):
            raise DatabaseFullError(disk_full_message(path, "nothing can be written")) from None
        raise StorageError(f"data directory {path} is not writable") from None
    return path
