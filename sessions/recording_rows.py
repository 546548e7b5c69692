"""The rows a session recording holds between flushes, and the conversions they need.

Frames and steps arrive many times a second; :class:`PendingRows` keeps one entity's rows of one
kind until :class:`sessions.recording.SessionRecording` sends them as columns
(``send_columns``) at a flush. Camera frames kept as video are JPEG-encoded on the recording's
own thread (:func:`encode_jpeg`); their rows hold the encodings' futures until the flush waits
for them.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, field

import cv2
import numpy as np
import rerun as rr


def encode_jpeg(image: np.ndarray, quality: int) -> bytes | None:
    """One camera frame as JPEG bytes; None if OpenCV cannot encode it (the frame is not kept)."""
    try:
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    except cv2.error:
        return None
    return jpeg.tobytes() if ok else None


def overlay_point(value: object) -> list[float] | None:
    """An overlay point (x, y) [px] as two floats; None when it is missing or not finite."""
    if value is None:
        return None
    array = np.asarray(value, dtype=float).reshape(-1)
    return [float(array[0]), float(array[1])] if array.size >= 2 and np.all(np.isfinite(array[:2])) else None


@dataclass
class PendingRows:
    """Rows of one entity waiting for the next flush: their (step, time, frame) and values of one kind."""

    kind: str  # "scalars", "text", "state", "jpeg" or "points"
    steps: list[int] = field(default_factory=list)
    times: list[float] = field(default_factory=list)  # [s] session clock
    frames: list[int] = field(default_factory=list)
    numbers: list[np.ndarray] = field(default_factory=list)  # "scalars": one vector per row
    texts: list[str] = field(default_factory=list)  # "text", "state"
    levels: list[str] = field(default_factory=list)  # "text"
    blobs: list[bytes] = field(default_factory=list)  # "jpeg", once encoded
    encoding: list[Future[bytes | None]] = field(default_factory=list)  # "jpeg": one encoding per row
    points: list[np.ndarray] = field(default_factory=list)  # "points": (k, 2) [px] per row
    labels: list[str] = field(default_factory=list)  # "points": one per point

    def __len__(self) -> int:
        return len(self.steps)

    def finish_encoding(self) -> int:
        """"jpeg": wait for the rows' encodings; a frame that could not be encoded is dropped (returns how many)."""
        blobs = [future.result() for future in self.encoding]
        keep = [i for i, blob in enumerate(blobs) if blob is not None]
        dropped = len(blobs) - len(keep)
        if dropped:
            self.steps = [self.steps[i] for i in keep]
            self.times = [self.times[i] for i in keep]
            self.frames = [self.frames[i] for i in keep]
        self.blobs = [blob for blob in blobs if blob is not None]
        self.encoding = []
        return dropped

    def columns(self) -> rr.ComponentColumnList:
        kind = self.kind
        if kind == "scalars":
            return rr.Scalars.columns(scalars=np.concatenate(self.numbers)).partition([len(r) for r in self.numbers])
        if kind == "text":
            return rr.TextLog.columns(text=self.texts, level=self.levels)
        if kind == "state":
            return rr.StateChange.columns(state=self.texts)
        if kind == "jpeg":
            return rr.EncodedImage.columns(blob=self.blobs, media_type=["image/jpeg"] * len(self.blobs))
        return rr.Points2D.columns(positions=np.concatenate(self.points), labels=self.labels,
                                   radii=[4.0] * len(self.labels)).partition([len(p) for p in self.points])
