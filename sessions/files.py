"""Files of the study: where the data directory is, and all-or-nothing writes.

Everything sessions/ and app/ write outside the database and the recordings (reports,
figures, PSR CSVs) goes through :func:`atomic_file`: a temporary file in the target's
folder, renamed into place only when complete, with the mode of an ordinary file
(0666 less the umask), so nothing half-written or unexpectedly private is ever left.
"""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

DATA_ENV = "SHADOWPSR_DATA"
"""Environment variable naming the study data folder."""


def data_dir(value: str | Path | None = None) -> Path:
    """The study data folder: ``value`` (``--data-dir``), else $SHADOWPSR_DATA, else
    ~/.local/share/shadowpsr. The one place this rule is written."""
    if value:
        return Path(value).expanduser()
    env = os.environ.get(DATA_ENV)
    return Path(env).expanduser() if env else Path.home() / ".local" / "share" / "shadowpsr"


def _ordinary_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextmanager
def atomic_file(path: Path, text: bool = False) -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; on a clean exit it gets the ordinary
    mode and replaces ``path`` at once, on any error it is removed (``path`` untouched)."""
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        handle: IO[str] | IO[bytes]
        handle = os.fdopen(descriptor, "w", newline="", encoding="utf-8") if text else os.fdopen(descriptor, "wb")
        with handle:
            yield handle
        os.chmod(temporary, _ordinary_mode())  # mkstemp makes 0600
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` all-or-nothing (:func:`atomic_file`)."""
    with atomic_file(path) as handle:
        handle.write(data)


def save_figure(figure: Figure, path: Path, dpi: int) -> None:
    """Render a matplotlib figure to PNG, write it with :func:`write_atomically` and close it."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    plt.close(figure)
    write_atomically(path, buffer.getvalue())
