"""The frame-source interface shared by cameras, video files, image folders and the synthetic camera."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FramePacket:
    """One camera frame.

    ``image`` is BGR (H, W, 3) uint8; ``index`` counts frames from 0 since the source was
    (re)opened; ``timestamp_s`` is seconds since then (frame time for files and the synthetic
    camera, wall clock for live devices); ``truth`` is the ground-truth gesture ("Nod", "Talk",
    "None") where the source knows it (the synthetic camera), else None.
    """

    image: np.ndarray  # (H, W, 3) uint8 BGR
    index: int
    timestamp_s: float
    truth: str | None = None


class FrameSource(ABC):
    """A source of frames. ``read`` never blocks longer than its timeout.

    ``read(timeout_s)`` returns the next FramePacket, or None at the end of a finite source
    (video file, image folder); it raises :class:`perception.exceptions.SourceError` (naming
    the source) when the source failed or delivered nothing within ``timeout_s``.
    ``reopen()`` closes and opens the source again (retry after an error); ``close()`` is
    idempotent.
    """

    name: str = "source"

    @abstractmethod
    def read(self, timeout_s: float = 2.0) -> FramePacket | None:
        """The next frame (see class docstring)."""

    @abstractmethod
    def close(self) -> None:
        """Release the device or file; further reads raise SourceError until ``reopen``."""

    @abstractmethod
    def reopen(self) -> None:
        """Close and open again from the start; raises SourceError if it still fails."""

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __iter__(self):  # type: ignore[no-untyped-def]
        """Frames until the end of the source (finite sources only)."""
        while True:
            packet = self.read()
            if packet is None:
                return
            yield packet
