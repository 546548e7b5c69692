"""A running session's disk: enough to start, a reserve to finish, and when to stop.

A session does not start with less than ``low_space_bytes + reserve_bytes`` free. While it
runs it keeps a reserve file (``.reserve-<session ID>`` in the data folder, allocated at
the start) and checks the free space every ``DURABILITY_INTERVAL_S`` of wall time. Below
``low_space_bytes`` it ends the phase cleanly, while the recording can still be finished
(its footer written) and the database can still record the end. If a write fails outright
(another program filled the disk between two checks), the reserve is given back first, so
the end is recorded all the same; the recording is then left without its footer and marked,
and a later command repairs it (sessions.recovery) once there is room for a copy.

The message says how much space the rest of the session needs, from what this session has
written so far per second of session time.
"""

from __future__ import annotations

import os
from pathlib import Path

from sessions.database import DB_NAME
from sessions.files import DiskFullError, disk_full_message, free_bytes

RESERVE_NAME = ".reserve-{session_id}"
RESERVE_BYTES = 4 << 20  # [bytes] given back to finish the database and the recording's footer
LOW_SPACE_BYTES = 16 << 20  # [bytes] below this much free, a running phase is ended


class SessionDiskFullError(DiskFullError):
    """A full disk ended the session's phase; the session is kept (marked aborted)."""


class DiskWatch:
    """Free space under one session's data folder: start check, reserve, low-water mark."""

    def __init__(self, folder: Path, session_id: str, low_space_bytes: int = LOW_SPACE_BYTES,
                 reserve_bytes: int = RESERVE_BYTES) -> None:
        if low_space_bytes < 0 or reserve_bytes < 0:
            raise ValueError("low_space_bytes and reserve_bytes must not be negative")
        self.folder = Path(folder)
        self.low_space_bytes = int(low_space_bytes)
        self.reserve_bytes = int(reserve_bytes)
        self.reserve_path = self.folder / RESERVE_NAME.format(session_id=session_id)
        self._written_at_start = self._database_bytes()

    def check_can_start(self) -> None:
        """DiskFullError (before anything is written) when a session could not even start."""
        needed = self.low_space_bytes + self.reserve_bytes
        if free_bytes(self.folder) < needed:
            raise DiskFullError(disk_full_message(self.folder, "a session cannot start", needed))

    def make_reserve(self) -> None:
        """Allocate the reserve file (private; real blocks, not a sparse file)."""
        if self.reserve_bytes == 0:
            return
        fd = os.open(self.reserve_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
        try:
            os.posix_fallocate(fd, 0, self.reserve_bytes)
        except OSError as error:
            os.close(fd)
            self.reserve_path.unlink(missing_ok=True)
            raise DiskFullError(disk_full_message(self.folder, f"a session cannot start ({error.strerror})",
                                                  self.low_space_bytes + self.reserve_bytes)) from None
        os.close(fd)

    def release_reserve(self) -> None:
        self.reserve_path.unlink(missing_ok=True)

    def low(self) -> bool:
        """Less than the low-water mark is free: end the phase now, cleanly."""
        return free_bytes(self.folder) < self.low_space_bytes

    def _database_bytes(self) -> int:
        total = 0
        for name in (DB_NAME, DB_NAME + "-wal"):
            try:
                total += (self.folder / name).stat().st_size
            except OSError:
                pass
        return total

    def needed_bytes(self, recording: Path, seconds_run: float, seconds_left: float) -> float:
        """[bytes] to free for the rest of the session: what it wrote per second of session
        time so far, times the seconds left, plus the low-water mark and the reserve."""
        try:
            written = recording.stat().st_size
        except OSError:
            written = 0
        written += max(0, self._database_bytes() - self._written_at_start)
        rate = written / seconds_run if seconds_run > 0 else 0.0  # [bytes/s]
        return rate * max(0.0, seconds_left) + self.low_space_bytes + self.reserve_bytes

    def message(self, what: str, recording: Path, seconds_run: float, seconds_left: float) -> str:
        return disk_full_message(self.folder, what, self.needed_bytes(recording, seconds_run, seconds_left))
