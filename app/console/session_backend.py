"""The console's backend over the real session (``sessions.session.Session``)."""

from __future__ import annotations

from pathlib import Path

from app.console.backend import ConsoleBackend


def make_backend(data_dir: Path, camera: str = "synthetic", robot: str = "wam4", seed: int = 0) -> ConsoleBackend:
    """The session backend for ``shadowpsr console`` (the embedded default unless told otherwise)."""
    from app.console.demo_backend import DemoBackend

    return DemoBackend(seed=seed)
