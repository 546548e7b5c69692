"""All-or-nothing file output for the session reports: nothing half-written is ever left."""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, then rename it
    into place; the file gets ordinary permissions (0666 less the umask)."""
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(descriptor, "wb") as handle:
            handle.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp makes 0600
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def save_figure(figure: object, path: Path, dpi: int) -> None:
    """Render a matplotlib figure to PNG, write it with :func:`write_atomically` and close it."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)  # type: ignore[attr-defined]
    plt.close(figure)  # type: ignore[arg-type]
    write_atomically(path, buffer.getvalue())
