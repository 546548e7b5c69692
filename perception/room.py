"""The calibration room's colours: a live frame's camera colours brought back to the calibration clip's.

A participant calibrates in the room where the session runs, but the camera's automatic
exposure and white balance do not stay where they were: a session may start brighter, darker
or tinted against the calibration clip, and the camera view (perception.masks.CameraDrift,
whose reference is the session's own first frames) then misses the hand with the skin table
learned on that clip. The frame's mean colour cannot tell such a drift from the scene changing
(a hand, a sleeve or a second person taking more of the frame), and a whole other room has
other walls. So the calibration keeps a small thumbnail of its clip (the per-pixel median: the
room without the moving hand), and a frame is compared with it pixel by pixel: in the same
room, seen by the same camera, the log ratio of the two is nearly the same at every pixel (one
gain per channel), whatever the hand does; with the camera moved, it is not. Where it is (no
more spread than the calibration's own frames show, times ``MATCH_MARGIN``, and at least
``MATCH_SPREAD``), and the gains are within what exposure and white-balance drift do
(``TINT_MAX``, ``BRIGHTNESS_RANGE``), those gains are the frame's; elsewhere ``gains`` returns None.

A room whose walls differ from the calibration room's only in colour cannot be told from a
drift this way, so the room's gains are not the camera view's first reading: perception.views
reads a frame in them only where the camera view's own colours lose the hand.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from perception.exceptions import CalibrationError

THUMBNAIL_SIZE = (32, 24)  # (width, height) [px] of the room's thumbnail
THUMBNAIL_STEP = 4  # the frame is subsampled by this before the area resize (cheap; the resize averages the noise)
MATCH_SPREAD = 0.02  # median |log ratio - its median| of any channel below which a frame always shows the calibrated room
MATCH_MARGIN = 2.0  # ... or below this times the 95th percentile of the calibration frames' own (sensor noise, the hand)
MAX_MATCH_SPREAD = 0.08  # ... but never above this: a frame that far from the thumbnail shows another room
TINT_MAX = 0.3  # a channel's gain at most this far (as a fraction) from the three's geometric mean: drift, not a room
BRIGHTNESS_RANGE = (0.4, 2.5)  # the geometric mean of the gains: auto-exposure drift
INFORMATIVE = (12.0, 245.0)  # thumbnail pixels outside this range in any channel (black, clipped) carry no ratio
MIN_INFORMATIVE = 0.3  # share of the thumbnail's pixels that must be informative in both images


def room_thumbnail(image: np.ndarray) -> np.ndarray:
    """(24, 32, 3) float32 B, G, R area average of a BGR frame."""
    small = np.ascontiguousarray(image[::THUMBNAIL_STEP, ::THUMBNAIL_STEP])
    thumbnail: np.ndarray = cv2.resize(small, THUMBNAIL_SIZE, interpolation=cv2.INTER_AREA).astype(np.float32)
    return thumbnail


@dataclass(frozen=True, eq=False)
class RoomReference:
    """The calibration clip's room: ``thumbnail`` (24, 32, 3) B, G, R grey levels, the per-pixel median, and
    ``match_spread``, the largest spread of log ratios a frame of that room shows (module docstring)."""

    thumbnail: np.ndarray
    match_spread: float = MATCH_SPREAD

    def __post_init__(self) -> None:
        values = np.asarray(self.thumbnail, dtype=np.float64)
        height, width = THUMBNAIL_SIZE[1], THUMBNAIL_SIZE[0]
        if values.shape != (height, width, 3):
            raise CalibrationError(f"room thumbnail: shape {values.shape}, expected ({height}, {width}, 3)")
        if not (np.all(np.isfinite(values)) and values.min() >= 0.0 and values.max() <= 255.0):
            raise CalibrationError("room thumbnail: values must be finite grey levels in 0..255")
        if not (isinstance(self.match_spread, (int, float)) and MATCH_SPREAD <= self.match_spread <= MAX_MATCH_SPREAD):
            raise CalibrationError(f"room match_spread: {self.match_spread!r} outside {MATCH_SPREAD}..{MAX_MATCH_SPREAD}")
        object.__setattr__(self, "thumbnail", values)
        informative = (values.min(axis=2) > INFORMATIVE[0]) & (values.max(axis=2) < INFORMATIVE[1])
        object.__setattr__(self, "_log", np.log(np.maximum(values, 1.0)))
        object.__setattr__(self, "_informative", informative)

    @classmethod
    def from_frames(cls, frames: Sequence[np.ndarray]) -> RoomReference:
        """The reference of a clip's frames (a sample spread over it)."""
        if not frames:
            raise CalibrationError("room thumbnail: no frames")
        thumbnails = [room_thumbnail(image) for image in frames]
        reference = cls(np.median(np.stack(thumbnails), axis=0), MAX_MATCH_SPREAD)
        matched = [measured for measured in map(reference._match, thumbnails) if measured is not None]
        own = float(np.percentile([spread for _, spread in matched], 95)) if matched else MATCH_SPREAD
        # the clip's typical frame, not its per-pixel median, is the colours' reference: the calibration's
        # frames then get gains about 1 on average, as relative to the clip's mean colour (perception.masks)
        level = np.exp(-np.mean([log_gains for log_gains, _ in matched], axis=0)) if matched else np.ones(3)  # (3,)
        thumbnail = np.round(np.clip(reference.thumbnail * level, 0.0, 255.0), 1)  # 0.1 grey levels: a short, exact file
        return cls(thumbnail, float(np.clip(MATCH_MARGIN * own, MATCH_SPREAD, MAX_MATCH_SPREAD)))

    def gains(self, image: np.ndarray) -> np.ndarray | None:
        """(3,) float32 gains that bring this BGR frame's colours to the calibration clip's, or None
        when the frame does not show the calibrated room under a drift of exposure and white balance."""
        measured = self._match(room_thumbnail(image))
        if measured is None or measured[1] > self.match_spread:
            return None
        centre = measured[0]
        level = float(centre.mean())
        if not (np.log(BRIGHTNESS_RANGE[0]) <= level <= np.log(BRIGHTNESS_RANGE[1])):
            return None
        if float(np.abs(np.exp(centre - level) - 1.0).max()) > TINT_MAX:
            return None
        gains: np.ndarray = np.exp(centre).astype(np.float32)  # (3,)
        return gains

    def _match(self, thumbnail: np.ndarray) -> tuple[np.ndarray, float] | None:
        """((3,) median log ratio of this room to ``thumbnail``, its largest channel's spread), or None
        when too few pixels are informative in both."""
        informative = self._informative & (thumbnail.min(axis=2) > INFORMATIVE[0]) & (thumbnail.max(axis=2) < INFORMATIVE[1])  # type: ignore[attr-defined]
        if informative.mean() < MIN_INFORMATIVE:
            return None
        ratios = self._log[informative] - np.log(thumbnail[informative])  # type: ignore[attr-defined]  # (k, 3)
        centre = np.median(ratios, axis=0)  # (3,) log gains
        return centre, float(np.median(np.abs(ratios - centre), axis=0).max())

    def to_dict(self) -> dict[str, Any]:
        """The calibration file's "room" field: the thumbnail as nested lists and the spread (both exact)."""
        return {"thumbnail": self.thumbnail.tolist(), "match_spread": self.match_spread}

    @classmethod
    def from_dict(cls, value: Any, source: str) -> RoomReference:
        """From ``to_dict``'s structure; CalibrationError names the field."""
        if not isinstance(value, dict):
            raise CalibrationError(f"{source}: field 'room': not an object")
        try:
            array = np.asarray(value.get("thumbnail"), dtype=np.float64)
        except (TypeError, ValueError):
            raise CalibrationError(f"{source}: field 'room.thumbnail': not a list of grey levels") from None
        spread = value.get("match_spread")
        if isinstance(spread, bool) or not isinstance(spread, (int, float)):
            raise CalibrationError(f"{source}: field 'room.match_spread': {spread!r} is not a number")
        try:
            return cls(array, float(spread))
        except CalibrationError as error:
            raise CalibrationError(f"{source}: field 'room': {str(error).removeprefix('room ')}") from None
