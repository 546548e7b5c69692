"""Is a session's process alive? An OS lock answers, never a clock.

Each session has a lock file, ``<data dir>/locks/<session ID>.lock``. The process that runs
the session holds an exclusive ``flock`` on it from before the session's row is written
until the session is closed (its recording finished and compacted); recovery holds it
while it repairs a killed session. The operating system drops the lock when the process
ends, however it ends (exit, crash, ``kill -9``), so "someone holds the lock" is exactly
"the session's process is alive". A session waiting for minutes in a survey is therefore
as live as one writing steps.

``flock`` locks belong to an open file description, so a second open of the same file
conflicts even inside the process that holds the lock: :func:`is_live` is also true for
the caller's own session. Lock files are never deleted (deleting one while another
process is about to lock it would let two processes believe they hold it); they are empty.

A session row written before locks existed has no lock file; for those the rule of the
time stands: live while its process ID runs on this host.
"""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

from sessions.exceptions import SessionError

if TYPE_CHECKING:
    from sessions.storage import SessionRow, Store

LOCK_DIR = "locks"


class SessionBusyError(SessionError):
    """Another live process holds the session (it is running, being recovered or resumed)."""


def lock_path(data_dir: str | Path, session_id: str) -> Path:
    """The session's lock file in the data folder."""
    return Path(data_dir) / LOCK_DIR / f"{session_id}.lock"


class SessionLock:
    """An exclusive, non-blocking hold on one session's lock file (a context manager)."""

    def __init__(self, data_dir: str | Path, session_id: str) -> None:
        self.path = lock_path(data_dir, session_id)
        self.session_id = session_id
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> SessionLock:
        """Take the lock now or raise :class:`SessionBusyError` (never waits)."""
        if self._fd is not None:
            return self
        self.path.parent.mkdir(mode=0o700, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            os.close(fd)
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise SessionBusyError(f"session {self.session_id} is held by a live process") from None
            raise
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)  # closing the descriptor drops the flock

    def __enter__(self) -> SessionLock:
        return self.acquire()

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        self.release()


def lock_is_held(data_dir: str | Path, session_id: str) -> bool | None:
    """True if a process (this one included) holds the session's lock, False if none does,
    None if the session has no lock file (written before locks existed)."""
    path = lock_path(data_dir, session_id)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:
        if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return True
        raise
    finally:
        os.close(fd)  # also drops the probe's own lock at once
    return False


def _pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (killed, not yet reaped) is dead for our purposes
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(") ")[-1][:1] != "Z"
    except OSError:
        return True


def row_is_live(data_dir: str | Path, row: SessionRow) -> bool:
    """Whether the process of a stored session is alive (the lock; for rows without a lock
    file, the process ID on this host; a lock-less row of another host counts as live)."""
    held = lock_is_held(data_dir, row.session_id)
    if held is not None:
        return held
    if row.hostname != os.uname().nodename:
        return True  # cannot be told from here: never touch it
    return _pid_alive(row.pid)


def is_live(store: Store, session_id: str) -> bool:
    """True while the process that runs (or recovers, or resumes) ``session_id`` is alive.

    Read from the session's OS lock, never from a clock; unknown session IDs raise
    :class:`sessions.storage.UnknownSessionError`."""
    return row_is_live(store.data_dir, store.session(session_id))
