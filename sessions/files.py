"""Files of the study: where the data directory is, who may read it, all-or-nothing writes,
and what a full disk means.

Mode policy. Participant data is private to the account that runs the study, whatever the
umask: every folder shadowpsr makes for it (the data directory, ``recordings/``,
``locks/``, ``calibrations/``, a report or an export folder) is 0700 and every file it
writes there is 0600 (the database, whose -wal/-shm files SQLite gives the same mode, the
recordings, reports of sessions, exports). A folder that already exists keeps its mode (a
lab may share one with a group on purpose). Outputs that hold no participant data (PSR
CSVs, ``reproduce`` reports of simulated pairs) are ordinary files: 0666 less the umask.

Everything sessions/ and app/ write outside the database and the recordings goes through
:func:`atomic_file`: a temporary file in the target's folder, renamed into place only when
complete; a temporary file left by a killed writer is removed by the next write of the
same target (its process ID is in its name).
"""

from __future__ import annotations

import errno
import io
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING

from sessions.exceptions import SessionError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

DATA_ENV = "SHADOWPSR_DATA"
"""Environment variable naming the study data folder."""
PRIVATE_DIR_MODE, PRIVATE_FILE_MODE = 0o700, 0o600
_DISK_FULL_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


class DiskFullError(SessionError):
    """The disk (or quota) under the study data is full; the message says how much is needed."""


def data_dir(value: str | Path | None = None) -> Path:
    """The study data folder: ``value`` (``--data-dir``), else $SHADOWPSR_DATA, else
    ~/.local/share/shadowpsr. The one place this rule is written."""
    if value:
        return Path(value).expanduser()
    env = os.environ.get(DATA_ENV)
    return Path(env).expanduser() if env else Path.home() / ".local" / "share" / "shadowpsr"


class OutputPathError(SessionError):
    """An output folder that cannot be made or written."""


OUTPUT_FREE_BYTES = 4 << 20  # [bytes] free space an output folder needs before the work starts


def check_output_folder(folder: Path, option: str = "--out", free_needed: int = OUTPUT_FREE_BYTES) -> Path:
    """Fail before any work if ``folder`` cannot be written or made (nothing is left behind):
    it must be a writable folder, or not exist below a writable folder, with ``free_needed``
    bytes free; a probe file is made and removed at once (permission bits alone do not tell,
    e.g. for root or /proc)."""
    folder = Path(folder).expanduser()
    if folder.exists() and not folder.is_dir():
        raise OutputPathError(f"{option} {folder}: exists and is not a folder")
    nearest = folder.absolute()
    while not nearest.exists():
        nearest = nearest.parent
    if not nearest.is_dir():
        raise OutputPathError(f"{option} {folder}: {nearest} is not a folder")
    try:
        descriptor, probe = tempfile.mkstemp(dir=nearest, prefix=".write-probe-")
        os.close(descriptor)
        os.unlink(probe)
    except OSError as error:
        if is_disk_full(error):
            raise OutputPathError(disk_full_message(nearest, f"{option} {folder} cannot be written")) from None
        where = "the folder is not writable" if nearest == folder.absolute() else f"cannot be made in {nearest}"
        raise OutputPathError(f"{option} {folder}: {where} ({error.strerror})") from None
    if free_bytes(nearest) < free_needed:
        raise OutputPathError(disk_full_message(nearest, f"{option} {folder} cannot be written", free_needed))
    return folder


def make_private_dir(path: Path) -> Path:
    """Create ``path`` (and missing parents) as 0700; an existing folder is left as it is."""
    if not path.is_dir():
        path.mkdir(mode=PRIVATE_DIR_MODE, parents=True, exist_ok=True)
    return path


def free_bytes(path: Path) -> int:
    """[bytes] free for this user on the file system holding ``path`` (or its nearest existing parent)."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return int(shutil.disk_usage(candidate).free)
    return 0


def is_disk_full(error: BaseException, folder: Path | None = None, below_bytes: int = 1 << 20) -> bool:
    """Whether ``error`` means "no space left": ENOSPC / EDQUOT / EFBIG anywhere in its chain,
    SQLite's SQLITE_FULL, or (for libraries that hide the errno) less than ``below_bytes`` free
    in ``folder``."""
    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in _DISK_FULL_ERRNOS:
            return True
        if getattr(seen, "sqlite_errorname", None) == "SQLITE_FULL":
            return True
        seen = seen.__cause__ or seen.__context__
    return folder is not None and free_bytes(folder) < below_bytes


def megabytes(n_bytes: float) -> str:
    return f"{n_bytes / 1e6:.1f} MB"


def disk_full_message(folder: Path, what: str, needed_bytes: float | None = None) -> str:
    """One line: the folder, what happened, what is free and (if known) how much is needed."""
    needed = "" if needed_bytes is None else f"; free at least {megabytes(needed_bytes)}"
    return f"disk full under {folder}: {what} ({megabytes(free_bytes(folder))} free{needed})"


def _ordinary_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _remove_stale_temporaries(path: Path) -> None:
    """Temporary files of ``path`` whose writer (the process ID in the name) is gone."""
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.(\d+)\.[^.]+\.tmp$")
    try:
        names = os.listdir(path.parent)
    except OSError:
        return
    for name in names:
        match = pattern.match(name)
        if match and not _process_exists(int(match.group(1))):
            (path.parent / name).unlink(missing_ok=True)


def _process_exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def atomic_file(path: Path, text: bool = False, private: bool = False) -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; on a clean exit it gets its mode
    (``private``: 0600 for participant data, else the ordinary mode) and replaces ``path``
    at once; on any error, a signal turned into an exception included, it is removed
    (``path`` untouched). A full disk is :class:`DiskFullError`."""
    path = Path(path)
    _remove_stale_temporaries(path)
    try:
        descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    except OSError as error:
        if is_disk_full(error):
            raise DiskFullError(disk_full_message(path.parent, f"{path.name} cannot be written")) from None
        raise
    try:
        handle: IO[str] | IO[bytes]
        handle = os.fdopen(descriptor, "w", newline="", encoding="utf-8") if text else os.fdopen(descriptor, "wb")
        with handle:
            yield handle
        os.chmod(temporary, PRIVATE_FILE_MODE if private else _ordinary_mode())  # mkstemp makes 0600
        os.replace(temporary, path)
    except OSError as error:
        Path(temporary).unlink(missing_ok=True)
        if is_disk_full(error):
            raise DiskFullError(disk_full_message(path.parent, f"{path.name} was not written")) from None
        raise
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_atomically(path: Path, data: bytes, private: bool = False) -> None:
    """Write ``data`` to ``path`` all-or-nothing (:func:`atomic_file`)."""
    with atomic_file(path, private=private) as handle:
        handle.write(data)


def save_figure(figure: Figure, path: Path, dpi: int, private: bool = False) -> None:
    """Render a matplotlib figure to PNG, write it with :func:`write_atomically` and close it."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    plt.close(figure)
    write_atomically(path, buffer.getvalue(), private=private)
