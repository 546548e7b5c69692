"""Gesture timelines: which gesture is performed in which frames.

One CSV format serves the synthetic camera's timeline (``shadowpsr render --timeline``) and
the calibration labels (``shadowpsr calibrate --labels``)::

    start_frame,end_frame,gesture
    0,60,None
    60,120,Nod
    120,180,Talk

``start_frame`` is the first frame of the segment, ``end_frame`` the first frame after it
(half-open, like ``range``); segments must not overlap. Frames covered by no segment are
"None" for the camera and unlabelled for calibration.
"""

from __future__ import annotations

import bisect
import csv
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.exceptions import TimelineError
from perception.labels import GESTURES, NONE

HEADER = ("start_frame", "end_frame", "gesture")
MAX_FRAMES = 10_000_000  # about 3.9 days at 30 fps: a frame number beyond this is a mistake, not a clip


@dataclass(frozen=True)
class Segment:
    """Frames ``start_frame <= i < end_frame`` show ``gesture``."""

    start_frame: int
    end_frame: int
    gesture: str


class Timeline:
    """Sorted, non-overlapping gesture segments; ``gesture_at(i)`` is O(log n)."""

    def __init__(self, segments: Iterable[Segment], source: str = "timeline") -> None:
        ordered = sorted(segments, key=lambda segment: segment.start_frame)
        for number, segment in enumerate(ordered):
            if segment.gesture not in GESTURES:
                raise TimelineError(f"{source}: segment {number}: gesture {segment.gesture!r} is not Nod, Talk or None")
            if segment.end_frame > MAX_FRAMES:
                raise TimelineError(f"{source}: segment {number}: end_frame {segment.end_frame} is beyond {MAX_FRAMES} frames")
            if segment.start_frame < 0 or segment.end_frame <= segment.start_frame:
                raise TimelineError(
                    f"{source}: segment {number}: need 0 <= start_frame < end_frame, "
                    f"got {segment.start_frame},{segment.end_frame}"
                )
            if number and segment.start_frame < ordered[number - 1].end_frame:
                raise TimelineError(f"{source}: segment {number}: starts at {segment.start_frame}, overlapping the one before")
        self.segments: tuple[Segment, ...] = tuple(ordered)
        self._starts = [segment.start_frame for segment in ordered]

    @property
    def n_frames(self) -> int:
        """One past the last labelled frame."""
        return self.segments[-1].end_frame if self.segments else 0

    def label_at(self, frame: int) -> str | None:
        """The gesture of ``frame``, or None where no segment covers it."""
        position = bisect.bisect_right(self._starts, frame) - 1
        if position >= 0 and frame < self.segments[position].end_frame:
            return self.segments[position].gesture
        return None

    def gesture_at(self, frame: int) -> str:
        """The gesture the camera shows at ``frame`` ("None" outside every segment)."""
        return self.label_at(frame) or NONE

    def labels(self, n_frames: int | None = None) -> list[str | None]:
        """Per-frame labels for frames 0..n_frames-1 (default: up to the last segment)."""
        count = self.n_frames if n_frames is None else n_frames
        return [self.label_at(frame) for frame in range(count)]

    @classmethod
    def from_labels(cls, labels: Sequence[str]) -> Timeline:
        """Run-length segments of a per-frame label sequence."""
        segments: list[Segment] = []
        start = 0
        for frame in range(1, len(labels) + 1):
            if frame == len(labels) or labels[frame] != labels[start]:
                segments.append(Segment(start, frame, labels[start]))
                start = frame
        return cls(segments)

    @classmethod
    def random(
        cls, rng: np.random.Generator, n_frames: int, min_frames: int = 30, max_frames: int = 120
    ) -> Timeline:
        """Random segments, each a different gesture from the one before."""
        segments: list[Segment] = []
        start, previous = 0, None
        while start < n_frames:
            gesture = str(rng.choice([g for g in GESTURES if g != previous]))
            end = min(n_frames, start + int(rng.integers(min_frames, max_frames + 1)))
            segments.append(Segment(start, end, gesture))
            start, previous = end, gesture
        return cls(segments)

    @classmethod
    def read_csv(cls, path: str | Path) -> Timeline:
        """Read a ``start_frame,end_frame,gesture`` CSV; TimelineError names file and line."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as error:
            raise TimelineError(f"{path}: cannot read: {error.strerror or error}") from None
        except UnicodeDecodeError:
            raise TimelineError(f"{path}: not a UTF-8 text file") from None
        rows = list(csv.reader(text.splitlines()))
        if not rows or tuple(cell.strip() for cell in rows[0]) != HEADER:
            raise TimelineError(f"{path}: line 1: header must be {','.join(HEADER)}")
        segments = []
        for line_number, row in enumerate(rows[1:], start=2):
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) != 3:
                raise TimelineError(f"{path}: line {line_number}: expected 3 fields, got {len(row)}")
            try:
                start, end = int(row[0]), int(row[1])
            except ValueError:
                raise TimelineError(f"{path}: line {line_number}: start_frame and end_frame must be integers") from None
            if not (0 <= start <= MAX_FRAMES and 0 <= end <= MAX_FRAMES):
                raise TimelineError(f"{path}: line {line_number}: frame numbers must be in 0..{MAX_FRAMES}, got {start},{end}")
            gesture = row[2].strip()
            if gesture not in GESTURES:
                raise TimelineError(f"{path}: line {line_number}: gesture {gesture!r} is not Nod, Talk or None")
            segments.append(Segment(start, end, gesture))
        if not segments:
            raise TimelineError(f"{path}: no segments")
        return cls(segments, source=str(path))

    def write_csv(self, path: str | Path) -> None:
        """Write the segments in the CSV format above (no temp file: callers write atomically)."""
        with open(path, "w", encoding="utf-8", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(HEADER)
            for segment in self.segments:
                writer.writerow([segment.start_frame, segment.end_frame, segment.gesture])
